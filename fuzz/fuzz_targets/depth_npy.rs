//! `.npy` depth parser: never panics; an accepted array has the declared size.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(d) = unipose9d::io::npy::decode_depth_npy(data, 1.0) {
        assert_eq!(d.data.len(), d.width * d.height);
    }
});
