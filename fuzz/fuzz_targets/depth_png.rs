//! 16-bit depth PNG parser (also the NOCS 3-channel encoding path): never panics.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(d) = unipose9d::io::decode_depth_png(data, 1.0) {
        assert_eq!(d.data.len(), d.width * d.height);
        assert!(d.data.iter().all(|z| z.is_finite() && *z >= 0.0));
    }
});
