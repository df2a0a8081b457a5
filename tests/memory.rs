//! Full-size weights through the real file path, and peak memory: the ViT-S/14 network's
//! golden weights written as one safetensors file (≈ 117 MB), loaded by memory map, must reproduce
//! the `vits14_224` case, with the process's peak RSS under the weights' size + 300 MB.

use std::path::PathBuf;
use std::process::Command;

use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_tensors;
use unipose9d::model::loader::save_weights;

#[test]
fn full_size_weights_file_reproduces_vits14_case_within_memory_budget() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("vits14_golden1.safetensors");
    let cfg = ModelConfig::vits14();
    save_weights(&path, &golden_tensors(&cfg, 1).unwrap(), &cfg, &[]).unwrap();
    let size = std::fs::metadata(&path).unwrap().len();
    let case = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("conformance/cases/vits14_224");
    let o = Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .args([
            "golden",
            case.to_str().unwrap(),
            "--weights",
            path.to_str().unwrap(),
            // The file holds the generator's weights, which the case was made from.
            "--any-weights",
        ])
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    println!("{out}");
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let line = out
        .lines()
        .find(|l| l.starts_with("peak RSS"))
        .expect("peak RSS line");
    let mb: f64 = line.split_whitespace().nth(2).unwrap().parse().unwrap();
    let budget = size as f64 / 1e6 + 300.0;
    println!(
        "weights {:.1} MB, peak RSS {mb:.1} MB, budget {budget:.1} MB",
        size as f64 / 1e6
    );
    assert!(mb < budget, "peak RSS {mb} MB over {budget} MB");
}
