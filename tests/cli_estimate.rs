//! `unipose9d estimate` on the committed sample frame (`samples/synth/`) with golden random-init
//! weights of the `small` network written to a temporary file: the pose is meaningless, but the
//! JSON schema, finiteness, orthonormal rotations and the overlay are checked for real.

use std::path::Path;

mod common;
use common::{estimate, estimate_owned, s, sample, sample_frame_args, weights};

#[test]
fn estimate_writes_pose_json_and_overlay() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let out = dir.path().join("pose.json");
    let overlay = dir.path().join("overlay.png");
    let mut args = sample_frame_args(&["mask_0.png", "mask_1.png"], &w);
    args.extend(
        [
            "--seed",
            "3",
            "--depth-predicted",
            "--out",
            &s(&out),
            "--overlay",
            &s(&overlay),
        ]
        .map(String::from),
    );
    let o = estimate_owned(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["schema"], "unipose9d.estimate");
    assert_eq!(v["schema_version"], 2);
    assert_eq!(v["inputs"]["depth_predicted"], true);
    assert_eq!(v["config"]["seed"], 3);
    let objs = v["objects"].as_array().unwrap();
    assert_eq!(objs.len(), 2);
    for o in objs {
        assert_eq!(o["ok"], true);
        let pose = &o["camera_from_object"];
        let r: Vec<Vec<f64>> = serde_json::from_value(pose["rotation"].clone()).unwrap();
        let t: Vec<f64> = serde_json::from_value(pose["translation"].clone()).unwrap();
        let sz: Vec<f64> = serde_json::from_value(pose["size"].clone()).unwrap();
        assert!(t.iter().chain(&sz).all(|x| x.is_finite()));
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-6, "R Rᵀ[{i}][{j}] = {dot}");
            }
        }
        let ratio = o["estimate"]["inlier_ratio"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&ratio));
        assert_eq!(o["estimate"]["hops"].as_array().unwrap().len(), 3);
        assert!(o["matrix4"].is_array() && o["quaternion_wxyz"].is_array());
    }
    let a = image::open(sample("rgb.png")).unwrap().to_rgb8();
    let b = image::open(&overlay).unwrap().to_rgb8();
    assert_eq!(a.dimensions(), b.dimensions());
    assert_ne!(a.as_raw(), b.as_raw(), "overlay equals the input");
}

#[test]
fn estimate_reports_bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let out = dir.path().join("pose.json");
    // Missing RGB file: non-zero exit naming the file, nothing written.
    let o = estimate(&[
        "--rgb",
        "/nonexistent/rgb.png",
        "--depth",
        &s(&sample("depth.png")),
        "--mask",
        &s(&sample("mask_0.png")),
        "--intrinsics",
        &s(&sample("intrinsics.json")),
        "--weights",
        &s(&w),
        "--out",
        &s(&out),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/rgb.png"));
    assert!(!out.exists());

    // An empty mask next to a good one: exit ≠ 0, but the good object is in the JSON.
    let empty = dir.path().join("empty.png");
    image::GrayImage::new(320, 240).save(&empty).unwrap();
    let o = estimate(&[
        "--rgb",
        &s(&sample("rgb.png")),
        "--depth",
        &s(&sample("depth.png")),
        "--mask",
        &s(&sample("mask_0.png")),
        "--mask",
        &s(&empty),
        "--intrinsics",
        &s(&sample("intrinsics.json")),
        "--weights",
        &s(&w),
        "--preset",
        "fast",
        "--out",
        &s(&out),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("empty"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["objects"][0]["ok"], true);
    assert_eq!(v["objects"][1]["ok"], false);
    assert!(v["objects"][1]["error"].as_str().unwrap().contains("empty"));

    // Missing weights.
    let o = estimate(&[
        "--rgb",
        &s(&sample("rgb.png")),
        "--depth",
        &s(&sample("depth.png")),
        "--mask",
        &s(&sample("mask_0.png")),
        "--intrinsics",
        &s(&sample("intrinsics.json")),
        "--weights",
        "/nonexistent/w.safetensors",
        "--out",
        &s(&out),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/w.safetensors"));
}

#[test]
fn estimate_frame_of_a_bop_scene_compares_with_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let out = dir.path().join("pose.json");
    let o = estimate(&[
        "--frame",
        &s(&sample("000000")),
        "--image-id",
        "0",
        "--weights",
        &s(&w),
        "--preset",
        "fast",
        "--out",
        &s(&out),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Four objects in the committed scene, each printed next to its ground truth.
    assert_eq!(stdout.matches("ground truth  t = ").count(), 4, "{stdout}");
    assert_eq!(stdout.matches("errors: rotation ").count(), 4, "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let objs = v["objects"].as_array().unwrap();
    assert_eq!(objs.len(), 4);
    let classes: Vec<&str> = objs
        .iter()
        .map(|o| o["truth"]["class_name"].as_str().unwrap())
        .collect();
    assert_eq!(classes, ["chair", "mug", "brick", "cone"]);
    for o in objs {
        let t = &o["truth"];
        let deg = t["rotation_error_deg"].as_f64().unwrap();
        assert!((0.0..=180.0).contains(&deg));
        assert!(t["translation_error_cm"].as_f64().unwrap().is_finite());
        let iou = t["iou"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&iou));
    }
    assert!(v["inputs"]["rgb"].as_str().unwrap().ends_with("000000.jpg"));
    // A frame id that is not there names the folder.
    let o = estimate(&[
        "--frame",
        &s(&sample("000000")),
        "--image-id",
        "7",
        "--weights",
        &s(&w),
        "--out",
        &s(&out),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("000000") && err.contains("image id 7"),
        "{err}"
    );
}

/// `--precision bf16` runs the bf16 tier and the JSON says what ran; an unknown precision is
/// refused before anything is written.
#[test]
fn estimate_precision_bf16_reports_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let run = |precision: &str, out: &Path| {
        let mut args = sample_frame_args(&["mask_0.png"], &w);
        args.extend(["--precision", precision, "--out", &s(out)].map(String::from));
        estimate_owned(&args)
    };
    let out = dir.path().join("bf16.json");
    let o = run("bf16", &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["config"]["precision"], "bf16");
    assert_eq!(v["kernels"]["precision"], "bf16");
    let path = v["kernels"]["matmul"].as_str().unwrap();
    assert!(["amx", "avx512-bf16", "f32"].contains(&path), "{path}");
    if unipose9d::model::MatmulPath::Amx.supported() {
        assert_eq!(path, "amx");
    }
    assert_eq!(v["objects"][0]["ok"], true);
    let bad = dir.path().join("bad.json");
    let o = run("fp8", &bad);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown precision"));
    assert!(!bad.exists());
}

/// `--bf16 emulated` runs the bf16 tier's rounding on any CPU and says so; its pose is the f32
/// pose moved by the rounding only (same seed and draws): within 2° and 5 mm on the sample. An
/// unknown choice is refused before anything is written.
#[test]
fn estimate_bf16_emulated_runs_everywhere_and_stays_near_f32() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let run = |extra: &[&str], out: &Path| {
        let mut args = sample_frame_args(&["mask_0.png"], &w);
        args.extend(extra.iter().map(|a| a.to_string()));
        args.extend(["--out".to_string(), s(out)]);
        estimate_owned(&args)
    };
    let (f32_out, emu_out) = (dir.path().join("f32.json"), dir.path().join("emu.json"));
    let o = run(&[], &f32_out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&["--precision", "bf16", "--bf16", "emulated"], &emu_out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (a, b) = (read(&f32_out), read(&emu_out));
    assert_eq!(b["kernels"]["matmul"], "bf16-emulated");
    assert_eq!(b["config"]["kernels"]["bf16"], "emulated");
    let pose = |v: &serde_json::Value| -> ([[f64; 3]; 3], Vec<f64>) {
        let p = &v["objects"][0]["camera_from_object"];
        let r: [[f64; 3]; 3] = serde_json::from_value(p["rotation"].clone()).unwrap();
        let t = p["translation"].as_array().unwrap();
        (r, t.iter().map(|x| x.as_f64().unwrap()).collect())
    };
    let ((ra, ta), (rb, tb)) = (pose(&a), pose(&b));
    let angle = unipose9d::geometry::symmetry::rotation_error_deg(
        &unipose9d::geometry::mat3_from_rows(ra),
        &unipose9d::geometry::mat3_from_rows(rb),
    );
    let dt = ta
        .iter()
        .zip(&tb)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        angle < 2.0 && dt < 5e-3,
        "bf16 emulated moved the pose by {angle}° and {dt} m"
    );
    assert!(ra != rb, "the emulated run must differ from f32 (rounding)");
    // Emulation without the bf16 tier does nothing, and says so.
    let plain = dir.path().join("plain.json");
    let o = run(&["--bf16", "emulated"], &plain);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("has no effect at precision f32"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(read(&plain)["kernels"]["matmul"], "f32");
    let bad = dir.path().join("bad.json");
    let o = run(&["--precision", "bf16", "--bf16", "fake"], &bad);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown bf16 choice"));
    assert!(!bad.exists());
}
