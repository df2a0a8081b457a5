//! Helpers shared by the CLI tests that run `unipose9d estimate` on the committed sample
//! (`samples/synth/`) with golden random-init weights of the `small` network.
#![allow(dead_code)] // each test crate uses its own subset

use std::path::{Path, PathBuf};
use std::process::Command;

use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_tensors;
use unipose9d::model::loader::save_weights;

/// A file of the committed sample frame.
pub fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("samples/synth")
        .join(name)
}

/// Golden `small` weights (seed 5) written to `dir/small.safetensors`.
pub fn weights(dir: &Path) -> PathBuf {
    let cfg = ModelConfig::small();
    let path = dir.join("small.safetensors");
    save_weights(&path, &golden_tensors(&cfg, 5).unwrap(), &cfg, &[]).unwrap();
    path
}

/// A path as a `String` argument.
pub fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// Runs `unipose9d estimate ARGS`.
pub fn estimate(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .arg("estimate")
        .args(args)
        .output()
        .unwrap()
}

/// The committed sample frame as `estimate` arguments: its RGB, depth, the masks `masks` (file
/// names in `samples/synth/`), the BOP camera file at image 0, the weights `w` and the `fast`
/// preset. Append the rest (`--out`, …) and run with [`estimate_owned`].
pub fn sample_frame_args(masks: &[&str], w: &Path) -> Vec<String> {
    let mut args = vec![
        "--rgb".to_string(),
        s(&sample("rgb.png")),
        "--depth".into(),
        s(&sample("depth.png")),
    ];
    for m in masks {
        args.extend(["--mask".to_string(), s(&sample(m))]);
    }
    args.extend([
        "--intrinsics".to_string(),
        s(&sample("scene_camera.json")),
        "--image-id".into(),
        "0".into(),
        "--weights".into(),
        s(w),
        "--preset".into(),
        "fast".into(),
    ]);
    args
}

/// [`estimate`] with owned arguments.
pub fn estimate_owned(args: &[String]) -> std::process::Output {
    estimate(&args.iter().map(String::as_str).collect::<Vec<_>>())
}
