//! Full-pipeline golden cases: the engine, fed the reference's draws (pairs, initial noise,
//! RANSAC hypotheses) and network inputs, must reproduce the PyTorch reference's sampler
//! trajectory, NOCS, per-hop RANSAC integers and final pose (`conformance/README.md`,
//! "Pipeline cases"), through the shared runner `unipose9d::tools::conformance` (the one
//! `unipose9d golden` uses).
#![cfg(feature = "tools")]

use std::path::Path;

use unipose9d::tools::conformance::{CaseReport, run_case};

fn run(name: &str) -> CaseReport {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("conformance/cases")
        .join(name);
    let rep = run_case(&dir).unwrap();
    for s in &rep.stages {
        println!("{s}");
    }
    assert!(rep.skipped.is_none(), "{name}: {:?}", rep.skipped);
    assert!(rep.passed(), "{name} failed");
    rep
}

fn max_abs(rep: &CaseReport, stage: &str) -> f64 {
    rep.stages
        .iter()
        .find(|s| s.stage == stage)
        .unwrap_or_else(|| panic!("{}: no stage {stage}", rep.name))
        .max_abs
}

/// The stages every pipeline case compares, the sampler's and the pose's in particular.
fn check(name: &str) {
    let rep = run(name);
    for stage in [
        "box.size",
        "sampler.x",
        "sampler.nocs",
        "calib.keep",
        "ransac.best",
        "ransac.score",
        "ransac.inliers",
        "pose.R",
        "pose.t",
        "pose.size",
        "pose.inlier_ratio",
    ] {
        assert!(
            rep.stages.iter().any(|s| s.stage == stage),
            "{name}: {stage} not compared"
        );
    }
    // Integer stages are exact; the tolerances are the pipeline cases' (NOCS 1e-3, 0.05°, 0.1 mm).
    for stage in [
        "calib.keep",
        "ransac.best",
        "ransac.score",
        "ransac.inliers",
    ] {
        assert_eq!(max_abs(&rep, stage), 0.0, "{name}: {stage}");
    }
    assert!(max_abs(&rep, "sampler.x") <= 1e-3);
    assert!(max_abs(&rep, "pose.R") <= 0.05);
    assert!(max_abs(&rep, "pose.t") <= 1e-4);
}

#[test]
fn pipeline_vits14_matches_the_reference() {
    check("pipeline_vits14");
}

#[test]
fn pipeline_small_matches_the_reference() {
    check("pipeline_small");
}

#[test]
fn pipeline_small_order2_matches_the_reference() {
    check("pipeline_small_order2");
}

#[test]
fn pace_pipeline_matches_the_reference_from_the_frame_files() {
    // Starts from the recorded PNG files: the preprocessing stages are compared too.
    check("pace_pipeline");
    let rep = run("pace_pipeline");
    assert_eq!(max_abs(&rep, "preprocess.valid_count"), 0.0);
}
