//! Intrinsics JSON parser (fx/K/cam_K/scene_camera.json): never panics; accepted intrinsics are
//! finite with positive focal lengths.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for id in [None, Some(0)] {
        if let Ok(k) = unipose9d::io::parse_intrinsics(data, id) {
            assert!(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite());
            assert!(k.fx.is_finite() && k.fy.is_finite());
        }
    }
    let _ = unipose9d::io::parse_scene_camera(data, "<fuzz>");
});
