//! The shipped default model (`weights/unipose9d.safetensors`, `weights/README.md`): it loads with
//! its config, and the README's main command on the committed synthetic frame
//! (`samples/synth/000000`, a seed the model never saw) really estimates poses — each error is
//! bounded near what was measured when the weights were committed, so a change that breaks the
//! model, the preprocessing or the pose recovery fails here.

use std::path::{Path, PathBuf};
use std::process::Command;

use unipose9d::estimator::{Estimator, EstimatorConfig};

/// Bounds on the sample frame's four objects (median over the objects), near what the committed
/// weights measure (see `weights/README.md`, "README sample").
/// Measured: translation 0.49 / 1.59 / 3.63 / 0.95 cm (median 1.27), rotation 6.1° / 39.4° /
/// 89.6° / 4.9° (median 22.8°), IoU 0.40 / 0.52 / 0.32 / 0.54 (median 0.462); confidence
/// 0.61 / 0.63 / 0.08 / 0.77.
const MAX_MEDIAN_CM: f64 = 1.5;
const MAX_MEDIAN_DEG: f64 = 26.0;
const MIN_MEDIAN_IOU: f64 = 0.42;
/// The committed weights carry a confidence model: every object's confidence is in [0, 1], and
/// the worst object (the brick, 90° off) gets the lowest.
const MAX_WORST_CONFIDENCE: f64 = 0.2;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn shipped_weights_load_with_their_config() {
    let est = Estimator::load(
        root().join("weights/unipose9d.safetensors"),
        EstimatorConfig::paper(),
    )
    .unwrap();
    let m = est.model_config();
    assert_eq!(m.vit.embed_dim, 96);
    assert_eq!(m.vit.depth, 4);
    assert_eq!(m.image_size, 112);
    assert_eq!(m.pointnet.neighbours, vec![8, 16, 32]);
    assert_eq!(m.gm_components, 8);
}

#[test]
fn readme_main_command_estimates_the_sample_frame() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pose.json");
    let overlay = dir.path().join("overlay.png");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // Exactly the README's command (default weights path, relative to the checkout).
    let o = Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .current_dir(root())
        .args(["estimate", "--frame", "samples/synth/000000", "--out"])
        .arg(s(&out))
        .args(["--overlay", &s(&overlay)])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(stdout.matches("ground truth  t = ").count(), 4, "{stdout}");
    assert!(overlay.is_file());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let objs = v["objects"].as_array().unwrap();
    assert_eq!(objs.len(), 4);
    let mut cm = Vec::new();
    let mut deg = Vec::new();
    let mut iou = Vec::new();
    let mut conf = Vec::new();
    for o in objs {
        let t = &o["truth"];
        cm.push(t["translation_error_cm"].as_f64().unwrap());
        deg.push(t["rotation_error_deg"].as_f64().unwrap());
        iou.push(t["iou"].as_f64().unwrap());
        let c = o["estimate"]["confidence"]
            .as_f64()
            .expect("the shipped weights carry a confidence model");
        assert!((0.0..=1.0).contains(&c), "confidence {c}");
        conf.push((c, t["rotation_error_deg"].as_f64().unwrap()));
        let size: Vec<f64> = o["camera_from_object"]["size"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert!(size.iter().all(|&x| x > 0.01 && x < 1.0), "size {size:?}");
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        0.5 * (v[1] + v[2])
    };
    let (mcm, mdeg, miou) = (med(&mut cm), med(&mut deg), med(&mut iou));
    eprintln!("sample frame: median translation {mcm:.2} cm, rotation {mdeg:.1}°, IoU {miou:.2}");
    assert!(mcm < MAX_MEDIAN_CM, "median translation error {mcm} cm");
    assert!(mdeg < MAX_MEDIAN_DEG, "median rotation error {mdeg}°");
    assert!(miou > MIN_MEDIAN_IOU, "median IoU {miou}");
    let worst = conf.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    let lowest = conf.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    assert_eq!(
        worst.0, lowest,
        "the worst pose gets the lowest confidence: {conf:?}"
    );
    assert!(worst.0 < MAX_WORST_CONFIDENCE, "{conf:?}");
}
