//! CLI tests for `unipose9d golden`: a passing case exits 0 and prints every stage; a case whose
//! tolerance cannot be met exits non-zero and names the first bad element.

use std::path::PathBuf;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_unipose9d");

fn case(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("conformance/cases")
        .join(name)
}

#[test]
fn golden_passes_on_a_committed_case() {
    let o = Command::new(BIN)
        .args(["golden", case("small").to_str().unwrap()])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for stage in [
        "dino.patch_tokens",
        "pointnet.ball0",
        "pair.feat",
        "nocs.raw",
        "margin",
    ] {
        assert!(out.contains(stage), "{stage} not in {out}");
    }
    assert!(out.contains("1 passed, 0 failed"), "{out}");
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
    let o = Command::new(BIN)
        .args(["golden", tmp.path().to_str().unwrap()])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "{out}");
    assert!(out.contains("FAIL dino.patch_tokens"), "{out}");
    assert!(out.contains("first bad element ["), "{out}");
    assert!(out.contains("expected"), "{out}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("golden cases failed: small"));
}

#[test]
fn golden_on_a_folder_without_cases_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let o = Command::new(BIN)
        .args(["golden", tmp.path().to_str().unwrap()])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no golden cases"));
}
