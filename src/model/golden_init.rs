//! The golden weight generator (`docs/WEIGHTS.md` "Golden weights"): a counter-based SplitMix64
//! rule that the PyTorch reference and the engine both implement, so golden cases need not carry
//! full-size weights.
//!
//! Element `i` of tensor `name` is `z_i = splitmix64(s + i·0x9E3779B97F4A7C15)` with
//! `s = base_seed ^ fnv1a64(name)`, `u = (z >> 40)·2⁻²⁴`, `x = 2u − 1`, then scaled by the tensor's
//! kind (Linear/Conv weight and its bias: `x/√fan_in`; LayerNorm weight `1 + 0.1x`, bias `0.1x`;
//! LayerScale `0.5 + 0.25x`; tokens and position embedding `0.5x`).

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use super::config::ModelConfig;
use super::loader::expected_tensors;
use super::network::UniPose9DNet;
use super::ops::Kernels;
use crate::Result;

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64 finalizer of `z + golden` (wrapping).
pub fn splitmix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(GOLDEN);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a 64 over the UTF-8 bytes of `s`.
pub fn fnv1a64(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The raw uniform value `x_i ∈ [−1, 1)` of element `i` for tensor seed `s`.
pub fn uniform(s: u64, i: u64) -> f32 {
    let z = splitmix64(s.wrapping_add(i.wrapping_mul(GOLDEN)));
    let u = (z >> 40) as f32 * (1.0 / 16_777_216.0);
    2.0 * u - 1.0
}

/// How a tensor's raw values are scaled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// `x · (1/√fan_in)`.
    FanIn(usize),
    /// `1 + 0.1x`.
    NormWeight,
    /// `0.1x`.
    NormBias,
    /// `0.5 + 0.25x`.
    Gamma,
    /// `0.5x`.
    Token,
}

/// The kind of tensor `name` given the shapes of all tensors (for the bias → weight sibling rule).
pub fn kind_of(name: &str, shape: &[usize], shapes: &HashMap<String, Vec<usize>>) -> Kind {
    let leaf = name.rsplit('.').next().unwrap_or(name);
    let fan_in = |s: &[usize]| s.iter().skip(1).product::<usize>();
    match leaf {
        "cls_token" | "register_tokens" | "pos_embed" | "mask_token" => Kind::Token,
        "gamma" => Kind::Gamma,
        "bias" => {
            let sibling = format!("{}.weight", &name[..name.len() - ".bias".len()]);
            match shapes.get(&sibling) {
                Some(w) if w.len() >= 2 => Kind::FanIn(fan_in(w)),
                _ => Kind::NormBias,
            }
        }
        _ if shape.len() >= 2 => Kind::FanIn(fan_in(shape)),
        _ => Kind::NormWeight,
    }
}

/// The values of one golden tensor.
pub fn golden_values(name: &str, numel: usize, kind: Kind, base_seed: u64) -> Vec<f32> {
    let s = base_seed ^ fnv1a64(name);
    let scale = match kind {
        Kind::FanIn(f) => 1.0f32 / (f as f32).sqrt(),
        _ => 0.0,
    };
    (0..numel as u64)
        .map(|i| {
            let x = uniform(s, i);
            match kind {
                Kind::FanIn(_) => x * scale,
                Kind::NormWeight => 1.0 + 0.1 * x,
                Kind::NormBias => 0.1 * x,
                Kind::Gamma => 0.5 + 0.25 * x,
                Kind::Token => 0.5 * x,
            }
        })
        .collect()
}

/// Every tensor of the network for `cfg`, generated from `base_seed`.
pub fn golden_tensors(cfg: &ModelConfig, base_seed: u64) -> Result<HashMap<String, Tensor>> {
    let list = expected_tensors(cfg);
    let shapes: HashMap<String, Vec<usize>> = list.iter().cloned().collect();
    let mut out = HashMap::with_capacity(list.len());
    for (name, shape) in &list {
        let numel = shape.iter().product();
        let kind = kind_of(name, shape, &shapes);
        let v = golden_values(name, numel, kind, base_seed);
        out.insert(
            name.clone(),
            Tensor::from_vec(v, shape.as_slice(), &Device::Cpu)?,
        );
    }
    Ok(out)
}

/// A VarBuilder over the golden tensors.
pub fn golden_varbuilder(cfg: &ModelConfig, base_seed: u64) -> Result<VarBuilder<'static>> {
    Ok(VarBuilder::from_tensors(
        golden_tensors(cfg, base_seed)?,
        DType::F32,
        &Device::Cpu,
    ))
}

/// The network with golden weights.
pub fn golden_network(cfg: &ModelConfig, base_seed: u64) -> Result<UniPose9DNet> {
    golden_network_with(cfg, base_seed, &Kernels::default())
}

/// [`golden_network`] on the given kernels.
pub fn golden_network_with(
    cfg: &ModelConfig,
    base_seed: u64,
    kernels: &Kernels,
) -> Result<UniPose9DNet> {
    Ok(UniPose9DNet::with_kernels(
        golden_varbuilder(cfg, base_seed)?,
        cfg,
        kernels,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_reference_values() {
        // The SplitMix64 stream seeded with 0: first outputs (Vigna's reference implementation).
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(GOLDEN), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(splitmix64(GOLDEN.wrapping_mul(2)), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn fnv1a64_reference_values() {
        assert_eq!(fnv1a64(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64("a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64("foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn element_rule_by_hand() {
        // s = 0: element 0 is splitmix64(0) = 0xE220A8397B1DCDAF; top 24 bits 0xE220A8 = 14819496,
        // u = 14819496 / 2^24 = 0.883301…, x = 2u − 1.
        let x0 = uniform(0, 0);
        assert_eq!(x0, 2.0 * (14_819_496.0f32 / 16_777_216.0) - 1.0);
        // Element 1 is the second stream output 0x6E789E6AA1B965F4: top 24 bits 0x6E789E.
        assert_eq!(uniform(0, 1), 2.0 * (0x6E_789E as f32 / 16_777_216.0) - 1.0);
        // base seed fnv1a64("w") makes the tensor seed s = 0.
        let v = golden_values("w", 2, Kind::FanIn(4), fnv1a64("w"));
        assert_eq!(v[0], x0 * 0.5);
        let g = golden_values("ls1.gamma", 1, Kind::Gamma, fnv1a64("ls1.gamma"));
        assert_eq!(g[0], 0.5 + 0.25 * x0);
    }

    #[test]
    fn kinds_follow_the_table() {
        let mut shapes = HashMap::new();
        shapes.insert("a.fc1.weight".to_string(), vec![8, 3]);
        shapes.insert("a.norm.weight".to_string(), vec![8]);
        shapes.insert("c.weight".to_string(), vec![4, 3, 2, 2]);
        assert_eq!(kind_of("a.fc1.weight", &[8, 3], &shapes), Kind::FanIn(3));
        assert_eq!(kind_of("a.fc1.bias", &[8], &shapes), Kind::FanIn(3));
        assert_eq!(kind_of("c.weight", &[4, 3, 2, 2], &shapes), Kind::FanIn(12));
        assert_eq!(kind_of("a.norm.weight", &[8], &shapes), Kind::NormWeight);
        assert_eq!(kind_of("a.norm.bias", &[8], &shapes), Kind::NormBias);
        assert_eq!(kind_of("x.ls2.gamma", &[8], &shapes), Kind::Gamma);
        assert_eq!(
            kind_of("visual.backbone.pos_embed", &[1, 5, 8], &shapes),
            Kind::Token
        );
    }

    #[test]
    fn small_network_builds_and_is_deterministic() {
        let cfg = ModelConfig::small();
        let a = golden_tensors(&cfg, 7).unwrap();
        let b = golden_tensors(&cfg, 7).unwrap();
        let c = golden_tensors(&cfg, 8).unwrap();
        let n = "pair_encoder.0.fc1.weight";
        let va: Vec<f32> = a[n].flatten_all().unwrap().to_vec1().unwrap();
        let vb: Vec<f32> = b[n].flatten_all().unwrap().to_vec1().unwrap();
        let vc: Vec<f32> = c[n].flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(va, vb);
        assert_ne!(va, vc);
        let bound = 1.0 / ((3 + 4 * cfg.embed_dim) as f32).sqrt();
        assert!(va.iter().all(|v| v.abs() <= bound));
        golden_network(&cfg, 7).unwrap();
    }
}
