//! Runs every committed golden case (`conformance/cases/`) through the same code path as
//! `unipose9d golden`: each stage must be within its tolerance (issue 3: ≤ 1e-4 · max |ref|), and
//! again in the bf16 tier within the case's `tolerances_bf16`.
#![cfg(feature = "tools")]

use std::path::Path;

use unipose9d::model::MatmulPath;
use unipose9d::model::kernels::select::IsaCap;
use unipose9d::tools::conformance::{bf16_kernels, case_dirs, run_case, run_case_with};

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
    println!("{name}:\n{text}");
    assert!(rep.skipped.is_none(), "{name} skipped: {:?}", rep.skipped);
    assert!(rep.passed(), "case {name} failed:\n{text}");
}

/// Every network case in the bf16 tier. Ignored until the cases' `tolerances_bf16` are measured
/// and declared (`unipose9d golden conformance/cases --precision bf16` prints each stage's
/// max_rel; a stage without a declared bf16 tolerance fails naming it).
#[test]
#[ignore = "tolerances_bf16 not yet declared in the case files"]
fn every_network_case_in_bf16() {
    for name in [
        "small",
        "small_pth",
        "reg_small",
        "nonsquare_small",
        "vits14_224",
    ] {
        check_bf16(name);
    }
}

/// The same case in the bf16 tier on every bf16 path this CPU has (AMX, then AVX512-BF16 alone),
/// each stage under the case's declared bf16 tolerance.
fn check_bf16(name: &str) {
    let dir = cases_root().join(name);
    for cap in [IsaCap::Auto, IsaCap::Avx512Bf16] {
        let k = bf16_kernels(cap);
        let rep = run_case_with(&dir, None, &k).unwrap_or_else(|e| panic!("case {name}: {e}"));
        let text: String = rep.stages.iter().map(|s| format!("{s}\n")).collect();
        println!("{name} bf16 on {}:\n{text}", rep.path.name());
        assert!(
            rep.passed(),
            "case {name} failed in bf16 on {}:\n{text}",
            rep.path.name()
        );
        if cap == IsaCap::Auto && MatmulPath::Amx.supported() {
            assert_eq!(rep.path, MatmulPath::Amx);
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
fn every_network_case_is_listed_here() {
    let listed = [
        "small",
        "small_pth",
        "reg_small",
        "nonsquare_small",
        "vits14_224",
    ];
    for dir in case_dirs(cases_root()).unwrap() {
        let text = std::fs::read_to_string(dir.join("case.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        if v["kind"] == "network" {
            let name = dir.file_name().unwrap().to_string_lossy().to_string();
            assert!(
                listed.contains(&name.as_str()),
                "network case {name} has no test"
            );
        }
    }
}
