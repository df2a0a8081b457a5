//! Mask PNG parsers (binary and instance id): never panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = unipose9d::io::decode_mask(data) {
        assert_eq!(m.data.len(), m.width * m.height);
        let _ = m.bbox();
    }
    let id = data.first().copied().unwrap_or(1) as u16;
    let _ = unipose9d::io::decode_mask_id(data, id);
});
