//! Pose hypotheses through the CLI with the shipped weights on the committed sample frame
//! (`samples/synth/000000`): the default (one hypothesis) reproduces, field for field and bit for
//! bit, the estimates pinned before hypotheses existed (`tests/data/sample_estimate_m1.json`,
//! re-recorded since when the weights or the arithmetic changed; its note says when);
//! `--hypotheses 4` keeps those estimates as the top hypothesis and adds up to three more, in
//! decreasing claimed inliers, with weights summing to 1, and the overlay draws them.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn estimate(dir: &Path, extra: &[&str]) -> (Value, PathBuf) {
    let out = dir.join("pose.json");
    let overlay = dir.join("overlay.png");
    let o = Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .current_dir(root())
        .args(["estimate", "--frame", "samples/synth/000000", "--out"])
        .arg(&out)
        .arg("--overlay")
        .arg(&overlay)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    (v, overlay)
}

/// Every pinned field of the estimate (all but `timings` and `hypotheses`) equals the reference.
fn assert_pinned(v: &Value) {
    let pinned: Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("tests/data/sample_estimate_m1.json")).unwrap(),
    )
    .unwrap();
    let want = pinned["objects"].as_array().unwrap();
    let got = v["objects"].as_array().unwrap();
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        for (k, wv) in w.as_object().unwrap() {
            assert_eq!(&g["estimate"][k], wv, "object {}: field {k}", g["index"]);
        }
        assert_eq!(g["camera_from_object"], w["camera_from_object"]);
    }
}

#[test]
fn default_is_the_pinned_single_pose_output() {
    let dir = tempfile::tempdir().unwrap();
    let (v, _) = estimate(dir.path(), &[]);
    assert_eq!(v["schema_version"], 2);
    assert_eq!(v["config"]["hypotheses"], 1);
    assert_pinned(&v);
    for o in v["objects"].as_array().unwrap() {
        let h = o["estimate"]["hypotheses"].as_array().unwrap();
        assert_eq!(h.len(), 1);
        assert_eq!(h[0]["camera_from_object"], o["camera_from_object"]);
        assert_eq!(h[0]["weight"], 1.0);
    }
}

#[test]
fn four_hypotheses_keep_the_top_pose_and_rank_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let (v1, overlay1) = estimate(dir.path(), &[]);
    let one = std::fs::read(&overlay1).unwrap();
    let (v, overlay) = estimate(dir.path(), &["--hypotheses", "4"]);
    assert_eq!(v["config"]["hypotheses"], 4);
    assert_pinned(&v);
    let mut extra = 0;
    for o in v["objects"].as_array().unwrap() {
        let h = o["estimate"]["hypotheses"].as_array().unwrap();
        assert!((1..=4).contains(&h.len()));
        extra += h.len() - 1;
        assert_eq!(h[0]["camera_from_object"], o["camera_from_object"]);
        let w: Vec<f64> = h.iter().map(|x| x["weight"].as_f64().unwrap()).collect();
        let n: Vec<u64> = h.iter().map(|x| x["inliers"].as_u64().unwrap()).collect();
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{w:?}");
        // The first is the N-hop solution; the others come in decreasing claimed inliers.
        assert!(n[1..].windows(2).all(|p| p[0] >= p[1]), "not ranked: {n:?}");
        assert_eq!(n[0], {
            let r = o["estimate"]["inlier_ratio"].as_f64().unwrap();
            let k = o["estimate"]["kept_pairs"].as_f64().unwrap();
            (r * k).round() as u64
        });
    }
    // The sample's ambiguous objects (76° and 100° off at top-1) get alternatives, and they are
    // drawn: the overlay differs from the single-pose one.
    assert!(extra >= 2, "only {extra} alternative hypotheses");
    assert_ne!(std::fs::read(&overlay).unwrap(), one);
    let _ = v1;
}

#[test]
fn bad_hypothesis_count_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pose.json");
    let o = Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .current_dir(root())
        .args([
            "estimate",
            "--frame",
            "samples/synth/000000",
            "--hypotheses",
            "0",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("hypotheses"));
    assert!(!out.exists());
}
