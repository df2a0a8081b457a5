//! `eval --compat official` against numbers made once by the benchmarks' own evaluation codes
//! (Omni6DPose `cutoop.eval_utils`, PACE `eval/category/util.py`) on the committed fixture
//! `tests/fixtures/official_eval/` (how: its README.md), and the class rule of the AP protocols
//! (the ground truth's class wins over a record's own `class_name`; `--classes` maps by obj_id).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use unipose9d::tools::eval::protocols::{EvalConfig, Protocol, Report, evaluate};
use unipose9d::tools::eval::record::{GtRecord, PredictionRecord, read_jsonl};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/official_eval")
        .join(name)
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixture("expected.json")).unwrap()).unwrap()
}

/// Runs `unipose9d eval` on the fixture and returns report.json.
fn eval(protocol: &str, compat: &str) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .args(["eval", "--results"])
        .arg(fixture("results.jsonl"))
        .arg("--dataset")
        .arg(fixture("gt.jsonl"))
        .args([
            "--protocol",
            protocol,
            "--compat",
            compat,
            "--no-plots",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap()).unwrap()
}

/// Every number of `want` (mean row and per-class rows) equals `got` within `tol`.
fn assert_rows(got: &Value, want: &Value, tol: f64, what: &str) {
    let mut n = 0;
    let mut check = |g: &Value, w: &Value, row: &str| {
        for (k, wv) in w.as_object().unwrap() {
            let gv = g[k]
                .as_f64()
                .unwrap_or_else(|| panic!("{what} {row}: no {k} in {g}"));
            let wv = wv.as_f64().unwrap();
            assert!(
                (gv - wv).abs() <= tol,
                "{what} {row} {k}: ours {gv}, official {wv}"
            );
            n += 1;
        }
    };
    check(&got["mean"], &want["mean"], "mean");
    for (c, w) in want["per_class"].as_object().unwrap() {
        check(&got["per_class"][c], w, c);
    }
    assert!(n >= 40, "{what}: only {n} numbers compared");
}

#[test]
fn omni6d_official_matches_cutoop() {
    assert_rows(
        &eval("omni6d", "official"),
        &expected()["omni6d"],
        1e-9,
        "omni6d",
    );
}

#[test]
fn omni6d_ours_differs_from_official_on_continuous_symmetries() {
    // Our exact calibration gives smaller rotation errors on the cone/cylinder classes than
    // the 3.6° grid; the unsymmetric class is the same either way.
    let ours = eval("omni6d", "ours");
    let want = &expected()["omni6d"]["per_class"];
    let d = |c: &str| ours["per_class"][c]["deg_mean"].as_f64().unwrap();
    let w = |c: &str| want[c]["deg_mean"].as_f64().unwrap();
    for c in ["bottle", "can"] {
        assert!(d(c) < w(c) - 1e-3, "{c}: ours {} official {}", d(c), w(c));
    }
    assert!((d("mug") - w("mug")).abs() < 1e-9);
}

#[test]
fn pace_official_matches_pace_code() {
    // The official code accumulates recalls in float32: agreement to ~1e-7.
    assert_rows(&eval("pace", "official"), &expected()["pace"], 1e-6, "pace");
}

/// `batch` writes the dataset's category into `class_name`; with `--classes` the ground truth
/// has other names. The ground truth's class must win (this once gave PACE AP = 0).
#[test]
fn ground_truth_class_wins_over_record_class_name() {
    let gts: Vec<GtRecord> = read_jsonl(&fixture("gt.jsonl")).unwrap();
    let preds: Vec<PredictionRecord> = read_jsonl(&fixture("results.jsonl")).unwrap();
    let stripped: Vec<PredictionRecord> = preds
        .iter()
        .cloned()
        .map(|mut p| {
            if p.inst_id.is_some() {
                p.class_name = None;
            }
            p
        })
        .collect();
    let labelled: Vec<PredictionRecord> = stripped
        .iter()
        .cloned()
        .map(|mut p| {
            if p.inst_id.is_some() {
                p.class_name = Some(format!("category_{}", p.obj_id.unwrap()));
            }
            p
        })
        .collect();
    let cfg = EvalConfig::default();
    let iou25 = |r: Report| match r {
        Report::Pace(r) => r.mean.iou25,
        _ => unreachable!(),
    };
    let a = iou25(evaluate(Protocol::Pace, &cfg, &gts, &stripped));
    let b = iou25(evaluate(Protocol::Pace, &cfg, &gts, &labelled));
    assert!(a > 0.5, "{a}");
    assert_eq!(a, b, "a record's own class_name changed the score");

    // --classes maps a prediction by its obj_id: mapping obj 4 ("box") to another class moves
    // its predictions out of "box", whose AP drops to 0.
    let mut cfg = EvalConfig::default();
    cfg.class_map.insert(4, "not_box".into());
    let r = evaluate(Protocol::Pace, &cfg, &gts, &stripped);
    let Report::Pace(r) = r else { unreachable!() };
    assert_eq!(r.per_class["box"].iou25, 0.0);
    assert!(r.per_class["mug"].iou25 > 0.0);
}
