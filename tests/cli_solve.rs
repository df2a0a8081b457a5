//! `unipose9d solve`: runs the binary on the shipped sample and on bad inputs.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_unipose9d"))
}

fn sample() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/samples/pairs.json"))
}

fn truth() -> Value {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/samples/pairs_truth.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn mat(v: &Value) -> [[f64; 3]; 3] {
    serde_json::from_value(v.clone()).unwrap()
}

fn vec3(v: &Value) -> [f64; 3] {
    serde_json::from_value(v.clone()).unwrap()
}

fn rotation_error_deg(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> f64 {
    // trace(Aᵀ B) = 1 + 2 cos θ
    let mut tr = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            tr += a[i][j] * b[i][j];
        }
    }
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn solves_the_shipped_sample_to_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pose.json");
    let o = bin()
        .args(["solve", "--input"])
        .arg(sample())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pose: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let t = truth();
    assert_eq!(pose["schema_version"], 1);
    let rot_err = rotation_error_deg(
        mat(&pose["rotation"]),
        mat(&t["camera_from_object"]["rotation"]),
    );
    assert!(rot_err < 2.0, "rotation error {rot_err}°");
    let (a, b) = (
        vec3(&pose["translation"]),
        vec3(&t["camera_from_object"]["translation"]),
    );
    let size = vec3(&t["camera_from_object"]["size"]);
    let longest = size.iter().cloned().fold(0.0, f64::max);
    let terr = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    assert!(terr < 0.02 * longest, "translation error {terr} m");
    let s = vec3(&pose["size"]);
    for i in 0..3 {
        assert!((s[i] - size[i]).abs() < 1e-9);
    }
    assert_eq!(pose["hops"].as_array().unwrap().len(), 3);
    assert_eq!(pose["weak"], false);
    let mask = pose["inlier_mask"].as_str().unwrap();
    assert_eq!(mask.len(), 512);
    assert_eq!(
        mask.matches('1').count() as u64,
        pose["inliers"].as_u64().unwrap()
    );
    assert!(pose["inlier_ratio"].as_f64().unwrap() > 0.5);
}

#[test]
fn same_output_for_one_and_two_threads() {
    let run = |threads: &str| {
        let o = bin()
            .args(["solve", "--seed", "11", "--input"])
            .arg(sample())
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(o.status.success());
        o.stdout
    };
    let one = run("1");
    assert_eq!(one, run("2"));
    assert_eq!(one, run("3"));
    let v: Value = serde_json::from_slice(&one).unwrap();
    assert_eq!(v["seed"], 11);
}

fn fails_with(input: &str, needle: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.json");
    std::fs::write(&path, input).unwrap();
    let o = bin()
        .args(["solve", "--input"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.json"),
        "error does not name the file: {err}"
    );
    assert!(err.contains(needle), "expected {needle:?} in: {err}");
}

#[test]
fn bad_inputs_fail_with_a_named_reason() {
    fails_with("{", "not a pairs JSON");
    fails_with(
        r#"{"points_1": [[0,0,1]], "points_2": [[0,0,1.1]], "nocs_1": [[0,0,0]],
            "nocs_2": [[0,0,0.2]], "sizes": [[0.1,0.1,0.1]]}"#,
        "too few pairs",
    );
    fails_with(
        r#"{"points_1": [[0,0,1],[0,0,1]], "points_2": [[0,0,1.1],[0,0,1.1]], "nocs_1": [[0,0,0]],
            "nocs_2": [[0,0,0.2],[0,0,0.2]], "sizes": [[0.1,0.1,0.1],[0.1,0.1,0.1]]}"#,
        "nocs_1 has 1 pairs",
    );
    fails_with(
        r#"{"points_1": [[0,0,1],[0,0,1]], "points_2": [[0,0,1.1],[0,0,1.1]], "nocs_1": [[0,0,0],[0,0,0]],
            "nocs_2": [[0,0,0],[0,0,0.0001]], "sizes": [[0.1,0.1,0.1],[0.1,0.1,0.1]]}"#,
        "degenerate",
    );
    fails_with(
        r#"{"points_1": [[0,0,1],[0,0,1]], "points_2": [[0,0,1.1],[0,0,1.1]], "nocs_1": [[0,0,0],[0,0,0]],
            "nocs_2": [[0,0,0.2],[0,0,0.2]], "sizes": [[0.1,0.1,0.1],[0.1,0.1,0.1]], "config": {"hops": 0}}"#,
        "hops",
    );
    let o = bin()
        .args(["solve", "--input", "/nonexistent/pairs.json"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/pairs.json"));
}
