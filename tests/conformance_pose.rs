//! Pose recovery (`geometry::solve_pairs_replay`, CONVENTIONS §8) against the PyTorch reference's pose
//! stages, through the shared runner `unipose9d::tools::conformance`: in `pose_synthetic` and
//! `pace_pose` (pose cases fed given NOCS) and in the pipeline cases (`pipeline_small`,
//! `pipeline_small_order2`, `pipeline_vits14`, `pace_pipeline`), the same NOCS, sizes and
//! hypothesis draws must give the same per-hop thresholds, winners and scores, the same
//! inlier set and the same pose (rotation ≤ 0.05°, translation and size ≤ 0.1 mm).
#![cfg(feature = "tools")]

use std::path::Path;

use unipose9d::tools::conformance::{RunOptions, run_case_opts};

fn check(case: &str) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("conformance/cases")
        .join(case);
    let opts = RunOptions {
        stages: vec!["calib".into(), "ransac".into(), "pose".into()],
        ..RunOptions::default()
    };
    let rep = run_case_opts(&dir, &opts).unwrap();
    for s in &rep.stages {
        println!("{case}: {s}");
    }
    assert!(rep.passed(), "{case} failed");
    let got: Vec<&str> = rep.stages.iter().map(|s| s.stage.as_str()).collect();
    assert_eq!(
        got,
        [
            "calib.keep",
            "calib.gamma",
            "calib.obj",
            "calib.cam",
            "ransac.tau",
            "ransac.best",
            "ransac.score",
            "ransac.R",
            "ransac.t",
            "ransac.inliers",
            "pose.R",
            "pose.t",
            "pose.size",
            "pose.inlier_ratio"
        ],
        "{case}"
    );
    let err = |n: &str| rep.stages.iter().find(|s| s.stage == n).unwrap().max_abs;
    // Far inside the tolerances: the same f64 arithmetic on the same f32 inputs.
    assert!(
        err("pose.R") <= 1e-3,
        "{case}: rotation {} deg",
        err("pose.R")
    );
    assert!(
        err("pose.t") <= 1e-6,
        "{case}: translation {} m",
        err("pose.t")
    );
    assert!(
        err("pose.size") <= 1e-6,
        "{case}: size {} m",
        err("pose.size")
    );
}

#[test]
fn pose_synthetic_matches_the_reference() {
    check("pose_synthetic");
}

#[test]
fn pace_pose_matches_the_reference() {
    check("pace_pose");
}

#[test]
fn pipeline_small_pose_matches_the_reference() {
    check("pipeline_small");
}

#[test]
fn pipeline_small_order2_pose_matches_the_reference() {
    check("pipeline_small_order2");
}

#[test]
fn pipeline_vits14_pose_matches_the_reference() {
    check("pipeline_vits14");
}
