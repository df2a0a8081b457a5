//! The C ABI called as C would call it: null pointers and bad sizes give codes and messages
//! (never a crash), and the shipped sample gives the library's poses bit for bit.

use std::ffi::{CStr, CString};
use std::path::PathBuf;
use std::ptr::{null, null_mut};

use unipose9d_c::*;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn cpath(rel: &str) -> CString {
    CString::new(root().join(rel).to_str().unwrap()).unwrap()
}

fn last_error() -> String {
    unsafe { CStr::from_ptr(unipose9d_last_error()) }
        .to_str()
        .unwrap()
        .to_string()
}

struct Sample {
    w: u32,
    h: u32,
    rgb: Vec<u8>,
    depth: Vec<u16>,
    masks: Vec<Vec<u8>>,
    k: [f64; 4],
}

fn read_sample() -> Sample {
    let (mut w, mut h) = (0u32, 0u32);
    let p = cpath("samples/synth/rgb.png");
    let n = unsafe { unipose9d_read_rgb(p.as_ptr(), null_mut(), 0, &mut w, &mut h) };
    assert_eq!(n, i64::from(w * h * 3));
    let mut rgb = vec![0u8; n as usize];
    assert_eq!(
        unsafe { unipose9d_read_rgb(p.as_ptr(), rgb.as_mut_ptr(), rgb.len(), &mut w, &mut h) },
        n
    );
    let mut depth = vec![0u16; (w * h) as usize];
    let p = cpath("samples/synth/depth.png");
    let got = unsafe {
        unipose9d_read_depth(p.as_ptr(), depth.as_mut_ptr(), depth.len(), &mut w, &mut h)
    };
    assert_eq!(got, i64::from(w * h));
    let masks = ["samples/synth/mask_0.png", "samples/synth/mask_1.png"]
        .iter()
        .map(|m| {
            let mut v = vec![0u8; (w * h) as usize];
            let p = cpath(m);
            let got =
                unsafe { unipose9d_read_mask(p.as_ptr(), v.as_mut_ptr(), v.len(), &mut w, &mut h) };
            assert_eq!(got, i64::from(w * h));
            v
        })
        .collect();
    let mut k = [0.0; 4];
    let p = cpath("samples/synth/intrinsics.json");
    assert_eq!(
        unsafe { unipose9d_read_intrinsics(p.as_ptr(), k.as_mut_ptr()) },
        0
    );
    Sample {
        w,
        h,
        rgb,
        depth,
        masks,
        k,
    }
}

fn new_estimator(config: Option<&str>) -> *mut unipose9d_estimator {
    let w = cpath("weights/unipose9d.safetensors");
    let c = config.map(|c| CString::new(c).unwrap());
    let est =
        unsafe { unipose9d_estimator_new(w.as_ptr(), c.as_ref().map_or(null(), |c| c.as_ptr())) };
    assert!(!est.is_null(), "{}", last_error());
    est
}

/// Calls `unipose9d_estimate_rgbd` on the sample with the given masks.
fn estimate(
    est: *const unipose9d_estimator,
    s: &Sample,
    masks: &[*const u8],
) -> (i32, Vec<unipose9d_pose>) {
    let mut out = vec![unipose9d_pose::default(); masks.len()];
    let n = unsafe {
        unipose9d_estimate_rgbd(
            est,
            s.w,
            s.h,
            s.rgb.as_ptr(),
            s.w as usize * 3,
            s.depth.as_ptr(),
            s.w as usize * 2,
            1.0,
            s.k[0],
            s.k[1],
            s.k[2],
            s.k[3],
            masks.as_ptr(),
            masks.len(),
            0,
            out.as_mut_ptr(),
        )
    };
    (n, out)
}

#[test]
fn sample_poses_equal_the_library_and_failures_are_per_object() {
    let s = read_sample();
    let est = new_estimator(Some(r#"{"num_pairs": 512, "threads": 1}"#));
    let empty = vec![0u8; s.masks[0].len()];
    let ptrs = [s.masks[0].as_ptr(), empty.as_ptr(), s.masks[1].as_ptr()];
    let (n, out) = estimate(est, &s, &ptrs);
    assert_eq!(n, 2, "{}", last_error());
    assert_eq!(out[1].ok, 0);
    assert_eq!(out[1].rotation, [0.0; 9]);
    assert!(
        last_error().contains("object 1") && last_error().contains("empty"),
        "{}",
        last_error()
    );

    // The same through the Rust API.
    let cfg = unipose9d::EstimatorConfig {
        num_pairs: 512,
        ..Default::default()
    };
    let lib =
        unipose9d::Estimator::load(root().join("weights/unipose9d.safetensors"), cfg).unwrap();
    let frame = unipose9d::Frame::load(
        root().join("samples/synth/rgb.png"),
        root().join("samples/synth/depth.png"),
        1.0,
        root().join("samples/synth/intrinsics.json"),
        None,
    )
    .unwrap();
    // Object k draws from stream k, so the empty mask stays in the middle here too.
    let load = |m: &str| unipose9d::io::load_mask(root().join("samples/synth").join(m)).unwrap();
    let blank = unipose9d::Mask::from_raw(s.w as usize, s.h as usize, vec![false; empty.len()]);
    let masks = [load("mask_0.png"), blank.unwrap(), load("mask_1.png")];
    let want = lib.estimate(&frame, &masks);
    assert!(want[1].is_err());
    for (o, w) in [(&out[0], &want[0]), (&out[2], &want[2])] {
        let w = w.as_ref().unwrap();
        assert_eq!(o.ok, 1);
        let p = &w.camera_from_object;
        let rot: Vec<f64> = p.rotation_rows().iter().flatten().copied().collect();
        assert_eq!(o.rotation.to_vec(), rot);
        assert_eq!(o.translation, p.translation.to_array());
        assert_eq!(o.size, p.size.to_array());
        assert_eq!(o.inlier_ratio, w.inlier_ratio);
        // The shipped weights carry a confidence model: the library's value, in [0, 1].
        let c = w.confidence.expect("the shipped weights are calibrated");
        assert!((0.0..=1.0).contains(&c));
        assert_eq!(o.confidence, c);
    }
    unsafe { unipose9d_estimator_free(est) };
}

#[test]
fn null_pointers_and_bad_sizes_are_codes_with_messages() {
    let s = read_sample();
    // A null weights path, a missing file, bad config JSON.
    assert!(unsafe { unipose9d_estimator_new(null(), null()) }.is_null());
    assert!(last_error().contains("weights_path"), "{}", last_error());
    let missing = CString::new("/nonexistent/w.safetensors").unwrap();
    assert!(unsafe { unipose9d_estimator_new(missing.as_ptr(), null()) }.is_null());
    assert!(
        last_error().contains("/nonexistent/w.safetensors"),
        "{}",
        last_error()
    );
    let w = cpath("weights/unipose9d.safetensors");
    let bad = CString::new(r#"{"num_pairs": 1}"#).unwrap();
    assert!(unsafe { unipose9d_estimator_new(w.as_ptr(), bad.as_ptr()) }.is_null());
    assert!(last_error().contains("num_pairs"), "{}", last_error());

    let est = new_estimator(Some(r#"{"num_pairs": 64, "threads": 1}"#));
    let m = [s.masks[0].as_ptr()];
    let mut out = [unipose9d_pose::default()];
    let call = |est: *const unipose9d_estimator,
                rgb: *const u8,
                rgb_stride: usize,
                depth: *const u16,
                fx: f64,
                masks: *const *const u8,
                out: *mut unipose9d_pose| unsafe {
        unipose9d_estimate_rgbd(
            est,
            s.w,
            s.h,
            rgb,
            rgb_stride,
            depth,
            s.w as usize * 2,
            1.0,
            fx,
            s.k[1],
            s.k[2],
            s.k[3],
            masks,
            1,
            0,
            out,
        )
    };
    let (rgb, depth, fx, o) = (s.rgb.as_ptr(), s.depth.as_ptr(), s.k[0], out.as_mut_ptr());
    let ws = s.w as usize * 3;
    assert_eq!(
        call(null(), rgb, ws, depth, fx, m.as_ptr(), o),
        UNIPOSE9D_ERR_NULL
    );
    assert!(last_error().contains("estimator"));
    assert_eq!(
        call(est, null(), ws, depth, fx, m.as_ptr(), o),
        UNIPOSE9D_ERR_NULL
    );
    assert!(last_error().contains("rgb"));
    assert_eq!(
        call(est, rgb, ws, null(), fx, m.as_ptr(), o),
        UNIPOSE9D_ERR_NULL
    );
    assert_eq!(call(est, rgb, ws, depth, fx, null(), o), UNIPOSE9D_ERR_NULL);
    assert_eq!(
        call(est, rgb, ws, depth, fx, m.as_ptr(), null_mut()),
        UNIPOSE9D_ERR_NULL
    );
    let null_mask = [null::<u8>()];
    assert_eq!(
        call(est, rgb, ws, depth, fx, null_mask.as_ptr(), o),
        UNIPOSE9D_ERR_NULL
    );
    assert!(last_error().contains("masks[0]"), "{}", last_error());
    // A stride shorter than a row, non-finite intrinsics.
    assert_eq!(
        call(est, rgb, ws - 1, depth, fx, m.as_ptr(), o),
        UNIPOSE9D_ERR_INVALID
    );
    assert!(last_error().contains("stride"), "{}", last_error());
    assert_eq!(
        call(est, rgb, ws, depth, f64::NAN, m.as_ptr(), o),
        UNIPOSE9D_ERR_INVALID
    );
    assert!(last_error().contains("fx"), "{}", last_error());
    // Buffers that are too small for the reader.
    let (mut w, mut h) = (0, 0);
    let p = cpath("samples/synth/rgb.png");
    let mut small = [0u8; 4];
    let r = unsafe { unipose9d_read_rgb(p.as_ptr(), small.as_mut_ptr(), 4, &mut w, &mut h) };
    assert_eq!(r, i64::from(UNIPOSE9D_ERR_CAPACITY));
    assert_eq!(
        unsafe { unipose9d_read_rgb(null(), null_mut(), 0, &mut w, &mut h) },
        -1
    );
    unsafe { unipose9d_estimator_free(est) };
    unsafe { unipose9d_estimator_free(null_mut()) };
    let v = unsafe { CStr::from_ptr(unipose9d_version()) };
    assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
}
