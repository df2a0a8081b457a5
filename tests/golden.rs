//! Runs every committed golden case (`conformance/cases/`) of every kind through the same runner
//! as `unipose9d golden` (`unipose9d::tools::conformance`): each stage must be within its
//! tolerance, and the network and pipeline cases again in the bf16 tier within their
//! `tolerances_bf16`.
#![cfg(feature = "tools")]

use std::path::Path;

use unipose9d::model::MatmulPath;
use unipose9d::model::kernels::select::{Bf16Choice, IsaCap};
use unipose9d::tools::conformance::{RunOptions, bf16_options, case_dirs, run_case, run_case_opts};

fn cases_root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/conformance/cases"))
}

fn check(name: &str) {
    let dir = cases_root().join(name);
    let rep = run_case(&dir).unwrap_or_else(|e| panic!("case {name}: {e}"));
    let mut text = String::new();
    for s in &rep.stages {
        text.push_str(&format!("{s}\n"));
    }
    println!("{name} ({}):\n{text}", rep.kind);
    assert!(rep.skipped.is_none(), "{name} not run: {:?}", rep.skipped);
    assert!(rep.passed(), "case {name} failed:\n{text}");
    // Every stage the case holds was compared.
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("case.json")).unwrap()).unwrap();
    let held = spec["tolerances"].as_object().unwrap().len();
    assert_eq!(rep.stages.len(), held, "{name}: stages compared");
}

/// Every network case in the bf16 tier, each stage within the case's declared `tolerances_bf16`
/// (about 4× the largest error measured on the AMX and the AVX512-BF16 paths with
/// `unipose9d golden CASE --precision bf16 --isa auto|avx512-bf16 --json`; a stage without one
/// fails naming it), on every bf16 path this CPU has and on the emulated path on every CPU (the
/// same rounding on the f32 kernels, `--bf16 emulated`), so the declared tolerances are checked
/// against bf16 numbers also where the CPU has no bf16 instructions.
#[test]
fn every_network_case_in_bf16() {
    for name in [
        "small",
        "small_pth",
        "reg_small",
        "nonsquare_small",
        "vits14_224",
        "pace_network",
    ] {
        check_bf16(name);
    }
}

/// Every pipeline case (network, sampler, calibration, RANSAC, pose) in the bf16 tier, each stage
/// within the case's `tolerances_bf16`: about 4× the largest error measured on the AVX512-BF16
/// path (a Zen 5) and the emulated path, the f32 tolerance where that is larger, and the integer
/// stages (calibration mask, best hypothesis, its score, the inliers) exact, as both paths gave
/// them (not measured on AMX). On the paths of [`check_bf16`].
#[test]
fn every_pipeline_case_in_bf16() {
    for name in [
        "pipeline_small",
        "pipeline_small_order2",
        "pipeline_vits14",
        "pace_pipeline",
    ] {
        check_bf16(name);
    }
}

/// The same case in the bf16 tier on every bf16 path this CPU has (AMX, then AVX512-BF16 alone)
/// and emulated, each stage under the case's declared bf16 tolerance.
fn check_bf16(name: &str) {
    let dir = cases_root().join(name);
    let mut emulated = bf16_options(IsaCap::Auto);
    emulated.kernels.bf16 = Bf16Choice::Emulated;
    // Each run with the path it must take, where that is fixed on this CPU.
    let amx = MatmulPath::Amx.supported().then_some(MatmulPath::Amx);
    let runs = [
        (bf16_options(IsaCap::Auto), amx),
        (bf16_options(IsaCap::Avx512Bf16), None),
        (emulated, Some(MatmulPath::Emulated)),
    ];
    for (opts, must) in &runs {
        let rep = run_case_opts(&dir, opts).unwrap_or_else(|e| panic!("case {name}: {e}"));
        let text: String = rep.stages.iter().map(|s| format!("{s}\n")).collect();
        println!("{name} bf16 on {}:\n{text}", rep.path.name());
        assert!(
            rep.passed(),
            "case {name} failed in bf16 on {}:\n{text}",
            rep.path.name()
        );
        if let Some(path) = must {
            assert_eq!(rep.path, *path, "case {name}");
        }
    }
}

#[test]
fn small() {
    check("small");
}

#[test]
fn small_pth() {
    check("small_pth");
}

#[test]
fn reg_small() {
    check("reg_small");
}

#[test]
fn nonsquare_small() {
    check("nonsquare_small");
}

#[test]
fn vits14_224() {
    check("vits14_224");
}

#[test]
fn preprocess() {
    check("preprocess");
}

#[test]
fn pose_synthetic() {
    check("pose_synthetic");
}

#[test]
fn pipeline_small() {
    check("pipeline_small");
}

#[test]
fn pipeline_small_order2() {
    check("pipeline_small_order2");
}

#[test]
fn pipeline_vits14() {
    check("pipeline_vits14");
}

#[test]
fn pace_preprocess() {
    check("pace_preprocess");
}

#[test]
fn pace_network() {
    check("pace_network");
}

#[test]
fn pace_pipeline() {
    check("pace_pipeline");
}

#[test]
fn pace_pose() {
    check("pace_pose");
}

#[test]
fn every_case_is_listed_here() {
    let listed = [
        "small",
        "small_pth",
        "reg_small",
        "nonsquare_small",
        "vits14_224",
        "preprocess",
        "pose_synthetic",
        "pipeline_small",
        "pipeline_small_order2",
        "pipeline_vits14",
        "pace_preprocess",
        "pace_network",
        "pace_pipeline",
        "pace_pose",
    ];
    for dir in case_dirs(cases_root()).unwrap() {
        let name = dir.file_name().unwrap().to_string_lossy().to_string();
        assert!(listed.contains(&name.as_str()), "case {name} has no test");
    }
}

#[test]
fn stage_selection_compares_only_the_selected_stages() {
    let opts = RunOptions {
        stages: vec!["pose".into(), "ransac.best".into()],
        ..RunOptions::default()
    };
    let rep = run_case_opts(&cases_root().join("pose_synthetic"), &opts).unwrap();
    let names: Vec<&str> = rep.stages.iter().map(|s| s.stage.as_str()).collect();
    assert_eq!(
        names,
        [
            "ransac.best",
            "pose.R",
            "pose.t",
            "pose.size",
            "pose.inlier_ratio"
        ]
    );
    assert!(rep.passed());
}

#[test]
fn a_changed_frame_file_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let src = cases_root();
    // The frame folder and the case, side by side as in the repository.
    for sub in ["pace_frame", "pace_preprocess"] {
        let to = tmp.path().join(sub);
        std::fs::create_dir(&to).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
    let case = tmp.path().join("pace_preprocess");
    assert!(run_case(&case).unwrap().passed());
    // One more mask pixel: a different frame than the one the case was made from.
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(case.join("case.json")).unwrap()).unwrap();
    let mask_path = case.join(spec["frame"]["mask"].as_str().unwrap());
    let mut img = image::open(&mask_path).unwrap().to_luma8();
    let p = img.get_pixel_mut(0, 0);
    p.0[0] = 255 - p.0[0];
    img.save(&mask_path).unwrap();
    let rep = run_case(&case).unwrap();
    assert!(!rep.passed());
    let why = rep.skipped.unwrap();
    assert!(why.contains("changed since the case was made"), "{why}");
}
