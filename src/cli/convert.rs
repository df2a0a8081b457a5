//! `unipose9d convert`: PyTorch checkpoints → one safetensors weights file, without Python
//! (candle's pickle reader; layouts in `unipose9d::model::checkpoint`): the DINOv2 hub `.pth`, a
//! 3DCorrEnhance `.ckpt` (LoRA merged, CONVENTIONS §3) and the reference model's `state_dict` (also
//! inside a Lightning `.ckpt`). Several inputs combine in order (e.g. hub `.pth`, then the
//! 3DCorrEnhance `.ckpt`, then the UniPose9D heads). The output's metadata carries the model
//! config, the format version and the sources' names and sha256 (`docs/WEIGHTS.md` "Metadata").

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use unipose9d::model::checkpoint::convert_checkpoints;
use unipose9d::model::loader::{
    META_SOURCE, META_SOURCE_SHA256, check_tensors, expected_tensors, save_weights,
};
use unipose9d::model::{ModelConfig, VitConfig};

#[derive(Args)]
pub struct ConvertArgs {
    /// Checkpoints (.pth / .ckpt), read in order; later tensors override earlier ones.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output safetensors file.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Model config: a preset (vits14, vitb14, vitl14, vitg14, vits14_reg, small) or a JSON file
    /// holding a model config or an object with a "model_config" field (e.g. a golden case.json).
    #[arg(long, default_value = "vits14")]
    pub config: String,
    /// Write a file with only part of the network (e.g. just the backbone); names and shapes of
    /// what is present are still checked.
    #[arg(long)]
    pub partial: bool,
}

/// Resolves `--config`.
pub fn resolve_config(spec: &str) -> anyhow::Result<ModelConfig> {
    Ok(match spec {
        "vits14" => ModelConfig::vits14(),
        "vitb14" => ModelConfig::vitb14(),
        "vitl14" => ModelConfig::vitl14(),
        "vitg14" => ModelConfig::vitg14(),
        "small" => ModelConfig::small(),
        "vits14_reg" => {
            let mut c = ModelConfig::vits14();
            c.vit = VitConfig::vits14().with_registers();
            c
        }
        path => {
            let text = std::fs::read_to_string(path).with_context(|| {
                format!("--config {path}: not a preset and not a readable file")
            })?;
            let v: serde_json::Value =
                serde_json::from_str(&text).with_context(|| format!("{path}: not JSON"))?;
            let v = v.get("model_config").cloned().unwrap_or(v);
            serde_json::from_value(v).with_context(|| format!("{path}: not a model config"))?
        }
    })
}

pub fn run(args: ConvertArgs) -> anyhow::Result<()> {
    let cfg = resolve_config(&args.config)?;
    let paths: Vec<&Path> = args.inputs.iter().map(|p| p.as_path()).collect();
    unipose9d::io::check_output_paths(&paths, &[("-o", args.output.as_path())])?;
    let conv = convert_checkpoints(&paths, cfg.vit.depth)?;
    let shapes: BTreeMap<String, Vec<usize>> = conv
        .tensors
        .iter()
        .map(|(k, t)| (k.clone(), t.dims().to_vec()))
        .collect();
    let source = args
        .inputs
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let check_path = PathBuf::from(&source);
    if args.partial {
        let want: BTreeMap<String, Vec<usize>> = expected_tensors(&cfg).into_iter().collect();
        let mut problems = Vec::new();
        for (name, s) in &shapes {
            match want.get(name) {
                None => problems.push(format!("unexpected tensor {name}")),
                Some(w) if w != s => {
                    problems.push(format!("tensor {name} has shape {s:?}, expected {w:?}"))
                }
                Some(_) => {}
            }
        }
        if !problems.is_empty() {
            return Err(unipose9d::Error::IncompatibleWeights {
                path: check_path,
                problems,
            }
            .into());
        }
    } else {
        check_tensors(&check_path, &shapes, &cfg)?;
    }
    if conv.tensors.is_empty() {
        bail!("{source}: no usable tensors");
    }
    let mut names = Vec::new();
    let mut hashes = Vec::new();
    for p in &args.inputs {
        names.push(
            p.file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default(),
        );
        hashes.push(sha256_file(p)?);
    }
    save_weights(
        &args.output,
        &conv.tensors,
        &cfg,
        &[
            (META_SOURCE, names.join(",")),
            (META_SOURCE_SHA256, hashes.join(",")),
        ],
    )?;
    outln!(
        "wrote {} tensors to {} ({} LoRA factors merged, {} source entries dropped)",
        conv.tensors.len(),
        args.output.display(),
        conv.lora_merged,
        conv.dropped.len()
    );
    for d in conv.dropped.iter().take(20) {
        outln!("  dropped {d}");
    }
    Ok(())
}

/// sha256 of a file, lowercase hex.
pub fn sha256_file(path: &Path) -> anyhow::Result<String> {
    Ok(unipose9d::io::sha256::sha256_file(path)?)
}
