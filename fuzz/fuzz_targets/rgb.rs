//! RGB (PNG/JPEG) parser: never panics.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(img) = unipose9d::io::decode_rgb(data) {
        assert_eq!(img.data.len(), img.width * img.height * 3);
    }
});
