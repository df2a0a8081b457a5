//! Reading PyTorch checkpoints without Python (candle's pickle reader) and mapping them to the
//! canonical weight names of `docs/WEIGHTS.md` (CONVENTIONS §3).
//!
//! Three layouts are recognised, per tensor name:
//! - the DINOv2 hub checkpoint (`dinov2_vits14_pretrain.pth`: `cls_token`, `pos_embed`,
//!   `patch_embed.*`, `blocks.N.*`, `norm.*`, `mask_token`) → under `visual.backbone.`, the
//!   `mask_token` dropped;
//! - a 3DCorrEnhance checkpoint: LoRA factors `w_a_000..w_a_007` (`[4, D]`) and `w_b_000..w_b_007`
//!   (`[D, 4]`), ordered block[−4] q, block[−4] v, block[−3] q, …, merged unscaled into the q and v
//!   rows of `attn.qkv.weight` (`W[0:D] += B_q A_q`, `W[2D:3D] += B_v A_v`), and
//!   `refine_conv.{weight,bias}` → `visual.refine_conv.*`;
//! - the reference model's `state_dict` (canonical names, possibly under a prefix such as `model.`),
//!   also inside a Lightning `.ckpt` (`state_dict` key).
//!
//! Several sources can be combined: later ones override earlier ones, LoRA factors are merged
//! after all base weights are read.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{DType, Tensor};

use crate::{Error, Result};

/// Top-level names of the DINOv2 hub checkpoint.
const HUB_ROOTS: [&str; 7] = [
    "cls_token",
    "pos_embed",
    "register_tokens",
    "mask_token",
    "patch_embed",
    "blocks",
    "norm",
];

/// Canonical top-level modules of the reference model.
const CANONICAL_ROOTS: [&str; 5] = [
    "visual",
    "pointnet",
    "pair_encoder",
    "box_head",
    "nocs_head",
];

/// Reads every tensor of a `.pth`/`.ckpt` file (a plain state_dict, or a dict with a
/// `state_dict`, `model` or `model_state_dict` entry, as Lightning and training scripts write).
pub fn read_pth(path: &Path) -> Result<Vec<(String, Tensor)>> {
    let bad = |e: candle_core::Error| Error::BadWeights {
        path: path.to_path_buf(),
        message: format!("not a readable PyTorch checkpoint: {e}"),
    };
    let mut tensors = candle_core::pickle::read_all_with_key(path, None).map_err(bad)?;
    for key in ["state_dict", "model", "model_state_dict"] {
        if !tensors.is_empty() {
            break;
        }
        if let Ok(t) = candle_core::pickle::read_all_with_key(path, Some(key)) {
            tensors = t;
        }
    }
    if tensors.is_empty() {
        return Err(Error::BadWeights {
            path: path.to_path_buf(),
            message: "no tensors found (expected a state_dict, or a dict with a state_dict)".into(),
        });
    }
    let mut out = Vec::with_capacity(tensors.len());
    for (n, t) in tensors {
        out.push((n, t.to_dtype(DType::F32)?.contiguous()?));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// Where a source tensor goes.
#[derive(Clone, Debug, PartialEq)]
pub enum Mapped {
    /// A canonical weight name.
    Canonical(String),
    /// LoRA factor A (`w_a_NNN`) or B (`w_b_NNN`) with its index.
    LoraA(usize),
    LoraB(usize),
    /// Not used by the engine (optimizer state, `mask_token`, heads of other models, …).
    Dropped,
}

fn lora_index(leaf: &str, prefix: &str) -> Option<usize> {
    leaf.strip_prefix(prefix)
        .filter(|d| d.len() == 3 && d.bytes().all(|b| b.is_ascii_digit()))
        .and_then(|d| d.parse().ok())
}

/// Maps one source tensor name to its canonical destination.
pub fn map_name(name: &str) -> Mapped {
    let parts: Vec<&str> = name.split('.').collect();
    let leaf = parts.last().copied().unwrap_or(name);
    if let Some(i) = lora_index(leaf, "w_a_") {
        return Mapped::LoraA(i);
    }
    if let Some(i) = lora_index(leaf, "w_b_") {
        return Mapped::LoraB(i);
    }
    // Canonical names under any prefix (`model.visual.proj.weight`, `net.pointnet…`).
    for (i, p) in parts.iter().enumerate() {
        if CANONICAL_ROOTS.contains(p) {
            let rest = parts[i..].join(".");
            if rest.ends_with("mask_token") {
                return Mapped::Dropped;
            }
            return Mapped::Canonical(rest);
        }
    }
    // The refine conv of a 3DCorrEnhance checkpoint.
    if parts.len() >= 2 && parts[parts.len() - 2] == "refine_conv" {
        return Mapped::Canonical(format!("visual.refine_conv.{leaf}"));
    }
    // DINOv2 hub names, possibly under a prefix (`backbone.`, `model.`, …).
    for (i, p) in parts.iter().enumerate() {
        if HUB_ROOTS.contains(p) {
            let rest = parts[i..].join(".");
            if *p == "mask_token" {
                return Mapped::Dropped;
            }
            return Mapped::Canonical(format!("visual.backbone.{rest}"));
        }
    }
    Mapped::Dropped
}

/// The result of reading and merging checkpoints.
#[derive(Debug, Default)]
pub struct Converted {
    /// Canonical name → tensor (f32).
    pub tensors: HashMap<String, Tensor>,
    /// Source names that were not used.
    pub dropped: Vec<String>,
    /// Number of LoRA pairs merged.
    pub lora_merged: usize,
}

/// Reads the given checkpoints in order and maps them to canonical names, merging LoRA factors
/// (CONVENTIONS §3) into the last four blocks' `attn.qkv.weight`. `depth` is the ViT depth.
pub fn convert_checkpoints(paths: &[&Path], depth: usize) -> Result<Converted> {
    let mut out = Converted::default();
    let mut lora_a: BTreeMap<usize, (Tensor, String)> = BTreeMap::new();
    let mut lora_b: BTreeMap<usize, (Tensor, String)> = BTreeMap::new();
    for path in paths {
        let src = path.display().to_string();
        for (name, t) in read_pth(path)? {
            match map_name(&name) {
                Mapped::Canonical(c) => {
                    out.tensors.insert(c, t);
                }
                Mapped::LoraA(i) => {
                    lora_a.insert(i, (t, format!("{src}: {name}")));
                }
                Mapped::LoraB(i) => {
                    lora_b.insert(i, (t, format!("{src}: {name}")));
                }
                Mapped::Dropped => out.dropped.push(format!("{src}: {name}")),
            }
        }
    }
    let n = lora_a.len().max(lora_b.len());
    if n > 0 {
        let path = paths.last().map(|p| p.to_path_buf()).unwrap_or_default();
        let bad = |m: String| Error::BadWeights {
            path: path.clone(),
            message: m,
        };
        if !n.is_multiple_of(2) || lora_a.len() != lora_b.len() || n / 2 > depth {
            return Err(bad(format!(
                "LoRA factors do not pair up: {} w_a, {} w_b for a {depth}-block ViT",
                lora_a.len(),
                lora_b.len()
            )));
        }
        let first_block = depth - n / 2;
        for i in 0..n {
            let (a, an) = lora_a
                .get(&i)
                .ok_or_else(|| bad(format!("missing LoRA factor w_a_{i:03}")))?;
            let (b, bn) = lora_b
                .get(&i)
                .ok_or_else(|| bad(format!("missing LoRA factor w_b_{i:03}")))?;
            let block = first_block + i / 2;
            let key = format!("visual.backbone.blocks.{block}.attn.qkv.weight");
            let w = out.tensors.get(&key).ok_or_else(|| {
                bad(format!(
                    "LoRA factor {an} needs the base weight {key}: give the DINOv2 checkpoint first"
                ))
            })?;
            let (three_d, d) = w.dims2()?;
            if three_d != 3 * d
                || a.dims2()?.1 != d
                || b.dims2()?.0 != d
                || a.dim(0)? != b.dim(1)?
            {
                return Err(bad(format!(
                    "LoRA shapes {an} {:?}, {bn} {:?} do not fit {key} {:?}",
                    a.dims(),
                    b.dims(),
                    w.dims()
                )));
            }
            let delta = b.matmul(a)?; // [D, D]
            let row = if i % 2 == 0 { 0 } else { 2 * d };
            let merged = w.slice_assign(&[row..row + d, 0..d], &(w.narrow(0, row, d)? + delta)?)?;
            out.tensors.insert(key, merged);
            out.lora_merged += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_map_to_canonical() {
        let c = |s: &str| Mapped::Canonical(s.to_string());
        assert_eq!(
            map_name("blocks.3.attn.qkv.weight"),
            c("visual.backbone.blocks.3.attn.qkv.weight")
        );
        assert_eq!(map_name("cls_token"), c("visual.backbone.cls_token"));
        assert_eq!(map_name("norm.bias"), c("visual.backbone.norm.bias"));
        assert_eq!(map_name("mask_token"), Mapped::Dropped);
        assert_eq!(
            map_name("model.pointnet.proj.weight"),
            c("pointnet.proj.weight")
        );
        assert_eq!(
            map_name("visual.backbone.blocks.0.ls1.gamma"),
            c("visual.backbone.blocks.0.ls1.gamma")
        );
        assert_eq!(
            map_name("refine_conv.weight"),
            c("visual.refine_conv.weight")
        );
        assert_eq!(
            map_name("model.refine_conv.bias"),
            c("visual.refine_conv.bias")
        );
        assert_eq!(map_name("w_a_003"), Mapped::LoraA(3));
        assert_eq!(map_name("backbone.w_b_007"), Mapped::LoraB(7));
        assert_eq!(map_name("optimizer.step"), Mapped::Dropped);
    }
}
