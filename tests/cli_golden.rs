//! CLI tests for `unipose9d golden`: the committed suite passes (every kind, exit 0); perturbed
//! weights exit 1 naming the first bad stage; weights other than a case's are refused unless
//! `--any-weights`; `--stages` selects; `--junit` is JUnit XML as CI systems read it (checked by
//! parsing it against the Ant/Jenkins `junit.xsd` structure); `--json` parses; errors are one
//! line, never a backtrace.
#![cfg(feature = "tools")]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_tensors;
use unipose9d::model::loader::save_weights;

const BIN: &str = env!("CARGO_BIN_EXE_unipose9d");

fn cases() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("conformance/cases")
}

fn case(name: &str) -> PathBuf {
    cases().join(name)
}

/// The weights the real-frame `pace_*` cases were made from: our phase-2 shipped model, kept in
/// `conformance/weights/` when the default model moved on (`conformance/README.md`).
fn shipped_weights() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("conformance/weights/unipose9d_phase2.safetensors")
}

fn golden(args: &[&str]) -> Output {
    Command::new(BIN)
        .arg("golden")
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap()
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn no_backtrace(err: &str) {
    assert!(!err.contains("Stack backtrace"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!err.contains("stack backtrace"), "{err}");
}

/// Golden `small` weights (the generator's, seed 4: the `small` case's), with
/// `perturb` added to every element of `tensor` when given.
fn small_weights(dir: &Path, tensor: Option<(&str, f32)>) -> PathBuf {
    let cfg = ModelConfig::small();
    let mut t = golden_tensors(&cfg, 4).unwrap();
    if let Some((name, d)) = tensor {
        let w = t.get_mut(name).unwrap();
        *w = (w.clone() + d as f64).unwrap();
    }
    let path = dir.join("small4.safetensors");
    save_weights(&path, &t, &cfg, &[]).unwrap();
    path
}

#[test]
fn the_committed_suite_passes_every_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let junit = tmp.path().join("golden.xml");
    let o = golden(&[s(&cases()), "--junit", s(&junit)]);
    let (out, err) = text(&o);
    println!("{out}");
    assert!(o.status.success(), "{out}\n{err}");
    assert_eq!(o.status.code(), Some(0));
    for kind in ["network", "preprocess", "pipeline", "pose"] {
        assert!(
            out.contains(&format!("({kind})")),
            "no {kind} case in {out}"
        );
    }
    assert!(!out.contains("FAIL"), "{out}");
    assert!(!out.contains("NOT RUN"), "{out}");
    let n = unipose9d::tools::conformance::case_dirs(&cases())
        .unwrap()
        .len();
    assert!(
        out.contains(&format!("{n} passed, 0 failed, 0 not run")),
        "{out}"
    );
    // The JUnit report of the same run: one testcase per case × stage, none failing.
    let xml = std::fs::read_to_string(&junit).unwrap();
    let suites = check_junit(&xml);
    assert_eq!(suites.len(), n);
    let stages: usize = suites.values().map(|v| v.len()).sum();
    assert!(stages > 200, "{stages} testcases");
    assert!(!xml.contains("<failure"), "{xml}");
}

/// Parses a JUnit report and checks the structure of the Ant/Jenkins `junit.xsd` that CI systems
/// read (`testsuites` → `testsuite` (name, tests, failures, errors, time, timestamp, hostname,
/// id, package; `properties` first, `system-out` and `system-err` last) → `testcase` (name,
/// classname, time) → at most one `failure`/`error` (message, type)); the counts must add up.
/// Returns suite name → testcase names with their failure messages.
fn elems<'a, 'i>(n: roxmltree::Node<'a, 'i>) -> Vec<roxmltree::Node<'a, 'i>> {
    n.children().filter(|c| c.is_element()).collect()
}

fn check_junit(xml: &str) -> HashMap<String, Vec<(String, Option<String>)>> {
    let doc = roxmltree::Document::parse(xml).expect("well-formed XML");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "testsuites");
    let num = |n: roxmltree::Node, a: &str| -> f64 {
        n.attribute(a)
            .unwrap_or_else(|| panic!("<{}> has no {a}", n.tag_name().name()))
            .parse()
            .unwrap_or_else(|_| panic!("{a} is not a number"))
    };
    let mut out = HashMap::new();
    let (mut all_tests, mut all_fail, mut all_err) = (0.0, 0.0, 0.0);
    for suite in elems(root) {
        assert_eq!(suite.tag_name().name(), "testsuite");
        for a in ["name", "timestamp", "hostname", "id", "package"] {
            assert!(suite.attribute(a).is_some(), "testsuite without {a}");
        }
        let ts = suite.attribute("timestamp").unwrap();
        assert_eq!(ts.len(), 19, "{ts}");
        assert_eq!(&ts[10..11], "T", "{ts}");
        num(suite, "time");
        let kids = elems(suite);
        assert_eq!(kids[0].tag_name().name(), "properties");
        let n = kids.len();
        assert_eq!(kids[n - 2].tag_name().name(), "system-out");
        assert_eq!(kids[n - 1].tag_name().name(), "system-err");
        let (mut tests, mut fails, mut errs) = (0.0, 0.0, 0.0);
        let mut cases = Vec::new();
        for tc in &kids[1..n - 2] {
            assert_eq!(tc.tag_name().name(), "testcase");
            assert!(tc.attribute("name").is_some() && tc.attribute("classname").is_some());
            num(*tc, "time");
            tests += 1.0;
            let outcome = elems(*tc);
            assert!(outcome.len() <= 1);
            let mut msg = None;
            if let Some(f) = outcome.first() {
                let kind = f.tag_name().name();
                assert!(kind == "failure" || kind == "error", "{kind}");
                assert!(f.attribute("type").is_some());
                msg = Some(f.attribute("message").expect("message").to_string());
                if kind == "failure" {
                    fails += 1.0;
                } else {
                    errs += 1.0;
                }
            }
            cases.push((tc.attribute("name").unwrap().to_string(), msg));
        }
        assert_eq!(num(suite, "tests"), tests);
        assert_eq!(num(suite, "failures"), fails);
        assert_eq!(num(suite, "errors"), errs);
        all_tests += tests;
        all_fail += fails;
        all_err += errs;
        out.insert(suite.attribute("name").unwrap().to_string(), cases);
    }
    assert_eq!(num(root, "tests"), all_tests);
    assert_eq!(num(root, "failures"), all_fail);
    assert_eq!(num(root, "errors"), all_err);
    out
}

#[test]
fn perturbed_weights_exit_1_and_name_the_first_bad_stage() {
    let tmp = tempfile::tempdir().unwrap();
    // The first ViT block's LayerNorm: the position embedding still matches, the tokens do not.
    let w = small_weights(
        tmp.path(),
        Some(("visual.backbone.blocks.0.norm1.weight", 0.01)),
    );
    let junit = tmp.path().join("j.xml");
    let o = golden(&[
        s(&case("small")),
        "--weights",
        s(&w),
        "--any-weights",
        "--junit",
        s(&junit),
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    no_backtrace(&err);
    assert!(out.contains("ok   dino.pos_embed"), "{out}");
    assert!(out.contains("FAIL dino.patch_tokens"), "{out}");
    assert!(out.contains("first bad element ["), "{out}");
    assert!(out.contains("first bad stage: dino.patch_tokens"), "{out}");
    assert!(
        err.contains("golden cases failed: small (first bad stage dino.patch_tokens)"),
        "{err}"
    );
    // The JUnit report has the failure on that testcase.
    let suites = check_junit(&std::fs::read_to_string(&junit).unwrap());
    let small = &suites["small"];
    let (_, msg) = small
        .iter()
        .find(|(n, _)| n == "dino.patch_tokens")
        .unwrap();
    assert!(msg.as_deref().unwrap().contains("FAIL dino.patch_tokens"));
    assert!(
        small
            .iter()
            .find(|(n, _)| n == "dino.pos_embed")
            .unwrap()
            .1
            .is_none()
    );
    // The same weights unperturbed pass.
    let clean = small_weights(tmp.path(), None);
    let o = golden(&[s(&case("small")), "--weights", s(&clean), "--any-weights"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
}

#[test]
fn perturbed_shipped_weights_fail_the_real_frame_cases() {
    // A copy of our shipped weights with the box head's first layer scaled by 1.05: its sha256
    // differs, so without --any-weights the cases made from the shipped weights are refused;
    // with it, the frame's pipeline case fails at box.size (preprocessing still matches).
    let tmp = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(shipped_weights()).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let range = st
        .tensor("box_head.0.fc0.weight")
        .unwrap()
        .data()
        .as_ptr_range();
    let base = bytes.as_ptr() as usize;
    let (a, b) = (range.start as usize - base, range.end as usize - base);
    for c in bytes[a..b].chunks_exact_mut(4) {
        let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        c.copy_from_slice(&(v * 1.05).to_le_bytes());
    }
    let w = tmp.path().join("perturbed.safetensors");
    std::fs::write(&w, &bytes).unwrap();

    let o = golden(&[s(&case("pace_pipeline")), "--weights", s(&w)]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    assert!(
        out.contains("NOT RUN: refused: made from weights with sha256"),
        "{out}"
    );
    assert!(out.contains("--any-weights"), "{out}");

    let o = golden(&[
        s(&case("pace_pipeline")),
        "--weights",
        s(&w),
        "--any-weights",
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    no_backtrace(&err);
    assert!(out.contains("ok   preprocess.points"), "{out}");
    assert!(out.contains("first bad stage: box.size"), "{out}");
    // The shipped weights themselves are accepted.
    let o = golden(&[
        s(&case("pace_pipeline")),
        "--weights",
        s(&shipped_weights()),
    ]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
}

#[test]
fn weights_of_another_case_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let w = small_weights(tmp.path(), None);
    // small_pth was made from its own model.pth: other weights are refused, not compared.
    let o = golden(&[s(&case("small_pth")), "--weights", s(&w)]);
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("NOT RUN: refused"), "{out}");
    // Its own checkpoint, given explicitly, is accepted (sha256 equal).
    let pth = case("small_pth").join("model.pth");
    let o = golden(&[s(&case("small_pth")), "--weights", s(&pth)]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    // A file converted from it is accepted too: the converter records the source's sha256.
    let conv = tmp.path().join("small_pth.safetensors");
    let c = Command::new(BIN)
        .args(["convert", s(&pth), "-o", s(&conv), "--config", "small"])
        .output()
        .unwrap();
    assert!(c.status.success(), "{:?}", text(&c));
    let o = golden(&[s(&case("small_pth")), "--weights", s(&conv)]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
}

#[test]
fn stages_select_and_json_reports() {
    let tmp = tempfile::tempdir().unwrap();
    let junit = tmp.path().join("j.xml");
    let o = golden(&[
        s(&case("pose_synthetic")),
        s(&case("preprocess")),
        s(&case("small")),
        "--stages",
        "pose.R,preprocess.crop",
        "--json",
        "--junit",
        s(&junit),
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}\n{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON on stdout");
    assert_eq!(v["schema"], "unipose9d.golden");
    assert_eq!(v["passed"], true);
    assert_eq!(v["summary"]["cases"], 3);
    assert_eq!(v["summary"]["stages"], 2);
    // `small` has none of the selected stages: it passes vacuously, with no testcase.
    assert_eq!(v["cases"][2]["stages"].as_array().unwrap().len(), 0);
    let suites = check_junit(&std::fs::read_to_string(&junit).unwrap());
    assert_eq!(suites["pose_synthetic"].len(), 1);
    assert_eq!(suites["preprocess"][0].0, "preprocess.crop");
    assert!(suites["small"].is_empty());
    let pose = &v["cases"][0];
    assert_eq!(pose["name"], "pose_synthetic");
    assert_eq!(pose["stages"][0]["stage"], "pose.R");
    assert!(pose["stages"][0]["max_abs"].as_f64().unwrap() < 0.05);
    assert_eq!(pose["stages"][0]["tolerance"]["rot_deg"], 0.05);
    assert_eq!(v["cases"][1]["stages"][0]["stage"], "preprocess.crop");
    // A selector no case has is an error, not a vacuous pass.
    let o = golden(&[s(&case("preprocess")), "--stages", "no.such"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err.contains("--stages no.such: no case has such a stage"),
        "{err}"
    );
    no_backtrace(&err);
}

#[test]
fn golden_fails_and_names_the_first_bad_element() {
    let tmp = tempfile::tempdir().unwrap();
    let src = case("small");
    std::fs::copy(
        src.join("tensors.safetensors"),
        tmp.path().join("tensors.safetensors"),
    )
    .unwrap();
    let mut spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("case.json")).unwrap()).unwrap();
    // A tolerance no float computation meets: only bit-exact stages pass.
    spec["tolerances"]["dino.patch_tokens"] = serde_json::json!({"atol_rel": 1e-12});
    std::fs::write(tmp.path().join("case.json"), spec.to_string()).unwrap();
    let o = golden(&[s(tmp.path())]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(out.contains("FAIL dino.patch_tokens"), "{out}");
    assert!(out.contains("first bad element ["), "{out}");
    assert!(out.contains("expected"), "{out}");
    assert!(err.contains("golden cases failed: small"), "{err}");
    no_backtrace(&err);
}

#[test]
fn bad_input_is_one_line_without_backtrace() {
    let tmp = tempfile::tempdir().unwrap();
    // No cases.
    let o = golden(&[s(tmp.path())]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2));
    assert!(err.contains("no golden cases"), "{err}");
    no_backtrace(&err);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // A broken case.json is reported as a case that did not run, and the rest still runs.
    let bad = tmp.path().join("broken");
    std::fs::create_dir(&bad).unwrap();
    std::fs::write(bad.join("case.json"), "{not json").unwrap();
    let junit = tmp.path().join("j.xml");
    let o = golden(&[s(&bad), s(&case("pose_synthetic")), "--junit", s(&junit)]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    no_backtrace(&err);
    assert!(out.contains("NOT RUN: error:"), "{out}");
    assert!(out.contains("not a golden case"), "{out}");
    assert!(out.contains("1 passed, 0 failed, 1 not run"), "{out}");
    let suites = check_junit(&std::fs::read_to_string(&junit).unwrap());
    assert!(suites["broken"][0].1.as_deref().unwrap().contains("error"));
    // Missing --weights file.
    let o = golden(&[s(&case("small")), "--weights", "/nonexistent.safetensors"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2));
    assert!(err.contains("no such file"), "{err}");
    no_backtrace(&err);
}
