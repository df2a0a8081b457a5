//! Pair encoder, box-size head and Gaussian-mixture NOCS head (paper §3.3, supplement "Point Pair
//! Feature Extraction" and "Prediction Heads"; CONVENTIONS §6).
//!
//! - Pair encoder: `[(p_i1 − p_i2)/r (3) ⊕ f_i1 ⊕ f_i2]` → ResLayer(3 + 4d → 512), 4 × ResLayer(512).
//!   The first layer is split by input block (the point-feature columns once per point, then
//!   gathered per pair) and finished fused over blocks of rows: each task gathers its rows'
//!   `relu(fc1)` and `fc0` parts into its own buffers and runs `fc2` on them there, bitwise the
//!   tensor path, without the `[T, 512]` pre-activation tensors (about 21 MB fewer bytes allocated
//!   per call at T = 2048, N = 1024).
//! - Box head: ResLayers 512 → 256 → 64 → 3, metric size in metres, no activation.
//! - NOCS head: `[pair (512) ⊕ φ(t) (512) ⊕ x_t (6)]` → ResLayers 1030 → 512 → 512 → Kc·6 + Kc
//!   (means at `k·6 + c`, then Kc logits), and a log-std Linear(512 → 1) on the second ResLayer's
//!   output. The first ResLayer is linear in its input blocks, so [`NocsHead::pair_part`] computes
//!   the pair columns once per pair, [`NocsHead::time_part`] the φ(t) columns once per step, and
//!   [`NocsHead::forward_split`] adds the x_t columns per evaluation — the same function as
//!   [`NocsHead::forward`].
//!   At one shared t the whole evaluation runs fused over blocks of rows, one task each
//!   (`fused_eval`): every Linear is the same kernel call with the same epilogue as the
//!   layer-by-layer path, so the result is bitwise that path's, while a block's activations stay
//!   in the core's cache instead of streaming `[T, 512]` tensors through memory between layers.
//! - Time embedding `φ(t) = [cos(t f_i) …, sin(t f_i) …]`, `f_i = exp(−ln(10000)·i/(h − 1))`,
//!   `h` = half the width (256), cos first.

use candle_core::{Device, Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ModelConfig;
use super::kernels;
use super::ops::{self, Act, Kernels, LinearWeight};
use super::reslayer::{FusedChain, FusedLin, Lin, ResLayer, forward_chain, res_chain};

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
    /// The first layer's point-feature columns, for [`PairEncoder::forward_pairs`].
    split: PairSplit,
}

/// The first ResLayer of the pair encoder split by input block. Its input is
/// `[dp (3) ⊕ f_i1 (2d) ⊕ f_i2 (2d)]` and both its `fc1` and `fc0` are linear in it, so the
/// `f_i1` and `f_i2` columns can be applied once per *point* and gathered per pair: one
/// `[N, 2d] × [2d, 4·512]` product instead of two `[T, 3 + 4d] × [3 + 4d, 512]` ones (half the
/// multiply-adds at N = 1024, T = 2048; the same function up to rounding, like the NOCS head's
/// split in CONVENTIONS §6).
#[derive(Clone, Debug)]
struct PairSplit {
    /// Rows `[fc1 ← f_i1; fc0 ← f_i1; fc1 ← f_i2; fc0 ← f_i2]`, each `[w, 2d]`: `[4w, 2d]`.
    point: LinearWeight,
    /// `fc1` and `fc0` columns of `dp`, `[w][3]` each, and their biases.
    dp1: Vec<[f32; 3]>,
    dp0: Vec<[f32; 3]>,
    b1: Vec<f32>,
    b0: Vec<f32>,
}

impl PairSplit {
    fn new(first: &ResLayer, fd: usize) -> Result<Self> {
        let Some(fc0) = &first.fc0 else {
            candle_core::bail!("pair encoder's first ResLayer must change width")
        };
        let fc1 = &first.fc1;
        let (w, k) = fc1.weight.dims();
        if k != 3 + 2 * fd || fc0.weight.dims() != (w, k) {
            candle_core::bail!(
                "pair encoder's first layer is {w}×{k}, expected ×{}",
                3 + 2 * fd
            )
        }
        // Each weight back in torch layout once; its column blocks are views of it.
        let (w1, w0) = (fc1.weight.to_tensor()?, fc0.weight.to_tensor()?);
        let point = Tensor::cat(
            &[
                w1.narrow(1, 3, fd)?,
                w0.narrow(1, 3, fd)?,
                w1.narrow(1, 3 + fd, fd)?,
                w0.narrow(1, 3 + fd, fd)?,
            ],
            0,
        )?;
        let dp = |w: &Tensor| -> Result<Vec<[f32; 3]>> {
            Ok(w.narrow(1, 0, 3)?
                .to_dtype(candle_core::DType::F32)?
                .to_vec2::<f32>()?
                .into_iter()
                .map(|r| [r[0], r[1], r[2]])
                .collect())
        };
        let bias = |l: &Lin| l.bias.to_dtype(candle_core::DType::F32)?.to_vec1::<f32>();
        Ok(PairSplit {
            point: LinearWeight::new(point, fc1.weight.kernels())?,
            dp1: dp(&w1)?,
            dp0: dp(&w0)?,
            b1: bias(fc1)?,
            b0: bias(fc0)?,
        })
    }

    /// The per-point products `[N, 4w]` (`pp`), the points and the pair indices, checked.
    fn gather_inputs(
        &self,
        points: &Tensor,
        point_feat: &Tensor,
        pairs: &Tensor,
    ) -> Result<(Tensor, Vec<f32>, Vec<u32>)> {
        let per_point = ops::linear(point_feat, &self.point, None)?
            .to_dtype(candle_core::DType::F32)?
            .contiguous()?;
        let pts = points
            .to_dtype(candle_core::DType::F32)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let idx = pairs
            .to_dtype(candle_core::DType::U32)?
            .flatten_all()?
            .to_vec1::<u32>()?;
        let n = pts.len() / 3;
        if per_point.dims() != [n, 4 * self.b1.len()] {
            candle_core::bail!(
                "pair encoder: point products {:?}, expected [{n}, {}]",
                per_point.dims(),
                4 * self.b1.len()
            )
        }
        if let Some(bad) = idx.iter().find(|&&i| i as usize >= n) {
            candle_core::bail!("pair index {bad} out of range for {n} points")
        }
        Ok((per_point, pts, idx))
    }

    /// The first layer's `fc1` (ReLU applied when `relu`) and `fc0` pre-activations of the
    /// pairs `g.rows`, into `h1` and `skip` (`rows.len() × w` each), from the per-point
    /// products, the points and the pair indices of [`PairSplit::gather_inputs`]. Compiled per
    /// instruction set ([`gather_rows_body`]).
    fn gather_rows(&self, g: Gather<'_>, h1: &mut [f32], skip: &mut [f32]) {
        gather_rows_mv(kernels::best_isa(), self, g, h1, skip)
    }

    /// The first layer's `fc1` and `fc0` pre-activations `[T, w]` each.
    fn first_layer(
        &self,
        points: &Tensor,
        point_feat: &Tensor,
        pairs: &Tensor,
        r: f32,
    ) -> Result<(Tensor, Tensor)> {
        let w = self.b1.len();
        let (per_point, pts, idx) = self.gather_inputs(points, point_feat, pairs)?;
        let t = idx.len() / 2;
        let mut h1 = vec![0f32; t * w];
        let mut skip = vec![0f32; t * w];
        kernels::with_slice(&per_point, |pp| {
            use rayon::prelude::*;
            let threads = rayon::current_num_threads();
            let ranges = kernels::balanced_blocks(t, threads, PAIR_ROW_BLOCK, 32);
            kernels::split_rows(&mut h1, w, &ranges)
                .into_par_iter()
                .zip(kernels::split_rows(&mut skip, w, &ranges))
                .for_each(|((rows, h1), (_, skip))| {
                    let g = Gather { pp, pts: &pts, idx: &idx, r, rows, relu: false };
                    self.gather_rows(g, h1, skip)
                });
        })?;
        let dev = points.device();
        Ok((
            Tensor::from_vec(h1, (t, w), dev)?,
            Tensor::from_vec(skip, (t, w), dev)?,
        ))
    }

    /// The whole first ResLayer `fc2(relu(h1)) + skip` `[T, w]`, fused over blocks of rows: each
    /// task gathers its rows' pre-activations into its own buffers and runs `layer`'s `fc2` on
    /// them there (the same kernel call and epilogue as [`ResLayer::finish`], so bitwise its
    /// result), instead of writing `h1`, `skip` and `relu(h1)` out as `[T, w]` tensors. `None`
    /// when `fc2` is not held packed or its bias is not f32 (the caller then runs
    /// [`PairSplit::first_layer`]).
    fn first_layer_fused(
        &self,
        layer: &ResLayer,
        points: &Tensor,
        point_feat: &Tensor,
        pairs: &Tensor,
        r: f32,
    ) -> Result<Option<Tensor>> {
        let w = self.b1.len();
        if layer.fc2.weight.dims() != (w, w) {
            return Ok(None);
        }
        let Some(fc2) = FusedLin::new(&layer.fc2)? else {
            return Ok(None);
        };
        let (per_point, pts, idx) = self.gather_inputs(points, point_feat, pairs)?;
        let t = idx.len() / 2;
        let mut out = vec![0f32; t * w];
        kernels::with_slice(&per_point, |pp| {
            use rayon::prelude::*;
            // Whole AMX row groups (32), the same number of blocks per thread.
            let threads = rayon::current_num_threads();
            let ranges = kernels::balanced_blocks(t, threads, PAIR_ROW_BLOCK, 32);
            let block = ranges.iter().map(|r| r.len()).max().unwrap_or(0);
            kernels::split_rows(&mut out, w, &ranges)
                .into_par_iter()
                .for_each(|(rows, o)| {
                    let n = rows.len() * w;
                    kernels::with_buffers(block * w, |[a1, skip]| {
                        let (a1, skip) = (&mut a1[..n], &mut skip[..n]);
                        let g = Gather { pp, pts: &pts, idx: &idx, r, rows: rows.clone(), relu: true };
                        self.gather_rows(g, a1, skip);
                        fc2.run(a1, rows.len(), Some(skip), Act::None, o);
                    })
                });
        })?;
        Ok(Some(Tensor::from_vec(out, (t, w), points.device())?))
    }
}

/// What [`PairSplit::gather_rows`] reads: the per-point products, the points, the pair
/// indices, the radius, the pairs (rows) and whether to apply the ReLU.
struct Gather<'a> {
    pp: &'a [f32],
    pts: &'a [f32],
    idx: &'a [u32],
    r: f32,
    rows: std::ops::Range<usize>,
    relu: bool,
}

crate::model::kernels::simd::multiversion!(
    fn gather_rows_mv(split: &PairSplit, g: Gather<'_>, h1: &mut [f32], skip: &mut [f32]) =>
        gather_rows_body
);

/// [`PairSplit::gather_rows`]'s loop. Plain products and sums in a fixed order (Rust never
/// contracts them into FMAs), so every instruction set gives the same bits.
#[inline(always)]
fn gather_rows_body(split: &PairSplit, g: Gather<'_>, h1: &mut [f32], skip: &mut [f32]) {
    let Gather { pp, pts, idx, r, rows, relu } = g;
    let w = split.b1.len();
    let (dp1, dp0) = (&split.dp1[..w], &split.dp0[..w]);
    let (b1, b0) = (&split.b1[..w], &split.b0[..w]);
    for (ti, (h1r, skr)) in rows.zip(h1.chunks_exact_mut(w).zip(skip.chunks_exact_mut(w))) {
        let (i1, i2) = (idx[2 * ti] as usize, idx[2 * ti + 1] as usize);
        // (p_i1 − p_i2) / r, as the reference computes it.
        let dp: [f32; 3] = std::array::from_fn(|c| (pts[3 * i1 + c] - pts[3 * i2 + c]) / r);
        let a = &pp[i1 * 4 * w..i1 * 4 * w + 2 * w];
        let b = &pp[i2 * 4 * w + 2 * w..(i2 + 1) * 4 * w];
        for j in 0..w {
            let d1 = dp1[j];
            let d0 = dp0[j];
            // Plain products (no `mul_add`: the baseline target has no FMA, and a software
            // fma per element would cost more than the gather).
            let g1 = dp[0] * d1[0] + dp[1] * d1[1] + dp[2] * d1[2];
            let g0 = dp[0] * d0[0] + dp[1] * d0[1] + dp[2] * d0[2];
            let v1 = ((b1[j] + g1) + a[j]) + b[j];
            // `max(0)` as the tensor path's ReLU computes it (candle's `relu`).
            h1r[j] = if relu { v1.max(0f32) } else { v1 };
            skr[j] = ((b0[j] + g0) + a[w + j]) + b[w + j];
        }
    }
}

/// Rows per task of the pair encoder's first layer (about: evened out over the threads in whole
/// 32-row groups, [`kernels::balanced_blocks`]), the packed kernel's own row block: `fc2` reads a
/// block's `relu(h1)` (192 × 512 f32, 384 KB) once per weight panel, from the core's L2 cache.
const PAIR_ROW_BLOCK: usize = 192;

impl PairEncoder {
    /// Weights under `vb` = `pair_encoder`.
    pub fn new(vb: VarBuilder, cfg: &ModelConfig, k: &Kernels) -> Result<Self> {
        let dims = vec![cfg.pair_dim; cfg.pair_layers];
        let layers = res_chain(vb, 3 + 4 * cfg.embed_dim, &dims, k)?;
        let Some(first) = layers.first() else {
            candle_core::bail!("pair encoder needs at least one ResLayer")
        };
        let split = PairSplit::new(first, 2 * cfg.embed_dim)?;
        Ok(PairEncoder { layers, split })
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

    /// Pair features `[T, 512]`. When there are fewer points than pairs, the first layer runs
    /// split by input block (point-feature columns once per point, then gathered per pair);
    /// otherwise as [`PairEncoder::forward`] on [`PairEncoder::input`]. Both are the same
    /// function.
    pub fn forward_pairs(
        &self,
        points: &Tensor,
        point_feat: &Tensor,
        pairs: &Tensor,
        r: f32,
    ) -> Result<Tensor> {
        let (n, t) = (points.dim(0)?, pairs.dim(0)?);
        if n >= t || points.dtype() != candle_core::DType::F32 {
            return self.forward(&Self::input(points, point_feat, pairs, r)?);
        }
        let first = &self.layers[0];
        let h = match self.split.first_layer_fused(first, points, point_feat, pairs, r)? {
            Some(h) => h,
            None => {
                let (h1, skip) = self.split.first_layer(points, point_feat, pairs, r)?;
                first.finish(&h1, &skip)?
            }
        };
        forward_chain(&self.layers[1..], &h)
    }

    /// [`PairEncoder::forward_pairs`] without the split (the reference's order of operations).
    pub fn forward_pairs_plain(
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
    pub fn new(vb: VarBuilder, cfg: &ModelConfig, k: &Kernels) -> Result<Self> {
        Ok(BoxHead {
            layers: res_chain(vb, cfg.pair_dim, &cfg.box_dims, k)?,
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

/// Rows per task of the NOCS head's fused evaluation (about: evened out over the threads in
/// whole 32-row groups, [`kernels::balanced_blocks`]).
const NOCS_ROW_BLOCK: usize = 192;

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
    pub fn new(vb: VarBuilder, cfg: &ModelConfig, k: &Kernels) -> Result<Self> {
        let d_in = cfg.pair_dim + cfg.time_dim + cfg.nocs_channels;
        let mut dims = cfg.nocs_dims.clone();
        dims.push(cfg.gm_output_dim());
        if dims.len() < 3 {
            candle_core::bail!(
                "nocs head needs two hidden ResLayers, config has {}",
                cfg.nocs_dims.len()
            );
        }
        let mlp = res_chain(vb.pp("mlp"), d_in, &dims, k)?;
        let logstd = Lin::new(vb.pp("logstd"), dims[dims.len() - 2], 1, k)?;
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
        if time.h1.dim(0)? == 1
            && let Some(out) = self.fused_eval(pair, time, x_t)?
        {
            return Ok(out);
        }
        self.forward_split_layers(pair, time, x_t)
    }

    /// [`NocsHead::forward_split`] layer by layer, on tensors.
    fn forward_split_layers(
        &self,
        pair: &NocsPairPart,
        time: &NocsTimePart,
        x_t: &Tensor,
    ) -> Result<NocsOutput> {
        if time.h1.dim(0)? == 1 {
            // One shared t: the φ(t) part is a bias, so each first-layer half is one fused pass
            // `act(pair + (x_t·Wₓᵀ + φ-part))` (ReLU fused for fc1, whose output is only used
            // activated).
            let (tb1, tb0) = (time.h1.squeeze(0)?, time.skip.squeeze(0)?);
            let a1 = ops::linear_fused(x_t, &self.fc1.x, Some(&tb1), Some(&pair.h1), Act::Relu)?;
            let skip =
                ops::linear_fused(x_t, &self.fc0.x, Some(&tb0), Some(&pair.skip), Act::None)?;
            let h = self.mlp[0].finish_activated(&a1, &skip)?;
            return self.tail(&h);
        }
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

    /// [`NocsHead::forward_split`] at one shared t, fused over blocks of rows (module docs);
    /// `None` when a weight is not held packed or an input is not an f32 CPU tensor of the
    /// expected shape (the caller then runs the layer-by-layer path).
    fn fused_eval(
        &self,
        pair: &NocsPairPart,
        time: &NocsTimePart,
        x_t: &Tensor,
    ) -> Result<Option<NocsOutput>> {
        use candle_core::DType;
        let last = self.mlp.len() - 1;
        if last < 2 {
            return Ok(None);
        }
        let f32_cpu = |t: &Tensor| t.dtype() == DType::F32 && t.device().is_cpu();
        if ![&pair.h1, &pair.skip, &time.h1, &time.skip, x_t]
            .into_iter()
            .all(f32_cpu)
            || x_t.rank() != 2
        {
            return Ok(None);
        }
        let (m, c) = x_t.dims2()?;
        let width = self.mlp[0].d_out;
        if c != self.fc1.x.dims().1
            || pair.h1.dims() != [m, width]
            || pair.skip.dims() != [m, width]
        {
            return Ok(None);
        }
        let vec = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
        let (Some(fc1x), Some(fc0x), Some(fc2), Some(logstd)) = (
            FusedLin::with_bias(&self.fc1.x, vec(&time.h1)?),
            FusedLin::with_bias(&self.fc0.x, vec(&time.skip)?),
            FusedLin::with_bias(&self.mlp[0].fc2.weight, vec(&self.mlp[0].fc2.bias)?),
            FusedLin::with_bias(&self.logstd.weight, vec(&self.logstd.bias)?),
        ) else {
            return Ok(None);
        };
        let (Some(mid), Some(tail)) = (
            FusedChain::new(&self.mlp[1..last])?,
            FusedChain::new(&self.mlp[last..])?,
        ) else {
            return Ok(None);
        };
        let d_mid = self.mlp[last].d_in;
        let out_w = tail.width_out;
        let (x_t, h1, skip) = (x_t.contiguous()?, pair.h1.contiguous()?, pair.skip.contiguous()?);
        let mut raw = vec![0f32; m * out_w];
        let mut ls = vec![0f32; m];
        kernels::with_slice(&x_t, |xs| {
            kernels::with_slice(&h1, |h1| {
                kernels::with_slice(&skip, |sk| {
                    use rayon::prelude::*;
                    let threads = rayon::current_num_threads();
                    // Whole AMX row groups (32), the same number of blocks per thread, as
                    // even as that allows (fixed blocks of 192 left one of two threads at
                    // least 1088 of 2048 rows).
                    let ranges = kernels::balanced_blocks(m, threads, NOCS_ROW_BLOCK, 32);
                    let block = ranges.iter().map(|r| r.len()).max().unwrap_or(0);
                    let wmax = width.max(mid.width_max).max(tail.width_max).max(d_mid);
                    kernels::split_rows(&mut raw, out_w, &ranges)
                        .into_par_iter()
                        .zip(kernels::split_rows(&mut ls, 1, &ranges))
                        .for_each(|((rr, raw), (_, ls))| {
                            let r0 = rr.start;
                            // The chain's four buffers, then a1, skip, h and the middle layers'
                            // output.
                            kernels::with_buffers(block * wmax, |chain| {
                                kernels::with_buffers(block * wmax, |own| {
                                    let [a1, skb, h, hm] = own;
                                    let rows = ls.len();
                                    let xs = &xs[r0 * c..(r0 + rows) * c];
                                    let (n, nm) = (rows * width, rows * d_mid);
                                    let span = r0 * width..r0 * width + n;
                                    fc1x.run(xs, rows, Some(&h1[span.clone()]), Act::Relu, a1);
                                    fc0x.run(xs, rows, Some(&sk[span]), Act::None, skb);
                                    fc2.run(&a1[..n], rows, Some(&skb[..n]), Act::None, h);
                                    let hm = &mut hm[..nm];
                                    mid.run_layers(chain, rows, width, Some(&h[..n]), Some(hm));
                                    logstd.run(hm, rows, None, Act::None, ls);
                                    tail.run_layers(chain, rows, d_mid, Some(hm), Some(raw));
                                })
                            })
                        });
                })
            })
        })???;
        let dev = x_t.device();
        Ok(Some(NocsOutput {
            raw: Tensor::from_vec(raw, (m, out_w), dev)?,
            logstd: Tensor::from_vec(ls, (m, 1), dev)?,
        }))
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
    fn pair_gather_gives_the_same_bits_on_every_instruction_set() {
        use crate::model::kernels::Isa;
        let cfg = ModelConfig::small();
        let net = golden_network(&cfg, 5).unwrap();
        let split = &net.pair_encoder.split;
        let w = split.b1.len();
        let (n, t) = (40, 37);
        // The golden weights' deterministic values (within the model module).
        let uniform = |seed: u64, len: usize| -> Vec<f32> {
            (0..len as u64).map(|i| crate::model::golden_init::uniform(seed, i)).collect()
        };
        let pp = uniform(7, n * 4 * w);
        let pts: Vec<f32> = uniform(8, n * 3).into_iter().map(|v| 0.1 * v).collect();
        let idx: Vec<u32> = (0..2 * t).map(|i| ((i * 17 + i / 3) % n) as u32).collect();
        let run = |isa: Isa, relu: bool| {
            let (mut h1, mut skip) = (vec![0f32; (t - 3) * w], vec![0f32; (t - 3) * w]);
            let g = Gather { pp: &pp, pts: &pts, idx: &idx, r: 0.07, rows: 3..t, relu };
            gather_rows_mv(isa, split, g, &mut h1, &mut skip);
            (h1, skip)
        };
        for relu in [false, true] {
            let want = run(Isa::Scalar, relu);
            assert!(want.0.iter().chain(&want.1).any(|v| *v != 0.0));
            assert_eq!(relu, want.0.iter().all(|v| *v >= 0.0));
            for isa in [Isa::Avx2, Isa::Avx512].into_iter().filter(|i| i.supported()) {
                let got = run(isa, relu);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got.0), bits(&want.0), "{isa:?} fc1, relu {relu}");
                assert_eq!(bits(&got.1), bits(&want.1), "{isa:?} fc0, relu {relu}");
            }
        }
    }

    /// f32, the bf16 tier on this CPU's hardware path (its f32 fallback without bf16
    /// instructions) and the bf16 tier emulated, whose bf16-held weights run on every CPU.
    fn tier_configs() -> [(crate::model::Precision, crate::model::KernelConfig); 3] {
        use crate::model::{KernelConfig, Precision};
        [
            (Precision::F32, KernelConfig::default()),
            (Precision::Bf16, KernelConfig::default()),
            (Precision::Bf16, KernelConfig::bf16_emulated()),
        ]
    }

    /// The fused evaluation at a shared t is the layer-by-layer one bitwise, in f32 and in the
    /// bf16 tier (hardware and emulated), on 1 and 3 threads, with a row count that leaves
    /// partial blocks.
    #[test]
    fn fused_evaluation_is_the_layer_path_bitwise() {
        use crate::model::golden_init::golden_network_with;
        let cfg = ModelConfig::small();
        let dev = Device::Cpu;
        let t = 461;
        let pair = Tensor::randn(0f32, 1.0, (t, cfg.pair_dim), &dev).unwrap();
        let x_t = Tensor::randn(0f32, 1.0, (t, 6), &dev).unwrap();
        for (precision, kc) in tier_configs() {
            let k = Kernels::new(&kc, precision);
            let net = golden_network_with(&cfg, 11, &k).unwrap();
            let head = &net.nocs_head;
            let pp = head.pair_part(&pair).unwrap();
            let tp = head.time_part(&[437.5], &dev).unwrap();
            let layers = head.forward_split_layers(&pp, &tp, &x_t).unwrap();
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let fused = pool
                    .install(|| head.fused_eval(&pp, &tp, &x_t))
                    .unwrap()
                    .expect("packed weights take the fused evaluation");
                for (a, b) in [(&layers.raw, &fused.raw), (&layers.logstd, &fused.logstd)] {
                    assert_eq!(a.dims(), b.dims());
                    let (a, b) = (
                        a.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                        b.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                    );
                    if let Some(i) = (0..a.len()).find(|&i| a[i].to_bits() != b[i].to_bits()) {
                        let path = k.matmul();
                        panic!("{path:?} {threads} threads: element {i}: {} vs {}", a[i], b[i]);
                    }
                }
            }
        }
    }

    /// The pair encoder's fused first layer is the tensor path (`first_layer` then
    /// `ResLayer::finish`) bitwise, in f32 and in the bf16 tier (hardware and emulated), on 1
    /// and 3 threads, with a pair count that leaves partial blocks.
    #[test]
    fn fused_first_pair_layer_is_the_tensor_path_bitwise() {
        use crate::model::golden_init::golden_network_with;
        let cfg = ModelConfig::small();
        let dev = Device::Cpu;
        let (n, t) = (53usize, 461usize);
        let points = (Tensor::randn(0f32, 1.0, (n, 3), &dev).unwrap() * 0.05).unwrap();
        let feat = Tensor::randn(0f32, 1.0, (n, 2 * cfg.embed_dim), &dev).unwrap();
        let idx: Vec<i64> = (0..2 * t as i64).map(|i| (i * 11 + i / 5) % n as i64).collect();
        let pairs = Tensor::from_vec(idx, (t, 2), &dev).unwrap();
        for (precision, kc) in tier_configs() {
            let k = Kernels::new(&kc, precision);
            let net = golden_network_with(&cfg, 13, &k).unwrap();
            let e = &net.pair_encoder;
            let (h1, skip) = e.split.first_layer(&points, &feat, &pairs, 0.2).unwrap();
            let want = e.layers[0].finish(&h1, &skip).unwrap();
            let want = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let got = pool
                    .install(|| {
                        e.split
                            .first_layer_fused(&e.layers[0], &points, &feat, &pairs, 0.2)
                    })
                    .unwrap()
                    .expect("packed weights take the fused first layer");
                assert_eq!(got.dims(), &[t, cfg.pair_dim]);
                let got = got.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                if let Some(i) = (0..want.len()).find(|&i| want[i].to_bits() != got[i].to_bits()) {
                    let (a, b) = (want[i], got[i]);
                    panic!("{:?} {threads} threads: element {i}: {a} vs {b}", k.matmul());
                }
            }
        }
    }

    #[test]
    fn pair_split_is_the_plain_encoder() {
        for cfg in [ModelConfig::small(), ModelConfig::vits14()] {
            let net = golden_network(&cfg, 12).unwrap();
            let dev = Device::Cpu;
            let (n, t) = (40usize, 96usize);
            let points = (Tensor::randn(0f32, 1.0, (n, 3), &dev).unwrap() * 0.05).unwrap();
            let feat = Tensor::randn(0f32, 1.0, (n, 2 * cfg.embed_dim), &dev).unwrap();
            let idx: Vec<i64> = (0..2 * t as i64)
                .map(|i| (i * 7 + i / 3) % n as i64)
                .collect();
            let pairs = Tensor::from_vec(idx, (t, 2), &dev).unwrap();
            let e = &net.pair_encoder;
            let split = e.forward_pairs(&points, &feat, &pairs, 0.2).unwrap();
            let plain = e.forward_pairs_plain(&points, &feat, &pairs, 0.2).unwrap();
            assert_eq!(split.dims(), &[t, cfg.pair_dim]);
            let scale: f32 = plain.abs().unwrap().max_all().unwrap().to_scalar().unwrap();
            let d: f32 = (&split - &plain)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar()
                .unwrap();
            assert!(
                d <= 2e-6 * scale.max(1.0),
                "split differs by {d} (scale {scale})"
            );
            // An index past the points is an error, not a panic.
            let bad = Tensor::from_vec(vec![0i64, n as i64], (1, 2), &dev).unwrap();
            let wide = Tensor::zeros((2 * t, 2), candle_core::DType::I64, &dev).unwrap();
            let pairs_bad = Tensor::cat(&[&wide, &bad], 0).unwrap();
            assert!(e.forward_pairs(&points, &feat, &pairs_bad, 0.2).is_err());
        }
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
