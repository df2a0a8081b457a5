//! safetensors header + our metadata: `SafeTensors::deserialize`, then the `unipose9d.config`
//! metadata entry parsed as a `ModelConfig` (docs/WEIGHTS.md). Never panics.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((_, meta)) = safetensors::SafeTensors::read_metadata(data) {
        if let Some(cfg) = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get("unipose9d.config"))
        {
            let _ = serde_json::from_str::<unipose9d::model::config::ModelConfig>(cfg);
        }
    }
    if let Ok(st) = safetensors::SafeTensors::deserialize(data) {
        for (_, t) in st.tensors() {
            let _ = t.data().len();
        }
    }
});
