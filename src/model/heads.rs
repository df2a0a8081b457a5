//! Pair encoder, box-size head and Gaussian-mixture NOCS head (paper §3.3, supplement "Point Pair
//! Feature Extraction" and "Prediction Heads"; SPEC §6).
//!
//! - Pair encoder: `[(p_i1 − p_i2)/r (3) ⊕ f_i1 ⊕ f_i2]` → ResLayer(3 + 4d → 512), 4 × ResLayer(512).
//! - Box head: ResLayers 512 → 256 → 64 → 3, metric size in metres, no activation.
//! - NOCS head: `[pair (512) ⊕ φ(t) (512) ⊕ x_t (6)]` → ResLayers 1030 → 512 → 512 → Kc·6 + Kc
//!   (means at `k·6 + c`, then Kc logits), and a log-std Linear(512 → 1) on the second ResLayer's
//!   output. The first ResLayer is linear in its input blocks, so [`NocsHead::pair_part`] computes
//!   the pair columns once per pair, [`NocsHead::time_part`] the φ(t) columns once per step, and
//!   [`NocsHead::forward_split`] adds the x_t columns per evaluation — the same function as
//!   [`NocsHead::forward`].
//! - Time embedding `φ(t) = [cos(t f_i) …, sin(t f_i) …]`, `f_i = exp(−ln(10000)·i/(h − 1))`,
//!   `h` = half the width (256), cos first.

use candle_core::{Device, Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ModelConfig;
use super::ops::{self, LinearWeight};
use super::reslayer::{Lin, ResLayer, forward_chain, res_chain};

/// The sinusoidal time embedding of network times `t` (`t = 1000 σ`): `[T, width]`, cos first.
/// Computed in f64 and rounded to f32 (in f32 the argument `t·f_i`, t up to 1000, would already be
/// off by ~6e-5).
pub fn time_embedding(t: &[f32], width: usize, device: &Device) -> Result<Tensor> {
    let half = width / 2;
    let ln = 10000f64.ln();
    let denom = (half.max(2) - 1) as f64;
    let freqs: Vec<f64> = (0..half).map(|i| (-ln * i as f64 / denom).exp()).collect();
    let mut out = vec![0f32; t.len() * width];
    for (row, &ti) in out.chunks_mut(width).zip(t) {
        for (i, &f) in freqs.iter().enumerate() {
            let a = ti as f64 * f;
            row[i] = a.cos() as f32;
            row[half + i] = a.sin() as f32;
        }
    }
    Tensor::from_vec(out, (t.len(), width), device)
}

/// The pair encoder.
#[derive(Clone, Debug)]
pub struct PairEncoder {
    pub layers: Vec<ResLayer>,
}

impl PairEncoder {
    /// Weights under `vb` = `pair_encoder`.
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        let dims = vec![cfg.pair_dim; cfg.pair_layers];
        Ok(PairEncoder {
            layers: res_chain(vb, 3 + 4 * cfg.embed_dim, &dims)?,
        })
    }

    /// The encoder input `[T, 3 + 4d]` from points `[N, 3]`, point features `[N, 2d]`, pairs
    /// `[T, 2]` (i64 or u32) and the ROI scale `r`.
    pub fn input(points: &Tensor, point_feat: &Tensor, pairs: &Tensor, r: f32) -> Result<Tensor> {
        let pairs = pairs.to_dtype(candle_core::DType::U32)?;
        let i1 = pairs.narrow(1, 0, 1)?.squeeze(1)?.contiguous()?;
        let i2 = pairs.narrow(1, 1, 1)?.squeeze(1)?.contiguous()?;
        let r = Tensor::new(&[r], points.device())?;
        let dp =
            (points.index_select(&i1, 0)? - points.index_select(&i2, 0)?)?.broadcast_div(&r)?;
        let f1 = point_feat.index_select(&i1, 0)?;
        let f2 = point_feat.index_select(&i2, 0)?;
        Tensor::cat(&[&dp, &f1, &f2], 1)
    }

    /// Pair features `[T, 512]`.
    pub fn forward_pairs(
        &self,
        points: &Tensor,
        point_feat: &Tensor,
        pairs: &Tensor,
        r: f32,
    ) -> Result<Tensor> {
        self.forward(&Self::input(points, point_feat, pairs, r)?)
    }
}

impl Module for PairEncoder {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        forward_chain(&self.layers, x)
    }
}

/// The box-size head.
#[derive(Clone, Debug)]
pub struct BoxHead {
    pub layers: Vec<ResLayer>,
}

impl BoxHead {
    /// Weights under `vb` = `box_head`.
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        Ok(BoxHead {
            layers: res_chain(vb, cfg.pair_dim, &cfg.box_dims)?,
        })
    }
}

impl Module for BoxHead {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        forward_chain(&self.layers, x)
    }
}

/// The pair columns of the NOCS head's first layer, computed once per pair (biases included).
#[derive(Clone, Debug)]
pub struct NocsPairPart {
    /// `fc1` pre-activation contribution `[T, 512]`.
    pub h1: Tensor,
    /// `fc0` (skip) contribution `[T, 512]`.
    pub skip: Tensor,
}

/// The φ(t) columns of the NOCS head's first layer: `[1, 512]` for a shared t or `[T, 512]`.
#[derive(Clone, Debug)]
pub struct NocsTimePart {
    pub h1: Tensor,
    pub skip: Tensor,
}

/// The NOCS head's raw outputs.
#[derive(Clone, Debug)]
pub struct NocsOutput {
    /// `[T, Kc·6 + Kc]`: means at `k·6 + c`, then Kc logits (`nocs.raw`).
    pub raw: Tensor,
    /// `[T, 1]` (`nocs.logstd`).
    pub logstd: Tensor,
}

/// Weight columns of one Lin split into (pair, time, x_t) blocks.
#[derive(Clone, Debug)]
struct Split {
    pair: LinearWeight,
    time: LinearWeight,
    x: LinearWeight,
    bias: Tensor,
}

impl Split {
    fn new(l: &Lin, pair: usize, time: usize, x: usize) -> Result<Self> {
        Ok(Split {
            pair: l.columns(0, pair)?,
            time: l.columns(pair, time)?,
            x: l.columns(pair + time, x)?,
            bias: l.bias.clone(),
        })
    }
}

/// The Gaussian-mixture NOCS head with its log-std head.
#[derive(Clone, Debug)]
pub struct NocsHead {
    pub mlp: Vec<ResLayer>,
    pub logstd: Lin,
    pub time_dim: usize,
    fc1: Split,
    fc0: Split,
}

impl NocsHead {
    /// Weights under `vb` = `nocs_head`.
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> Result<Self> {
        let d_in = cfg.pair_dim + cfg.time_dim + cfg.nocs_channels;
        let mut dims = cfg.nocs_dims.clone();
        dims.push(cfg.gm_output_dim());
        if dims.len() < 3 {
            candle_core::bail!(
                "nocs head needs two hidden ResLayers, config has {}",
                cfg.nocs_dims.len()
            );
        }
        let mlp = res_chain(vb.pp("mlp"), d_in, &dims)?;
        let logstd = Lin::new(vb.pp("logstd"), dims[dims.len() - 2], 1)?;
        let first = &mlp[0];
        let (p, t, x) = (cfg.pair_dim, cfg.time_dim, cfg.nocs_channels);
        let fc1 = Split::new(&first.fc1, p, t, x)?;
        let fc0 = match &first.fc0 {
            Some(fc0) => Split::new(fc0, p, t, x)?,
            None => candle_core::bail!("nocs head's first ResLayer must change width"),
        };
        Ok(NocsHead {
            mlp,
            logstd,
            time_dim: t,
            fc1,
            fc0,
        })
    }

    /// Pair columns of the first layer (biases included), once per pair.
    pub fn pair_part(&self, pair_feat: &Tensor) -> Result<NocsPairPart> {
        Ok(NocsPairPart {
            h1: ops::linear(pair_feat, &self.fc1.pair, Some(&self.fc1.bias))?,
            skip: ops::linear(pair_feat, &self.fc0.pair, Some(&self.fc0.bias))?,
        })
    }

    /// φ(t) columns of the first layer for network times `t` (one value shared by all pairs, or
    /// one per pair).
    pub fn time_part(&self, t: &[f32], device: &Device) -> Result<NocsTimePart> {
        let phi = time_embedding(t, self.time_dim, device)?;
        Ok(NocsTimePart {
            h1: ops::linear(&phi, &self.fc1.time, None)?,
            skip: ops::linear(&phi, &self.fc0.time, None)?,
        })
    }

    /// One evaluation from the precomputed parts and `x_t` `[T, 6]`.
    pub fn forward_split(
        &self,
        pair: &NocsPairPart,
        time: &NocsTimePart,
        x_t: &Tensor,
    ) -> Result<NocsOutput> {
        let h1 = pair
            .h1
            .broadcast_add(&time.h1)?
            .add(&ops::linear(x_t, &self.fc1.x, None)?)?;
        let skip =
            pair.skip
                .broadcast_add(&time.skip)?
                .add(&ops::linear(x_t, &self.fc0.x, None)?)?;
        let h = self.mlp[0].finish(&h1, &skip)?;
        self.tail(&h)
    }

    fn tail(&self, h0: &Tensor) -> Result<NocsOutput> {
        let last = self.mlp.len() - 1;
        let h = forward_chain(&self.mlp[1..last], h0)?;
        let logstd = self.logstd.forward(&h)?;
        let raw = self.mlp[last].forward(&h)?;
        Ok(NocsOutput { raw, logstd })
    }

    /// The plain forward: `[pair ⊕ φ(t) ⊕ x_t]` through the whole head (`t` one per pair).
    pub fn forward(&self, pair_feat: &Tensor, x_t: &Tensor, t: &[f32]) -> Result<NocsOutput> {
        let phi = time_embedding(t, self.time_dim, pair_feat.device())?;
        let x = Tensor::cat(&[pair_feat, &phi, x_t], 1)?;
        let h = self.mlp[0].forward(&x)?;
        self.tail(&h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::golden_init::golden_network;

    #[test]
    fn split_evaluation_is_the_plain_forward() {
        let cfg = ModelConfig::small();
        let net = golden_network(&cfg, 11).unwrap();
        let dev = Device::Cpu;
        let t = 16;
        let pair = Tensor::randn(0f32, 1.0, (t, cfg.pair_dim), &dev).unwrap();
        let x_t = Tensor::randn(0f32, 1.0, (t, 6), &dev).unwrap();
        let times = vec![437.5f32; t];
        let plain = net.nocs_head.forward(&pair, &x_t, &times).unwrap();
        let pp = net.nocs_head.pair_part(&pair).unwrap();
        let tp = net.nocs_head.time_part(&[437.5], &dev).unwrap();
        let split = net.nocs_head.forward_split(&pp, &tp, &x_t).unwrap();
        for (a, b) in [(&plain.raw, &split.raw), (&plain.logstd, &split.logstd)] {
            let d: f32 = (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap()
                .to_scalar()
                .unwrap();
            assert!(d < 1e-5, "split differs by {d}");
        }
        assert_eq!(plain.raw.dims(), &[t, cfg.gm_output_dim()]);
    }

    #[test]
    fn time_embedding_by_hand() {
        let e: Vec<Vec<f32>> = time_embedding(&[0.0, 2.0], 4, &Device::Cpu)
            .unwrap()
            .to_vec2()
            .unwrap();
        // half = 2: f = [1, 1e-4]; t = 0 → cos 1, sin 0.
        assert_eq!(e[0], vec![1.0, 1.0, 0.0, 0.0]);
        assert_eq!(e[1][0], 2f64.cos() as f32);
        assert_eq!(e[1][3], (2e-4f64).sin() as f32);
    }
}
