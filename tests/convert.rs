//! `unipose9d convert` and the loader on the reference's checkpoint fixtures
//! (`conformance/checkpoints/`, `conformance/cases/small_pth`): PyTorch files written by
//! `torch.save` convert, load and reproduce the golden case; missing, mis-shaped and unexpected
//! tensors fail naming each one.
#![cfg(feature = "tools")]

use std::path::{Path, PathBuf};
use std::process::Command;

use candle_core::Device;
use unipose9d::Error;
use unipose9d::model::loader::{META_CONFIG, META_SOURCE_SHA256, load_network, read_header};
use unipose9d::tools::conformance::run_case;

const BIN: &str = env!("CARGO_BIN_EXE_unipose9d");

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn ckpt(name: &str) -> PathBuf {
    root().join("conformance/checkpoints").join(name)
}

fn convert(args: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .arg("convert")
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap()
}

fn max_abs_diff(a: &Path, b: &Path) -> f32 {
    let ta = candle_core::safetensors::load(a, &Device::Cpu).unwrap();
    let tb = candle_core::safetensors::load(b, &Device::Cpu).unwrap();
    let mut ka: Vec<_> = ta.keys().cloned().collect();
    let mut kb: Vec<_> = tb.keys().cloned().collect();
    ka.sort();
    kb.sort();
    assert_eq!(ka, kb, "tensor names differ");
    let mut m = 0f32;
    for k in ka {
        assert_eq!(ta[&k].dims(), tb[&k].dims(), "{k}");
        let d = (&ta[&k] - &tb[&k]).unwrap().abs().unwrap();
        let d: f32 = d
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap();
        m = m.max(d);
    }
    m
}

#[test]
fn pth_case_converts_loads_and_reproduces() {
    let tmp = tempfile::tempdir().unwrap();
    let case = root().join("conformance/cases/small_pth");
    let out = tmp.path().join("weights.safetensors");
    let o = convert(&[
        case.join("model.pth").to_str().unwrap(),
        "--config",
        case.join("case.json").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Provenance and config in the metadata.
    let h = read_header(&out).unwrap();
    assert!(h.metadata.contains_key(META_CONFIG));
    assert_eq!(h.metadata[META_SOURCE_SHA256].len(), 64);
    assert_eq!(h.metadata["unipose9d.source"], "model.pth");
    // A copy of the case that loads the converted file must reproduce every stage.
    let dir = tmp.path().join("case");
    std::fs::create_dir(&dir).unwrap();
    std::fs::copy(
        case.join("tensors.safetensors"),
        dir.join("tensors.safetensors"),
    )
    .unwrap();
    std::fs::copy(&out, dir.join("weights.safetensors")).unwrap();
    let mut spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(case.join("case.json")).unwrap()).unwrap();
    spec["weights"] = serde_json::json!({"file": "weights.safetensors"});
    std::fs::write(dir.join("case.json"), spec.to_string()).unwrap();
    let rep = run_case(&dir).unwrap();
    for s in &rep.stages {
        println!("{s}");
    }
    assert!(rep.passed());
    // The config comes from the metadata when none is given.
    let (_, cfg) = load_network(&out, None).unwrap();
    assert_eq!(cfg.embed_dim, 64);
}

#[test]
fn lightning_ckpt_matches_expected() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tiny.safetensors");
    let o = convert(&[
        ckpt("tiny_model.ckpt").to_str().unwrap(),
        "--config",
        ckpt("checkpoints.json").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        max_abs_diff(&out, &ckpt("tiny_model_expected.safetensors")),
        0.0
    );
    load_network(&out, None).unwrap();
}

#[test]
fn hub_plus_corr_enhance_merges_lora() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ce.safetensors");
    let o = convert(&[
        ckpt("dinov2_tiny_hub.pth").to_str().unwrap(),
        ckpt("corrEnhance_tiny.ckpt").to_str().unwrap(),
        "--partial",
        "--config",
        ckpt("checkpoints.json").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("8 LoRA factors merged"), "{stdout}");
    let d = max_abs_diff(&out, &ckpt("corrEnhance_tiny_expected.safetensors"));
    assert!(d <= 1e-6, "max abs diff {d}");
    // Two sources → two hashes.
    let h = read_header(&out).unwrap();
    assert_eq!(h.metadata[META_SOURCE_SHA256].split(',').count(), 2);
}

#[test]
fn lora_without_base_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let o = convert(&[
        ckpt("corrEnhance_tiny.ckpt").to_str().unwrap(),
        "--partial",
        "--config",
        ckpt("checkpoints.json").to_str().unwrap(),
        "-o",
        tmp.path().join("x.safetensors").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("attn.qkv.weight"), "{err}");
}

#[test]
fn broken_checkpoint_names_every_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("broken.safetensors");
    let o = convert(&[
        ckpt("tiny_broken.pth").to_str().unwrap(),
        "--config",
        ckpt("checkpoints.json").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(!out.exists());
    let err = String::from_utf8_lossy(&o.stderr);
    for needle in [
        "tiny_broken.pth",
        "missing tensor pair_encoder.2.fc1.bias",
        "nocs_head.logstd.weight has shape [32, 1], expected [1, 32]",
        "unexpected tensor pointnet.radii.3.0.fc1.weight",
    ] {
        assert!(err.contains(needle), "{needle:?} not in {err}");
    }
}

#[test]
fn loader_names_every_problem_in_a_safetensors_file() {
    // Convert the good tiny checkpoint partially after dropping nothing, then corrupt the file by
    // loading it with a config whose widths differ: every mis-shaped tensor is reported at once.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tiny.safetensors");
    let o = convert(&[
        ckpt("tiny_model.ckpt").to_str().unwrap(),
        "--config",
        ckpt("checkpoints.json").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let text = std::fs::read_to_string(ckpt("checkpoints.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut cfg: unipose9d::model::ModelConfig =
        serde_json::from_value(v["model_config"].clone()).unwrap();
    cfg.box_dims = vec![16, 8, 4]; // box_head.2 now 8 → 4
    cfg.pair_layers = 6; // pair_encoder.5 missing
    let err = match load_network(&out, Some(&cfg)) {
        Err(e) => e,
        Ok(_) => panic!("loaded with a wrong config"),
    };
    let Error::IncompatibleWeights { problems, .. } = &err else {
        panic!("{err}")
    };
    let msg = err.to_string();
    assert!(msg.contains("tiny.safetensors"), "{msg}");
    assert!(
        msg.contains("missing tensor pair_encoder.5.fc1.weight"),
        "{msg}"
    );
    assert!(
        msg.contains("box_head.2.fc1.weight has shape [3, 8], expected [4, 8]"),
        "{msg}"
    );
    assert!(problems.len() >= 8, "{problems:?}");
}
