//! GM-ODE sampler: turns the NOCS head's Gaussian-mixture velocity prediction into per-pair NOCS
//! (paper §3.3 "Gaussian-mixture flow matching"; CONVENTIONS §6 "u → x0", CONVENTIONS §7).
//!
//! The NOCS head predicts, for every pair, a Gaussian mixture (GM) over the flow velocity
//! `u = ε − x0` at the noisy NOCS `x_t = (1 − σ) x0 + σ ε`. [`sample`] integrates the probability-flow
//! ODE from pure noise (σ = 1) to σ = 0 with GMFlow's GM-ODE solver: `num_steps` network
//! evaluations (16), each followed by `num_substeps` Euler substeps (2). Substep 0 uses the mean of
//! the x0-GM; later substeps reweight the same GM to the current `x` analytically (the GM posterior
//! mean, no extra network call). With `order = 2` GMFlow's second-order correction
//! (`gm_2nd_order`, no guidance) is applied to each step's GM.
//!
//! The sampler is batched: all pairs of all objects of a frame go through one [`GmHead::eval`] per
//! step (the pairs share the time). The per-pair mixture arithmetic (the logits' log-softmax in
//! [`GmOutput::from_raw`], u → x0, the order-2 correction, the substeps) is done in `f64`, eight
//! pairs side by side (structure of arrays over the pairs, so each loop body is one branch-free
//! vector operation; exponentials by a vectorizable f64 `exp`), in parallel over fixed blocks of
//! 64 pairs with rayon, without allocations per pair or step; the result does not depend on the
//! thread count, nor on which pairs share a block.
//!
//! Formulas: `docs/SAMPLER.md` (GMFlow's `FlowEulerODE` sampler, `output_mode = "mean"`, derived
//! there step by step) and `docs/CONVENTIONS.md` §7.

use crate::model::kernels::best_isa;
use crate::rng::Rng;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Network time scale: the network sees `t = T_SCALE · σ` (CONVENTIONS §6).
pub const T_SCALE: f64 = 1000.0;
/// Clamp used by GMFlow for σ and denominators.
const EPS: f64 = 1e-6;

/// Sampler settings (CONVENTIONS §7). `Default` is the paper's: 16 steps × 2 substeps, order 1, shift 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplerConfig {
    /// Network evaluations (16).
    pub num_steps: usize,
    /// Euler substeps per network evaluation (2); substeps after the first use the GM posterior.
    pub num_substeps: usize,
    /// 1 = GM-ODE (the paper's); 2 = GMFlow's second-order GM correction (`gm_2nd_order`).
    pub order: u8,
    /// Time-shift of the flow schedule, `σ ← shift σ / (1 + (shift − 1) σ)` (1 = uniform).
    pub shift: f64,
    /// Order-2 error-power coefficient `ca` of `gm_2nd_order` (0.005 in GMFlow).
    pub order2_ca: f64,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        SamplerConfig {
            num_steps: 16,
            num_substeps: 2,
            order: 1,
            shift: 1.0,
            order2_ca: 0.005,
        }
    }
}

impl SamplerConfig {
    /// The paper's sampler (same as `Default`).
    pub fn paper() -> Self {
        Self::default()
    }
    /// The paper's step budget with the second-order GM correction.
    pub fn order2() -> Self {
        SamplerConfig {
            order: 2,
            ..Self::default()
        }
    }
    /// Half the network evaluations (8 × 2), for quick previews.
    pub fn fast() -> Self {
        SamplerConfig {
            num_steps: 8,
            ..Self::default()
        }
    }
    /// Total number of Euler substeps `n = num_steps · num_substeps`.
    pub fn total_substeps(&self) -> usize {
        self.num_steps * self.num_substeps
    }
    /// Checks every field is in range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config { message: m });
        if !(1..=1024).contains(&self.num_steps) || !(1..=64).contains(&self.num_substeps) {
            return bad(format!(
                "sampler: num_steps ({}) must be in 1..=1024 and num_substeps ({}) in 1..=64",
                self.num_steps, self.num_substeps
            ));
        }
        if self.order != 1 && self.order != 2 {
            return bad(format!("sampler: order must be 1 or 2, got {}", self.order));
        }
        if !(self.shift.is_finite() && self.shift > 0.0) {
            return bad(format!(
                "sampler: shift must be finite and > 0, got {}",
                self.shift
            ));
        }
        if !(self.order2_ca.is_finite() && self.order2_ca >= 0.0) {
            return bad(format!(
                "sampler: order2_ca must be finite and ≥ 0, got {}",
                self.order2_ca
            ));
        }
        Ok(())
    }
}

/// The flow schedule of GMFlow's `FlowEulerODEScheduler.set_timesteps(n)`:
/// `σ_j = shift(1 − j/n) / (1 + (shift − 1)(1 − j/n))` for `j < n`, plus `σ_n = 0`.
/// Returns `(network times 1000 σ_j for j < n, sigmas σ_0..σ_n)`.
pub fn flow_schedule(n: usize, shift: f64) -> (Vec<f64>, Vec<f64>) {
    let mut sig: Vec<f64> = (0..n)
        .map(|i| {
            let s = 1.0 - i as f64 / n as f64;
            shift * s / (1.0 + (shift - 1.0) * s)
        })
        .collect();
    let times = sig.iter().map(|s| s * T_SCALE).collect();
    sig.push(0.0);
    (times, sig)
}

/// A batch of Gaussian mixtures with a shared isotropic std per item, as the NOCS head outputs it
/// (CONVENTIONS §6): for item `b`, component `k`, channel `c`.
#[derive(Clone, Debug, PartialEq)]
pub struct GmOutput {
    /// Items B (pairs).
    pub batch: usize,
    /// Mixture components Kc.
    pub components: usize,
    /// Channels C (6 for a pair's NOCS).
    pub channels: usize,
    /// Means `[B, Kc, C]` row-major (index `(b·Kc + k)·C + c`).
    pub means: Vec<f32>,
    /// Log-weights `[B, Kc]`, log-softmaxed over k.
    pub logw: Vec<f32>,
    /// Log-std `[B]`, shared by all components and channels of an item.
    pub logstd: Vec<f32>,
}

impl GmOutput {
    /// Parses the NOCS head's raw output `[B, Kc·C + Kc]` (means at `k·C + c`, then Kc logits)
    /// and its log-std `[B]`; the logits are log-softmaxed (in f64, 8 rows side by side,
    /// in parallel over fixed blocks of rows).
    pub fn from_raw(
        raw: &[f32],
        logstd: &[f32],
        batch: usize,
        components: usize,
        channels: usize,
    ) -> Result<Self> {
        let width = components * channels + components;
        if components == 0 || channels == 0 || raw.len() != batch * width || logstd.len() != batch
        {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "GM head output: raw has {} values and logstd {}, expected {}×{} and {} \
                     ({} components ≥ 1 of {} channels ≥ 1)",
                    raw.len(),
                    logstd.len(),
                    batch,
                    width,
                    batch,
                    components,
                    channels
                ),
            });
        }
        let kc = components * channels;
        let mut means = vec![0f32; batch * kc];
        let mut logw = vec![0f32; batch * components];
        let per = ITEMS_PER_TASK;
        raw.par_chunks(per * width)
            .zip(means.par_chunks_mut(per * kc))
            .zip(logw.par_chunks_mut(per * components))
            .with_min_len(MIN_TASKS_PER_JOB)
            .for_each_init(
                || vec![[0.0; LANES]; components],
                |buf, ((raw, means), logw)| {
                    parse_rows_mv(best_isa(), raw, means, logw, buf);
                },
            );
        Ok(GmOutput {
            batch,
            components,
            channels,
            means,
            logw,
            logstd: logstd.to_vec(),
        })
    }

    fn check(&self, batch: usize, channels: usize) -> Result<()> {
        let k = self.components;
        if self.batch != batch
            || self.channels != channels
            || k == 0
            || self.means.len() != batch * k * channels
            || self.logw.len() != batch * k
            || self.logstd.len() != batch
        {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "GM head returned batch {} × {} components × {} channels with {} means, {} \
                     log-weights, {} log-stds; the sampler needs batch {} × {} channels",
                    self.batch,
                    k,
                    self.channels,
                    self.means.len(),
                    self.logw.len(),
                    self.logstd.len(),
                    batch,
                    channels
                ),
            });
        }
        Ok(())
    }
}

/// A network that predicts the velocity GM (`u = ε − x0`) of every item at once.
pub trait GmHead {
    /// `x_t`: `[B, C]` row-major noisy NOCS; `t`: network time `1000 σ` (shared by the batch).
    /// Returns the u-GM of every item (B and C as given).
    fn eval(&self, x_t: &[f32], t: f64) -> Result<GmOutput>;
}

impl<F> GmHead for F
where
    F: Fn(&[f32], f64) -> Result<GmOutput>,
{
    fn eval(&self, x_t: &[f32], t: f64) -> Result<GmOutput> {
        self(x_t, t)
    }
}

/// The sampler's states, recorded for conformance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// `σ_0 … σ_n` (n = num_steps · num_substeps).
    pub sigmas: Vec<f64>,
    /// Network time of each step (`1000 σ_{i·num_substeps}`).
    pub net_times: Vec<f64>,
    /// `x_j` at every σ_j, `[n + 1][B·C]` (x_0 = the initial noise, x_n = the result).
    pub states: Vec<Vec<f32>>,
}

/// Result of [`sample`].
#[derive(Clone, Debug, PartialEq)]
pub struct SampleOutput {
    /// Final `x` at σ = 0, `[B, C]` row-major: for a pair, its NOCS `[x̂_i1 ⊕ x̂_i2]`.
    pub x: Vec<f32>,
    /// All intermediate states, when asked for.
    pub trajectory: Option<Trajectory>,
}

/// Standard normals for the initial noise (CONVENTIONS §7, §9), documented exactly so that a replay can
/// reproduce them: Box–Muller on pairs of `u32` draws `(a, b)` from the generator, in `f64`:
/// `u1 = (a + 1) / 2³²` ∈ (0, 1], `u2 = b / 2³²` ∈ [0, 1), `ρ = √(−2 ln u1)`,
/// then the two normals `ρ cos(2π u2)`, `ρ sin(2π u2)` (in that order), rounded to `f32`.
/// An odd `n` drops the last sine.
pub fn standard_normals<R: Rng + ?Sized>(rng: &mut R, n: usize) -> Vec<f32> {
    const INV_2_32: f64 = 1.0 / 4_294_967_296.0;
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let a = rng.next_u32();
        let b = rng.next_u32();
        let u1 = (f64::from(a) + 1.0) * INV_2_32;
        let u2 = f64::from(b) * INV_2_32;
        let rho = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        out.push((rho * c) as f32);
        out.push((rho * s) as f32);
    }
    out.truncate(n);
    out
}

/// Items the mixture kernels process side by side: one AVX-512 register of `f64` (two AVX2
/// registers). The kernels hold a group of items structure-of-arrays (`[value][lane]`), so every
/// loop body is the same branch-free operation on `LANES` independent items.
const LANES: usize = 8;

/// One `f64` per lane.
type Lanes = [f64; LANES];

/// Items per rayon task of the mixture update and of [`GmOutput::from_raw`] (an item is a
/// fraction of a microsecond of work). The split is fixed, so the result does not depend on the
/// thread count.
const ITEMS_PER_TASK: usize = 64;
const _: () = assert!(ITEMS_PER_TASK.is_multiple_of(LANES));
/// Tasks a rayon job runs at least (each job allocates its scratch once; the split does not
/// change the result).
const MIN_TASKS_PER_JOB: usize = 4;

/// Order-2 scalars of one step: `(h, previous (t, h), ca)`.
type Order2Step = (f64, Option<(f64, f64)>, f64);

/// Scalars shared by all items for one step.
struct StepCtx<'a> {
    /// `σ_j0 … σ_(j0 + num_substeps)`: this step's substep boundaries.
    sigmas: &'a [f64],
    t: f64,
    /// Order 2: this step's `h`, the previous step's `(t, h)` and `ca`.
    order2: Option<Order2Step>,
}

/// The x0-GMs of a lane group: means `[K·C]` (index `k·C + c`), log-weights `[K]`, log-std.
#[derive(Clone, Debug)]
struct LaneGm {
    means: Vec<Lanes>,
    logw: Vec<Lanes>,
    logstd: Lanes,
}

impl LaneGm {
    fn new(k: usize, c: usize) -> Self {
        LaneGm {
            means: vec![[0.0; LANES]; k * c],
            logw: vec![[0.0; LANES]; k],
            logstd: [0.0; LANES],
        }
    }
}

/// Order 2: a lane group's previous (uncorrected) x0-GM and the `x` it was predicted at.
struct PrevGroup {
    gm: LaneGm,
    x: Vec<Lanes>,
}

/// One worker's buffers for [`step_block`]: the group's x0-GM and its order-2 correction,
/// weights `[K]`, `x_b`, `x`, `x0`, `ν` and the order-2 means `[C]`, and the non-finite fallback's
/// `[LANES·K]`.
struct Scratch {
    gm: LaneGm,
    corr: LaneGm,
    w: Vec<Lanes>,
    xb: Vec<Lanes>,
    x: Vec<Lanes>,
    x0: Vec<Lanes>,
    nu: Vec<Lanes>,
    mean: Vec<Lanes>,
    mean_prev: Vec<Lanes>,
    col: Vec<f64>,
}

impl Scratch {
    /// The order-2 buffers only with `order2`.
    fn new(k: usize, c: usize, order2: bool) -> Self {
        let v = |n| vec![[0.0; LANES]; n];
        Scratch {
            gm: LaneGm::new(k, c),
            corr: LaneGm::new(if order2 { k } else { 0 }, c),
            w: v(k),
            xb: v(c),
            x: v(c),
            x0: v(c),
            nu: v(c),
            mean: v(c),
            mean_prev: v(c),
            col: vec![0.0; LANES * k],
        }
    }
}

/// The u-GM rows of a block of items, as the head returned them.
struct GmRows<'a> {
    means: &'a [f32],
    logw: &'a [f32],
    logstd: &'a [f32],
}

/// Runs the GM-ODE (CONVENTIONS §7) from `x_init` (`[B, C]` row-major, B = `x_init.len() / channels`).
/// `record` keeps every intermediate state in [`SampleOutput::trajectory`].
pub fn sample<H: GmHead + ?Sized>(
    head: &H,
    x_init: &[f32],
    channels: usize,
    cfg: &SamplerConfig,
    record: bool,
) -> Result<SampleOutput> {
    cfg.validate()?;
    if channels == 0 || !x_init.len().is_multiple_of(channels) {
        return Err(Error::ShapeMismatch {
            message: format!(
                "sampler: initial noise has {} values, not a multiple of {} channels",
                x_init.len(),
                channels
            ),
        });
    }
    if let Some(i) = x_init.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            what: "sampler initial noise".into(),
            index: i,
        });
    }
    let batch = x_init.len() / channels;
    let n = cfg.total_substeps();
    let (times, sigmas) = flow_schedule(n, cfg.shift);
    let mut xs: Vec<f64> = x_init.iter().map(|&v| f64::from(v)).collect();
    let mut prev: Vec<Option<PrevGroup>> = (0..batch.div_ceil(LANES)).map(|_| None).collect();
    let mut xf = x_init.to_vec();
    let mut trajectory = record.then(|| Trajectory {
        sigmas: sigmas.clone(),
        net_times: Vec::with_capacity(cfg.num_steps),
        states: vec![xf.clone()],
    });
    let sc = cfg.num_substeps * channels;
    // x after each substep, per item: [B, num_substeps, C].
    let mut subs = vec![0f64; batch * sc];
    let mut prev_th: Option<(f64, f64)> = None;
    for i in 0..cfg.num_steps {
        let j0 = i * cfg.num_substeps;
        let t = times[j0];
        let gm_u = head.eval(&xf, t)?;
        gm_u.check(batch, channels)?;
        let order2 = (cfg.order == 2).then(|| {
            let h = if i + 1 < cfg.num_steps {
                t - times[(i + 1) * cfg.num_substeps]
            } else {
                t
            };
            (h, prev_th, cfg.order2_ca)
        });
        let ctx = StepCtx {
            sigmas: &sigmas[j0..=j0 + cfg.num_substeps],
            t,
            order2,
        };
        let k = gm_u.components;
        let per = ITEMS_PER_TASK;
        xs.par_chunks_mut(per * channels)
            .zip(subs.par_chunks_mut(per * sc))
            .zip(prev.par_chunks_mut(per / LANES))
            .with_min_len(MIN_TASKS_PER_JOB)
            .enumerate()
            .for_each_init(
                || Scratch::new(k, channels, order2.is_some()),
                |scr, (blk, ((xb, rec), pv))| {
                    let b0 = blk * per;
                    let b1 = b0 + xb.len() / channels;
                    let rows = GmRows {
                        means: &gm_u.means[b0 * k * channels..b1 * k * channels],
                        logw: &gm_u.logw[b0 * k..b1 * k],
                        logstd: &gm_u.logstd[b0..b1],
                    };
                    step_block(&rows, xb, pv, &ctx, rec, scr);
                },
            );
        if let Some((h, _, _)) = order2 {
            prev_th = Some((t, h));
        }
        for (f, &v) in xf.iter_mut().zip(&xs) {
            *f = v as f32;
        }
        if let Some(tr) = trajectory.as_mut() {
            tr.net_times.push(t);
            for s in 0..cfg.num_substeps {
                let state = (0..batch)
                    .flat_map(|b| {
                        subs[b * sc + s * channels..b * sc + (s + 1) * channels]
                            .iter()
                            .map(|&v| v as f32)
                    })
                    .collect();
                tr.states.push(state);
            }
        }
    }
    Ok(SampleOutput { x: xf, trajectory })
}

/// Runs [`step_block_body`] compiled for the best instruction set (the loops over the lanes
/// vectorize; every build runs the same IEEE operations, so the result is the same).
fn step_block(
    gm_u: &GmRows,
    xs: &mut [f64],
    prev: &mut [Option<PrevGroup>],
    ctx: &StepCtx,
    rec: &mut [f64],
    scr: &mut Scratch,
) {
    step_block_mv(best_isa(), gm_u, xs, prev, ctx, rec, scr);
}

crate::model::kernels::simd::multiversion!(
    fn step_block_mv(
        gm_u: &GmRows,
        xs: &mut [f64],
        prev: &mut [Option<PrevGroup>],
        ctx: &StepCtx,
        rec: &mut [f64],
        scr: &mut Scratch,
    ) => step_block_body
);

/// One network step for a block of items (`xs` `[b, C]`, `prev` one entry per group of
/// [`LANES`] items): u → x0, the optional order-2 correction, then the substeps. `rec` receives
/// `x` after each substep (`[b, num_substeps, C]`). The lanes past the block's last item repeat
/// that item; their results are dropped.
#[inline(always)]
fn step_block_body(
    gm_u: &GmRows,
    xs: &mut [f64],
    prev: &mut [Option<PrevGroup>],
    ctx: &StepCtx,
    rec: &mut [f64],
    scr: &mut Scratch,
) {
    let c = scr.xb.len();
    let k = scr.w.len();
    let nb = xs.len() / c;
    let subs = ctx.sigmas.len() - 1;
    let sb = ctx.sigmas[0];
    let ls_shift = sb.max(EPS).ln();
    for (g, pv) in prev.iter_mut().enumerate() {
        let i0 = g * LANES;
        let n = (nb - i0).min(LANES);
        let item = |l: usize| i0 + l.min(n - 1);
        for l in 0..LANES {
            let b = item(l);
            for (d, &v) in scr.xb.iter_mut().zip(&xs[b * c..(b + 1) * c]) {
                d[l] = v;
            }
            scr.gm.logstd[l] = f64::from(gm_u.logstd[b]);
        }
        let rows = |l: usize, w: usize| &gm_u.logw[item(l) * w..(item(l) + 1) * w];
        to_lanes(std::array::from_fn(|l| rows(l, k)), &mut scr.gm.logw);
        let rows = |l: usize| &gm_u.means[item(l) * k * c..(item(l) + 1) * k * c];
        to_lanes(std::array::from_fn(rows), &mut scr.gm.means);
        // u → x0 (CONVENTIONS §6): μ_x0 = x_t − σ μ_u, logstd_x0 = logstd_u + ln max(σ, 1e-6).
        let xb = scr.xb.as_flattened();
        for m in scr.gm.means.as_flattened_mut().chunks_exact_mut(c * LANES) {
            for (m, xb) in m.iter_mut().zip(xb) {
                *m = xb - sb * *m;
            }
        }
        for v in scr.gm.logstd.iter_mut() {
            *v += ls_shift;
        }
        if let Some((h, prev_th, ca)) = ctx.order2 {
            let corrected = match (pv.as_ref(), prev_th) {
                (Some(p), Some((prev_t, prev_h))) => {
                    let Scratch {
                        gm,
                        corr,
                        w,
                        xb,
                        nu,
                        mean,
                        mean_prev,
                        col,
                        ..
                    } = &mut *scr;
                    let times = (ctx.t, prev_t, h, prev_h, ca);
                    second_order_lanes(gm, p, xb, times, (corr, w, nu, mean, mean_prev, col));
                    true
                }
                _ => false,
            };
            match pv {
                Some(p) => {
                    p.gm.means.copy_from_slice(&scr.gm.means);
                    p.gm.logw.copy_from_slice(&scr.gm.logw);
                    p.gm.logstd = scr.gm.logstd;
                    p.x.copy_from_slice(&scr.xb);
                }
                None => {
                    *pv = Some(PrevGroup {
                        gm: scr.gm.clone(),
                        x: scr.xb.clone(),
                    })
                }
            }
            if corrected {
                std::mem::swap(&mut scr.gm, &mut scr.corr);
            }
        }
        scr.x.copy_from_slice(&scr.xb);
        for s in 0..subs {
            let (sig, sig_to) = (ctx.sigmas[s], ctx.sigmas[s + 1]);
            if s == 0 {
                mean_lanes(&scr.gm, (&mut scr.w, &mut scr.col), &mut scr.x0);
            } else {
                posterior_lanes(
                    &scr.gm,
                    &scr.x,
                    &scr.xb,
                    (sig, sb),
                    (&mut scr.w, &mut scr.nu, &mut scr.col),
                    &mut scr.x0,
                );
            }
            let x0 = scr.x0.as_flattened();
            for (x, x0) in scr.x.as_flattened_mut().iter_mut().zip(x0) {
                *x += (*x - x0) / sig * (sig_to - sig);
            }
            for l in 0..n {
                let o = ((i0 + l) * subs + s) * c;
                for (r, x) in rec[o..o + c].iter_mut().zip(&scr.x) {
                    *r = x[l];
                }
            }
        }
        for l in 0..n {
            let o = (i0 + l) * c;
            for (d, x) in xs[o..o + c].iter_mut().zip(&scr.x) {
                *d = x[l];
            }
        }
    }
}

crate::model::kernels::simd::multiversion!(
    fn parse_rows_mv(raw: &[f32], means: &mut [f32], logw: &mut [f32], buf: &mut [Lanes]) =>
        parse_rows_body
);

/// [`GmOutput::from_raw`] for a block of rows: copies the means and log-softmaxes the logits,
/// [`LANES`] rows at a time (`buf` `[K]`), bitwise [`log_softmax_in_place`] of each row.
#[inline(always)]
fn parse_rows_body(raw: &[f32], means: &mut [f32], logw: &mut [f32], buf: &mut [Lanes]) {
    let k = buf.len();
    let rows = logw.len() / k;
    let kc = means.len() / rows;
    let width = kc + k;
    for (row, m) in raw.chunks_exact(width).zip(means.chunks_exact_mut(kc)) {
        m.copy_from_slice(&row[..kc]);
    }
    for i0 in (0..rows).step_by(LANES) {
        let n = (rows - i0).min(LANES);
        let item = |l: usize| i0 + l.min(n - 1);
        to_lanes(
            std::array::from_fn(|l| &raw[item(l) * width + kc..(item(l) + 1) * width]),
            buf,
        );
        let lse = log_sum_exp_lanes(buf);
        for l in 0..n {
            for (o, v) in logw[(i0 + l) * k..(i0 + l + 1) * k].iter_mut().zip(buf.iter()) {
                *o = (v[l] - lse[l]) as f32;
            }
        }
    }
}

/// `out[j][l] = rows[l][j]` in f64 (every row as long as `out`): blocks of [`LANES`] × [`LANES`]
/// values are read as rows and written as lanes (a register transpose), the rest one by one.
#[inline(always)]
fn to_lanes(rows: [&[f32]; LANES], out: &mut [Lanes]) {
    let n = out.len();
    // Plain loops over fixed-size arrays, not `std::array::from_fn`: that call was not inlined,
    // so its copy ran as baseline x86-64 code outside the caller's instruction-set instantiation
    // (11.6 % of a `perf` profile of `benches/sampler.rs` `mixture_order1`); with loops the whole
    // transpose inlines (mixture_order1 7.0 -> 5.7-6.0 ms on the Zen 5, 2 threads).
    let rows = rows.map(|r| &r[..n]);
    let full = n - n % LANES;
    for (j0, o) in (0..full).step_by(LANES).zip(out.chunks_exact_mut(LANES)) {
        let mut t = [[0f64; LANES]; LANES];
        for (tl, r) in t.iter_mut().zip(rows) {
            for (d, &v) in tl.iter_mut().zip(&r[j0..j0 + LANES]) {
                *d = f64::from(v);
            }
        }
        for (i, o) in o.iter_mut().enumerate() {
            for (d, tl) in o.iter_mut().zip(&t) {
                *d = tl[i];
            }
        }
    }
    for (j, o) in out.iter_mut().enumerate().skip(full) {
        for (d, r) in o.iter_mut().zip(rows) {
            *d = f64::from(r[j]);
        }
    }
}

/// Branch-free `e^x` in f64, within 2 ulp of the exact value on `[-708, 709]`; `0` below, clamped
/// above, NaN in gives NaN out. Plain multiplies and adds (no `mul_add`), so every instruction
/// set computes it bitwise the same; loops that call it vectorize.
#[inline(always)]
fn exp_f64(x: f64) -> f64 {
    const HI: f64 = 709.0;
    const LO: f64 = -708.0;
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52: adding it rounds to an integer
    const LN2_HI: f64 = 6.931_471_803_691_238e-1; // fdlibm's split of ln 2 (HI's low bits zero)
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1/k! for k = 13 … 2 (Taylor polynomial; remainder < 5e-18 on |r| ≤ ln2/2).
    const C: [f64; 12] = [
        1.605_904_383_682_161_3e-10,
        2.087_675_698_786_81e-9,
        2.505_210_838_544_172e-8,
        2.755_731_922_398_589e-7,
        2.755_731_922_398_589_3e-6,
        2.480_158_730_158_73e-5,
        1.984_126_984_126_984e-4,
        1.388_888_888_888_889e-3,
        8.333_333_333_333_333e-3,
        4.166_666_666_666_666_4e-2,
        0.166_666_666_666_666_66,
        0.5,
    ];
    let xc = if x > HI { HI } else { x };
    let xc = if xc < LO { LO } else { xc };
    let t = xc * std::f64::consts::LOG2_E + MAGIC;
    let n = t - MAGIC;
    let r = (xc - n * LN2_HI) - n * LN2_LO;
    let mut p = C[0];
    for &ck in &C[1..] {
        p = p * r + ck;
    }
    p = p * r + 1.0;
    p = p * r + 1.0;
    let scale = f64::from_bits(
        t.to_bits()
            .wrapping_sub(MAGIC.to_bits())
            .wrapping_add(1023)
            .wrapping_shl(52),
    );
    let y = p * scale;
    if x < LO { 0.0 } else { y }
}

/// Log-softmax in place. A non-finite maximum (all −∞, a +∞ or NaN logit) leaves `v` as is; the
/// caller's result becomes non-finite.
fn log_softmax_in_place(v: &mut [f64]) {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY || !m.is_finite() {
        return;
    }
    let lse = m + v.iter().map(|x| exp_f64(x - m)).sum::<f64>().ln();
    for x in v.iter_mut() {
        *x -= lse;
    }
}

/// `softmax(logits)` in place.
fn softmax_in_place(v: &mut [f64]) {
    log_softmax_in_place(v);
    for x in v.iter_mut() {
        *x = x.exp();
    }
}

/// Lane-wise maximum over `v` (`NEG_INFINITY` for an empty or all-NaN lane).
#[inline(always)]
fn max_lanes(v: &[Lanes]) -> Lanes {
    let mut m = [f64::NEG_INFINITY; LANES];
    for v in v {
        for l in 0..LANES {
            m[l] = if v[l] > m[l] { v[l] } else { m[l] };
        }
    }
    m
}

/// Unnormalized softmax in place, lane-wise: `w_k ← e^(w_k − max_k w_k)`; returns `(Σ_k w_k,
/// mass)`, so that `w_k / Σ` is `softmax(w)_k` and `mass = Σ_k softmax(w)_k` (1). A lane whose
/// maximum is not finite (all −∞, or a +∞) gets [`softmax_in_place`]'s weights, a sum of 1 and
/// their own mass (0 for all −∞; `col` `[LANES·K]` is their scratch); a NaN makes the lane NaN.
#[inline(always)]
fn softmax_lanes(w: &mut [Lanes], col: &mut [f64]) -> (Lanes, Lanes) {
    let m = max_lanes(w);
    let bad = m.iter().any(|v| !v.is_finite());
    if bad {
        save_lanes(w, &m, col);
    }
    let mut sum = [0.0; LANES];
    for v in w.iter_mut() {
        for l in 0..LANES {
            v[l] = exp_f64(v[l] - m[l]);
            sum[l] += v[l];
        }
    }
    let mut mass = [1.0; LANES];
    if bad {
        softmax_fallback(w, &m, col, (&mut sum, &mut mass));
    }
    (sum, mass)
}

/// Copies the logits of the lanes with a non-finite maximum to `col[l·K..]` (rare: only a
/// non-finite network output gets here).
#[cold]
fn save_lanes(w: &[Lanes], m: &Lanes, col: &mut [f64]) {
    let k = w.len();
    for l in (0..LANES).filter(|&l| !m[l].is_finite()) {
        for (d, v) in col[l * k..(l + 1) * k].iter_mut().zip(w) {
            *d = v[l];
        }
    }
}

/// [`softmax_lanes`] for the lanes [`save_lanes`] kept: [`softmax_in_place`] of their logits.
#[cold]
fn softmax_fallback(
    w: &mut [Lanes],
    m: &Lanes,
    col: &mut [f64],
    (sum, mass): (&mut Lanes, &mut Lanes),
) {
    let k = w.len();
    for l in (0..LANES).filter(|&l| !m[l].is_finite()) {
        let c = &mut col[l * k..(l + 1) * k];
        softmax_in_place(c);
        for (v, &d) in w.iter_mut().zip(c.iter()) {
            v[l] = d;
        }
        sum[l] = 1.0;
        mass[l] = c.iter().sum();
    }
}

/// Log-softmax in place, lane-wise ([`log_softmax_in_place`] of every lane, bitwise). A lane
/// with a non-finite maximum is left as is.
#[inline(always)]
fn log_softmax_lanes(v: &mut [Lanes]) {
    let lse = log_sum_exp_lanes(v);
    for v in v.iter_mut() {
        for l in 0..LANES {
            v[l] -= lse[l];
        }
    }
}

/// The log-sum-exp over k of every lane, as [`log_softmax_in_place`] subtracts it (the same
/// maximum, exponentials, sum order and `ln`); 0 for a lane with a non-finite maximum.
#[inline(always)]
fn log_sum_exp_lanes(v: &[Lanes]) -> Lanes {
    let m = max_lanes(v);
    let mut sum = [0.0; LANES];
    for v in v.iter() {
        for l in 0..LANES {
            sum[l] += exp_f64(v[l] - m[l]);
        }
    }
    let mut lse = [0.0; LANES];
    for l in 0..LANES {
        // Not finite: subtract 0 (and keep the lane as is).
        lse[l] = if m[l].is_finite() {
            m[l] + sum[l].ln()
        } else {
            0.0
        };
    }
    lse
}

/// Mixture means `Σ_k softmax(logw)_k μ_k` of a lane group, with `(w [K], col)` as scratch.
#[inline(always)]
fn mean_lanes(gm: &LaneGm, (w, col): (&mut [Lanes], &mut [f64]), out: &mut [Lanes]) {
    w.copy_from_slice(&gm.logw);
    let (sum, _) = softmax_lanes(w, col);
    weighted_sum(w, &gm.means, out, |_, acc| {
        std::array::from_fn(|l| acc[l] / sum[l])
    });
}

/// `out_c = fin(c, Σ_k w_k μ_kc)` lane-wise (`means` `[K·C]`, the sum in order of k).
///
/// Loop shapes (here and in the other lane kernels): a loop over `c` whose body is a lane-wise
/// operation and nothing else would be vectorized across `c` with gathers, so lane-wise
/// elementwise work runs on the flattened `[C·LANES]` rows, and each sum over k keeps its
/// accumulator in registers inside the loop over `c`.
#[inline(always)]
fn weighted_sum(
    w: &[Lanes],
    means: &[Lanes],
    out: &mut [Lanes],
    fin: impl Fn(usize, &Lanes) -> Lanes,
) {
    let c = out.len();
    for (ci, o) in out.iter_mut().enumerate() {
        let mut acc = [0.0; LANES];
        for (wk, mu) in w.iter().zip(means[ci..].iter().step_by(c)) {
            for l in 0..LANES {
                acc[l] += wk[l] * mu[l];
            }
        }
        *o = fin(ci, &acc);
    }
}

/// GM posterior mean (CONVENTIONS §7 `post_mean`), lane-wise: `E[x0 | x]` at σ from the x0-GM
/// `gm` predicted at `(x_src, σ_src)` (LakonLab `gmflow_posterior_mean`), with
/// `(w [K], ν [C], col)` as scratch. With `w` the posterior weights and `d = max(var·ζ + 1, 1e-6)`,
/// `Σ_k w_k (var ν + μ_k) / d` is computed as `(var ν Σ_k w_k + Σ_k w_k μ_k) / d`, with
/// `Σ_k w_k = 1` taken as exact (`mass` of [`softmax_lanes`]).
#[inline(always)]
fn posterior_lanes(
    gm: &LaneGm,
    x: &[Lanes],
    x_src: &[Lanes],
    (sigma, sigma_src): (f64, f64),
    (w, nu, col): (&mut [Lanes], &mut [Lanes], &mut [f64]),
    out: &mut [Lanes],
) {
    let c = x.len();
    let s = sigma.max(EPS);
    let sb = sigma_src.max(EPS);
    let (r, rb) = ((1.0 - s) / s, (1.0 - sb) / sb);
    let zeta = r * r - rb * rb;
    let xs = x_src.as_flattened();
    for ((n, xt), xs) in nu.as_flattened_mut().iter_mut().zip(x.as_flattened()).zip(xs) {
        *n = r * xt / s - rb * xs / sb;
    }
    let mut var = [0.0; LANES];
    let mut inv = [0.0; LANES];
    for l in 0..LANES {
        var[l] = (2.0 * gm.logstd[l]).exp();
        inv[l] = 1.0 / (var[l] * zeta + 1.0).max(EPS);
    }
    for ((wk, lw), m) in w.iter_mut().zip(&gm.logw).zip(gm.means.chunks_exact(c)) {
        let mut d = [0.0; LANES];
        for (mu, nu) in m.iter().zip(nu.iter()) {
            for l in 0..LANES {
                d[l] += mu[l] * (nu[l] - 0.5 * zeta * mu[l]);
            }
        }
        for l in 0..LANES {
            wk[l] = lw[l] + d[l] * inv[l];
        }
    }
    let (sum, mass) = softmax_lanes(w, col);
    let nu = &*nu;
    weighted_sum(w, &gm.means, out, |ci, acc| {
        std::array::from_fn(|l| (var[l] * nu[ci][l] * mass[l] + acc[l] / sum[l]) * inv[l])
    });
}

/// Order-2 scalars for [`second_order_lanes`]: `(t, prev_t, h, prev_h, ca)` (network times).
type Order2Times = (f64, f64, f64, f64, f64);

/// The order-2 buffers: the corrected GM (output), `w [K]`, then `[C]` buffers for the bias, the
/// mixture mean and the previous GM's posterior mean, and the fallback scratch.
type Order2Scratch<'a> = (
    &'a mut LaneGm,
    &'a mut [Lanes],
    &'a mut [Lanes],
    &'a mut [Lanes],
    &'a mut [Lanes],
    &'a mut [f64],
);

/// GMFlow `gm_2nd_order` without guidance, lane-wise: corrects the x0-GM `gm` predicted at
/// `x_t` with the previous step's `prev` into `out`: `gm_to_iso_gaussian`, the bias against the
/// previous GM's posterior mean at `x_t`, `iso_gaussian_div`, then `gm_mul_iso_gaussian`.
#[inline(always)]
fn second_order_lanes(
    gm: &LaneGm,
    prev: &PrevGroup,
    x_t: &[Lanes],
    (t, prev_t, h, prev_h, ca): Order2Times,
    (out, w, bias, mean, mean_prev, col): Order2Scratch,
) {
    let c = x_t.len();
    let cf = c as f64;
    // gm_to_iso_gaussian: mixture mean and `Σ_k w_k mean_c (μ_kc − m_c)² + exp(2 logstd)`.
    w.copy_from_slice(&gm.logw);
    let (sum, _) = softmax_lanes(w, col);
    weighted_sum(w, &gm.means, mean, |_, acc| {
        std::array::from_fn(|l| acc[l] / sum[l])
    });
    let mut var = [0.0; LANES];
    for (wk, m) in w.iter().zip(gm.means.chunks_exact(c)) {
        let mut d = [0.0; LANES];
        for (mu, mc) in m.iter().zip(mean.iter()) {
            for l in 0..LANES {
                d[l] += (mu[l] - mc[l]) * (mu[l] - mc[l]);
            }
        }
        for l in 0..LANES {
            var[l] += wk[l] / sum[l] * d[l] / cf;
        }
    }
    for (v, ls) in var.iter_mut().zip(&gm.logstd) {
        *v += (2.0 * ls).exp();
    }
    posterior_lanes(
        &prev.gm,
        x_t,
        &prev.x,
        (t / T_SCALE, prev_t / T_SCALE),
        (w, bias, col),
        mean_prev,
    );
    let kh = 0.5 * h / prev_h;
    let prev_h_norm = prev_h / T_SCALE;
    let mut fac = [0.0; LANES];
    for l in 0..LANES {
        let err_power = var[l] * ca;
        fac[l] = (1.0 - err_power / (prev_h_norm * prev_h_norm))
            .max(0.0)
            .sqrt()
            * kh;
    }
    let mut bias_power = [0.0; LANES];
    for ((b, m), mp) in bias.iter_mut().zip(mean.iter()).zip(mean_prev.iter()) {
        for l in 0..LANES {
            b[l] = (m[l] - mp[l]) * fac[l];
            bias_power[l] += b[l] * b[l];
        }
    }
    let mut new_var = [0.0; LANES];
    let mut nf = [0.0; LANES];
    let mut r_var = [0.0; LANES];
    for l in 0..LANES {
        bias_power[l] /= cf;
        new_var[l] = var[l] * (1.0 - bias_power[l] / var[l].max(1e-6)).max(1e-6);
        nf[l] = (var[l] - new_var[l]).max(EPS);
        r_var[l] = var[l] * new_var[l] / nf[l];
    }
    // iso_gaussian_div(new, old): the Gaussian that multiplied onto `old` gives `new`; its mean
    // goes to `mean_prev`.
    for ((b, m), g) in bias.iter().zip(mean.iter()).zip(mean_prev.iter_mut()) {
        for l in 0..LANES {
            let scale = (var[l] / bias_power[l].max(1e-6)).min(1.0).sqrt();
            let new_mean = m[l] + b[l] * scale;
            g[l] = (var[l] * new_mean - new_var[l] * m[l]) / nf[l];
        }
    }
    // gm_mul_iso_gaussian(gm, g, 1, 1): the renormalized product of the GM and the Gaussian.
    let mut gm_var = [0.0; LANES];
    let mut nf2 = [0.0; LANES];
    for l in 0..LANES {
        gm_var[l] = (2.0 * gm.logstd[l]).exp();
        nf2[l] = (r_var[l] + gm_var[l]).max(EPS);
    }
    for (((lo, lw), om), m) in out
        .logw
        .iter_mut()
        .zip(&gm.logw)
        .zip(out.means.chunks_exact_mut(c))
        .zip(gm.means.chunks_exact(c))
    {
        let mut d2 = [0.0; LANES];
        for ((o, mu), g) in om.iter_mut().zip(m).zip(mean_prev.iter()) {
            for l in 0..LANES {
                o[l] = (r_var[l] * mu[l] + gm_var[l] * g[l]) / nf2[l];
                d2[l] += (mu[l] - g[l]) * (mu[l] - g[l]);
            }
        }
        for l in 0..LANES {
            lo[l] = lw[l] - 0.5 / nf2[l] * d2[l];
        }
    }
    log_softmax_lanes(&mut out.logw);
    for l in 0..LANES {
        out.logstd[l] = gm.logstd[l] + 0.5 * r_var[l].ln() - 0.5 * nf2[l].ln();
    }
}

#[cfg(test)]
mod tests {
    //! Oracle checks of the formulas of `docs/SAMPLER.md` (the three of its "Checks" section)
    //! and the golden replay of
    //! `conformance/sampler_golden.json` (written by `conformance/sampler_golden.py`).
    use super::*;
    use crate::rng::seeded;

    /// One item's x0-GM (the oracle's and the golden file's form).
    #[derive(Clone, Debug)]
    struct Gm {
        means: Vec<f64>,
        logw: Vec<f64>,
        logstd: f64,
    }

    /// The item in every lane.
    fn lanes_of(v: &[f64]) -> Vec<Lanes> {
        v.iter().map(|&v| [v; LANES]).collect()
    }

    fn lane_gm(gm: &Gm) -> LaneGm {
        LaneGm {
            means: lanes_of(&gm.means),
            logw: lanes_of(&gm.logw),
            logstd: [gm.logstd; LANES],
        }
    }

    /// Lane `l` of every value, checking that all lanes agree bitwise (they hold the same item).
    fn one_lane(v: &[Lanes]) -> Vec<f64> {
        v.iter()
            .map(|l| {
                assert!(l.iter().all(|x| x.to_bits() == l[0].to_bits()), "{l:?}");
                l[0]
            })
            .collect()
    }

    /// Mixture mean `Σ_k softmax(logw)_k μ_k` ([`mean_lanes`]).
    fn gm_mean(gm: &Gm, out: &mut [f64]) {
        let k = gm.logw.len();
        let (mut w, mut col) = (vec![[0.0; LANES]; k], vec![0.0; LANES * k]);
        let mut o = vec![[0.0; LANES]; out.len()];
        mean_lanes(&lane_gm(gm), (&mut w, &mut col), &mut o);
        out.copy_from_slice(&one_lane(&o));
    }

    /// [`posterior_lanes`] of one item.
    fn posterior_mean(
        gm: &Gm,
        x: &[f64],
        x_src: &[f64],
        sigma: f64,
        sigma_src: f64,
        out: &mut [f64],
    ) {
        let k = gm.logw.len();
        let (mut w, mut col) = (vec![[0.0; LANES]; k], vec![0.0; LANES * k]);
        let (mut nu, mut o) = (vec![[0.0; LANES]; x.len()], vec![[0.0; LANES]; x.len()]);
        posterior_lanes(
            &lane_gm(gm),
            &lanes_of(x),
            &lanes_of(x_src),
            (sigma, sigma_src),
            (&mut w, &mut nu, &mut col),
            &mut o,
        );
        out.copy_from_slice(&one_lane(&o));
    }

    /// Data distribution = GM with shared isotropic std `s0`, so `p(x0 | x_t)` is exactly a GM.
    struct GmData {
        m0: Vec<Vec<f64>>,
        logpi: Vec<f64>,
        s0: f64,
    }

    impl GmData {
        fn random(k0: usize, c: usize, s0: f64, seed: u64) -> Self {
            let mut rng = seeded(seed);
            let z = standard_normals(&mut rng, k0 * c + k0);
            let m0 = z[..k0 * c]
                .chunks(c)
                .map(|r| r.iter().map(|&v| f64::from(v)).collect())
                .collect();
            let mut logpi: Vec<f64> = z[k0 * c..].iter().map(|&v| f64::from(v)).collect();
            log_softmax_in_place(&mut logpi);
            GmData { m0, logpi, s0 }
        }

        fn x0_posterior(&self, x_t: &[f64], sigma: f64) -> Gm {
            let a = 1.0 - sigma;
            let s02 = self.s0 * self.s0;
            let v = 1.0 / (1.0 / s02 + a * a / (sigma * sigma));
            let tot = a * a * s02 + sigma * sigma;
            let mut means = Vec::new();
            let mut logw = Vec::new();
            for (m, lp) in self.m0.iter().zip(&self.logpi) {
                let mut d2 = 0.0;
                for (mc, xc) in m.iter().zip(x_t) {
                    means.push(v * (mc / s02 + a * xc / (sigma * sigma)));
                    d2 += (xc - a * mc) * (xc - a * mc);
                }
                logw.push(lp - 0.5 * d2 / tot);
            }
            log_softmax_in_place(&mut logw);
            Gm {
                means,
                logw,
                logstd: 0.5 * v.ln(),
            }
        }

        /// The exact u-GM (what a perfect network outputs), rounded to f32 like a network's.
        fn net_u(&self, x_t: &[f32], t: f64) -> Result<GmOutput> {
            let c = self.m0[0].len();
            let k = self.m0.len();
            let sigma = t / T_SCALE;
            let batch = x_t.len() / c;
            let mut out = GmOutput {
                batch,
                components: k,
                channels: c,
                means: Vec::new(),
                logw: Vec::new(),
                logstd: Vec::new(),
            };
            for x in x_t.chunks(c) {
                let x: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
                let p = self.x0_posterior(&x, sigma);
                for m in p.means.chunks(c) {
                    for (xc, mc) in x.iter().zip(m) {
                        out.means.push(((xc - mc) / sigma) as f32);
                    }
                }
                out.logw.extend(p.logw.iter().map(|&l| l as f32));
                out.logstd.push((p.logstd - sigma.ln()) as f32);
            }
            Ok(out)
        }
    }

    fn euler_exact(data: &GmData, x_init: &[f64], n: usize) -> Vec<f64> {
        let (_, sig) = flow_schedule(n, 1.0);
        let mut x = x_init.to_vec();
        let mut x0 = vec![0.0; x.len()];
        for j in 0..n {
            gm_mean(&data.x0_posterior(&x, sig[j]), &mut x0);
            for (xc, x0c) in x.iter_mut().zip(&x0) {
                *xc += (*xc - x0c) / sig[j] * (sig[j + 1] - sig[j]);
            }
        }
        x
    }

    fn max_abs(a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    fn l2(a: &[f64], b: &[f32]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - f64::from(*y)).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    #[test]
    fn schedule_matches_gmflow() {
        let (t, s) = flow_schedule(32, 1.0);
        assert_eq!(t.len(), 32);
        assert_eq!(s.len(), 33);
        assert_eq!(&t[..4], &[1000.0, 968.75, 937.5, 906.25]);
        assert_eq!(&t[30..], &[62.5, 31.25]);
        assert_eq!(s[32], 0.0);
        let (_, s3) = flow_schedule(4, 3.0);
        assert!((s3[1] - 3.0 * 0.75 / (1.0 + 2.0 * 0.75)).abs() < 1e-15);
    }

    #[test]
    fn posterior_mean_is_the_exact_conditional_mean() {
        // SAMPLER.md check [1]: the reweighted x0-GM of (x_src, σ_src) at (x_t, σ_t) is E[x0 | x_t].
        let data = GmData::random(5, 6, 0.3, 1);
        let mut rng = seeded(2);
        let mut worst = 0f64;
        for _ in 0..200 {
            let u: Vec<f64> = (0..2)
                .map(|_| f64::from(rng.next_u32()) / 4_294_967_296.0)
                .collect();
            let s_src = 0.05 + 0.95 * u[0];
            let s_t = s_src * (0.3 + 0.69 * u[1]);
            let z = standard_normals(&mut rng, 12);
            let x_src: Vec<f64> = z[..6].iter().map(|&v| f64::from(v)).collect();
            let x_t: Vec<f64> = z[6..].iter().map(|&v| f64::from(v)).collect();
            let gm = data.x0_posterior(&x_src, s_src);
            let mut got = vec![0.0; 6];
            posterior_mean(&gm, &x_t, &x_src, s_t, s_src, &mut got);
            let mut exact = vec![0.0; 6];
            gm_mean(&data.x0_posterior(&x_t, s_t), &mut exact);
            worst = worst.max(max_abs(&got, &exact));
        }
        assert!(worst < 1e-9, "max |post_mean − E[x0|x_t]| = {worst:e}");
    }

    #[test]
    fn substep_zero_identity() {
        // SAMPLER.md check [2]: the posterior at the source point is the plain mixture mean.
        let data = GmData::random(5, 6, 0.3, 3);
        let x: Vec<f64> = standard_normals(&mut seeded(4), 6)
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let gm = data.x0_posterior(&x, 0.6);
        let (mut a, mut b) = (vec![0.0; 6], vec![0.0; 6]);
        gm_mean(&gm, &mut a);
        posterior_mean(&gm, &x, &x, 0.6, 0.6, &mut b);
        assert!(max_abs(&a, &b) < 1e-12);
    }

    #[test]
    fn gm_ode_order1_equals_exact_euler_and_converges() {
        // SAMPLER.md check [3]: with the exact network, GM-ODE 16×2 (order 1) is Euler-32 with the
        // exact velocity; it beats 16×1, and 32×2 gets closer still to a fine Euler reference.
        let data = GmData::random(5, 6, 0.3, 5);
        let items = 12;
        let z = standard_normals(&mut seeded(6), items * 6);
        let head = |x: &[f32], t: f64| data.net_u(x, t);
        let run = |steps, subs, order| {
            let cfg = SamplerConfig {
                num_steps: steps,
                num_substeps: subs,
                order,
                ..SamplerConfig::default()
            };
            sample(&head, &z, 6, &cfg, false).unwrap().x
        };
        let g16x2 = run(16, 2, 1);
        let g16x1 = run(16, 1, 1);
        let g32x2 = run(32, 2, 1);
        let g16x2o2 = run(16, 2, 2);
        let (mut e32, mut e16x2, mut e16x1, mut e32x2, mut e_o2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut worst_vs_euler = 0f64;
        for b in 0..items {
            let zb: Vec<f64> = z[b * 6..(b + 1) * 6]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let reference = euler_exact(&data, &zb, 4000);
            let euler32 = euler_exact(&data, &zb, 32);
            let r = b * 6..(b + 1) * 6;
            let g: Vec<f64> = g16x2[r.clone()].iter().map(|&v| f64::from(v)).collect();
            worst_vs_euler = worst_vs_euler.max(max_abs(&g, &euler32));
            e32 += l2(
                &reference,
                &euler32.iter().map(|&v| v as f32).collect::<Vec<_>>(),
            );
            e16x2 += l2(&reference, &g16x2[r.clone()]);
            e16x1 += l2(&reference, &g16x1[r.clone()]);
            e32x2 += l2(&reference, &g32x2[r.clone()]);
            e_o2 += l2(&reference, &g16x2o2[r]);
        }
        assert!(
            worst_vs_euler < 2e-4,
            "GM-ODE 16×2 vs exact Euler-32: {worst_vs_euler:e}"
        );
        assert!((e16x2 - e32).abs() < 1e-3 * items as f64);
        assert!(e16x2 < 0.7 * e16x1, "16×2 {e16x2} vs 16×1 {e16x1}");
        assert!(e32x2 < 0.7 * e16x2, "32×2 {e32x2} vs 16×2 {e16x2}");
        // Order 2 stays on the same accuracy level with the exact network (SAMPLER.md check [3]).
        assert!(e_o2 < 1.2 * e16x2, "order 2 {e_o2} vs order 1 {e16x2}");
    }

    #[test]
    fn trajectory_records_every_substep() {
        let data = GmData::random(3, 6, 0.3, 7);
        let z = standard_normals(&mut seeded(8), 4 * 6);
        let head = |x: &[f32], t: f64| data.net_u(x, t);
        let cfg = SamplerConfig::default();
        let out = sample(&head, &z, 6, &cfg, true).unwrap();
        let tr = out.trajectory.unwrap();
        assert_eq!(tr.states.len(), 33);
        assert_eq!(tr.sigmas.len(), 33);
        assert_eq!(tr.net_times.len(), 16);
        assert_eq!(tr.states[0], z);
        assert_eq!(tr.states[32], out.x);
        assert_eq!(tr.net_times[1], 937.5);
    }

    #[test]
    fn bad_shapes_and_configs_are_errors() {
        let data = GmData::random(3, 6, 0.3, 9);
        let head = |x: &[f32], t: f64| data.net_u(x, t);
        let z = vec![0.0f32; 12];
        assert!(matches!(
            sample(&head, &z[..7], 6, &SamplerConfig::default(), false),
            Err(Error::ShapeMismatch { .. })
        ));
        let bad = SamplerConfig {
            order: 3,
            ..SamplerConfig::default()
        };
        assert!(matches!(
            sample(&head, &z, 6, &bad, false),
            Err(Error::Config { .. })
        ));
        let mut nan = z.clone();
        nan[3] = f32::NAN;
        assert!(matches!(
            sample(&head, &nan, 6, &SamplerConfig::default(), false),
            Err(Error::NonFinite { index: 3, .. })
        ));
        // A head returning the wrong batch.
        let short = |x: &[f32], t: f64| data.net_u(&x[..6], t);
        assert!(matches!(
            sample(&short, &z, 6, &SamplerConfig::default(), false),
            Err(Error::ShapeMismatch { .. })
        ));
        let cfg: SamplerConfig = serde_json::from_str(r#"{"order": 2}"#).unwrap();
        assert_eq!(cfg, SamplerConfig::order2());
    }

    #[test]
    fn from_raw_log_softmaxes_the_logits() {
        // 1 item, 2 components, 1 channel: means 0.5, −1, logits 0, ln 3.
        let raw = [0.5f32, -1.0, 0.0, 3f32.ln()];
        let gm = GmOutput::from_raw(&raw, &[-1.0], 1, 2, 1).unwrap();
        assert_eq!(gm.means, vec![0.5, -1.0]);
        assert!((gm.logw[0] - 0.25f32.ln()).abs() < 1e-6);
        assert!((gm.logw[1] - 0.75f32.ln()).abs() < 1e-6);
        assert!(GmOutput::from_raw(&raw[..3], &[-1.0], 1, 2, 1).is_err());
    }

    #[test]
    fn standard_normals_are_standard() {
        let z = standard_normals(&mut seeded(10), 20001);
        assert_eq!(z.len(), 20001);
        let n = z.len() as f64;
        let mean = z.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = z
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
        // Same seed, same draws; the documented Box–Muller on the first two u32s.
        let mut r = seeded(11);
        let (a, b) = (r.next_u32(), r.next_u32());
        let u1 = (f64::from(a) + 1.0) / 4_294_967_296.0;
        let u2 = f64::from(b) / 4_294_967_296.0;
        let z0 = ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32;
        let z1 = ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).sin()) as f32;
        assert_eq!(standard_normals(&mut seeded(11), 2), vec![z0, z1]);
    }

    fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }

    #[test]
    fn batch_lanes_and_threads_do_not_change_results() {
        // 150 items: three rayon blocks of 64, the last with a partial lane group of 6.
        let data = GmData::random(5, 6, 0.3, 12);
        let items = 150;
        let z = standard_normals(&mut seeded(13), items * 6);
        let head = |x: &[f32], t: f64| data.net_u(x, t);
        for cfg in [SamplerConfig::paper(), SamplerConfig::order2()] {
            let run = |z: &[f32]| sample(&head, z, 6, &cfg, true).unwrap();
            let one = in_pool(1, || run(&z));
            for threads in [2, 3] {
                assert_eq!(in_pool(threads, || run(&z)), one, "{threads} threads");
            }
            assert!(one.x.iter().all(|v| v.is_finite()));
            // Each item alone (its lanes all hold it) gives the same bits as in the batch.
            for b in [0, 7, 8, 63, 64, 149] {
                let alone = run(&z[b * 6..(b + 1) * 6]);
                assert_eq!(alone.x, one.x[b * 6..(b + 1) * 6], "item {b} order {}", cfg.order);
                let states = one.trajectory.as_ref().unwrap().states.iter();
                for (s, a) in states.zip(&alone.trajectory.as_ref().unwrap().states) {
                    assert_eq!(a[..], s[b * 6..(b + 1) * 6]);
                }
            }
        }
    }

    #[test]
    fn non_finite_logits_follow_the_scalar_softmax() {
        // Item 0: all log-weights −∞ (every weight 0, so each substep's x0 is 0: 1 → 0.5 → 0);
        // item 1: a +∞ log-weight (non-finite result); item 2: finite, as if alone.
        let (k, c) = (3, 2);
        let base = GmOutput {
            batch: 3,
            components: k,
            channels: c,
            means: (0..3 * k * c).map(|i| 0.1 * i as f32 - 0.5).collect(),
            logw: [-1.0, -0.5, -2.0].repeat(3),
            logstd: vec![-1.0; 3],
        };
        let mut gm = base.clone();
        gm.logw[..k].fill(f32::NEG_INFINITY);
        gm.logw[k + 1] = f32::INFINITY;
        let x = [0.5f32, -0.25, 1.0, 2.0, -1.0, 0.75];
        let cfg = SamplerConfig {
            num_steps: 1,
            ..SamplerConfig::default()
        };
        let out = sample(&|_: &[f32], _: f64| Ok(gm.clone()), &x, c, &cfg, false).unwrap();
        assert_eq!(out.x[..2], [0.0, 0.0]);
        assert!(out.x[2..4].iter().all(|v| !v.is_finite()), "{:?}", out.x);
        let alone = GmOutput {
            batch: 1,
            means: base.means[2 * k * c..].to_vec(),
            logw: base.logw[2 * k..].to_vec(),
            logstd: vec![-1.0],
            ..base.clone()
        };
        let one = sample(&|_: &[f32], _: f64| Ok(alone.clone()), &x[4..], c, &cfg, false);
        assert_eq!(one.unwrap().x, out.x[4..]);
    }

    #[test]
    fn from_raw_is_each_rows_log_softmax() {
        // 19 rows (two full lane groups and a partial one), 5 components, 2 channels; row 3 has
        // a +∞ logit (left as is), row 11 a NaN (all NaN).
        let (b, k, c) = (19, 5, 2);
        let w = k * c + k;
        let mut raw = standard_normals(&mut seeded(14), b * w);
        for (i, v) in raw.iter_mut().enumerate() {
            *v *= 1.0 + (i % 7) as f32;
        }
        raw[3 * w + k * c + 1] = f32::INFINITY;
        raw[11 * w + k * c + 4] = f32::NAN;
        let ls: Vec<f32> = (0..b).map(|i| -(i as f32) / 8.0).collect();
        let gm = GmOutput::from_raw(&raw, &ls, b, k, c).unwrap();
        assert_eq!(gm.logstd, ls);
        for (i, row) in raw.chunks(w).enumerate() {
            assert_eq!(gm.means[i * k * c..(i + 1) * k * c], row[..k * c]);
            let mut want: Vec<f64> = row[k * c..].iter().map(|&v| f64::from(v)).collect();
            log_softmax_in_place(&mut want);
            for (g, w) in gm.logw[i * k..(i + 1) * k].iter().zip(&want) {
                let w = *w as f32;
                assert!(g.to_bits() == w.to_bits() || g.is_nan() && w.is_nan(), "row {i}");
            }
        }
        assert!(gm.logw[3 * k + 1] == f32::INFINITY && gm.logw[11 * k].is_nan());
        assert!(GmOutput::from_raw(&[], &[], 0, 0, 2).is_err());
    }

    // ------------------------------------------------------------ golden replay
    use serde_json::Value;

    fn f64s(v: &Value) -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .flat_map(|e| match e.as_array() {
                Some(_) => f64s(e),
                None => vec![e.as_f64().unwrap()],
            })
            .collect()
    }

    fn golden() -> Value {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/conformance/sampler_golden.json"
        );
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn golden_posterior_means() {
        let g = golden();
        for case in g["posterior_mean"].as_array().unwrap() {
            let gm = Gm {
                means: f64s(&case["gm"]["means"]),
                logw: f64s(&case["gm"]["logw"]),
                logstd: case["gm"]["logstd"].as_f64().unwrap(),
            };
            let mut got = vec![0.0; 6];
            posterior_mean(
                &gm,
                &f64s(&case["x_t"]),
                &f64s(&case["x_src"]),
                case["sigma_t"].as_f64().unwrap(),
                case["sigma_src"].as_f64().unwrap(),
                &mut got,
            );
            assert!(max_abs(&got, &f64s(&case["mean"])) < 1e-10);
        }
    }

    #[test]
    fn golden_sampler_runs() {
        let g = golden();
        let c = g["channels"].as_u64().unwrap() as usize;
        let m0 = f64s(&g["oracle"]["m0"]);
        let oracle = GmData {
            m0: m0.chunks(c).map(|r| r.to_vec()).collect(),
            logpi: f64s(&g["oracle"]["logpi"]),
            s0: g["oracle"]["s0"].as_f64().unwrap(),
        };
        let aff = &g["affine"];
        let (a, bm, d, l, w) = (
            f64s(&aff["A"]),
            f64s(&aff["B"]),
            f64s(&aff["D"]),
            f64s(&aff["L"]),
            f64s(&aff["W"]),
        );
        let (s0, s1) = (aff["s0"].as_f64().unwrap(), aff["s1"].as_f64().unwrap());
        let ka = l.len();
        let affine = |x_t: &[f32], t: f64| -> Result<GmOutput> {
            let tau = t / T_SCALE;
            let batch = x_t.len() / c;
            let mut raw = Vec::new();
            for x in x_t.chunks(c) {
                let x: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
                for k in 0..ka {
                    for (ch, xc) in x.iter().enumerate() {
                        let i = k * c + ch;
                        raw.push((a[i] + bm[i] * xc + d[i] * tau) as f32);
                    }
                }
                for k in 0..ka {
                    let z: f64 = (0..c).map(|ch| w[k * c + ch] * x[ch]).sum();
                    raw.push((l[k] + z) as f32);
                }
            }
            let ls = vec![(s0 + s1 * tau) as f32; batch];
            GmOutput::from_raw(&raw, &ls, batch, ka, c)
        };
        let oracle_head = |x: &[f32], t: f64| oracle.net_u(x, t);
        let x_init: Vec<f32> = f64s(&g["x_init"]).iter().map(|&v| v as f32).collect();
        let runs = g["runs"].as_array().unwrap();
        assert_eq!(runs.len(), 8);
        for run in runs {
            let cfg = SamplerConfig {
                num_steps: run["num_steps"].as_u64().unwrap() as usize,
                num_substeps: run["num_substeps"].as_u64().unwrap() as usize,
                order: run["order"].as_u64().unwrap() as u8,
                shift: run["shift"].as_f64().unwrap(),
                ..SamplerConfig::default()
            };
            let head: &dyn GmHead = match run["net"].as_str().unwrap() {
                "oracle" => &oracle_head,
                _ => &affine,
            };
            let out = sample(head, &x_init, c, &cfg, true).unwrap();
            let tr = out.trajectory.unwrap();
            let label = format!("{} {:?}", run["net"], cfg);
            let times = f64s(&run["net_times"]);
            assert!(max_abs(&tr.net_times, &times) < 1e-9, "{label}: times");
            for (i, want) in run["step_inputs"].as_array().unwrap().iter().enumerate() {
                let got: Vec<f64> = tr.states[i * cfg.num_substeps]
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect();
                let err = max_abs(&got, &f64s(want));
                assert!(err <= 1e-5, "{label}: step {i} input off by {err:e}");
            }
            let got: Vec<f64> = out.x.iter().map(|&v| f64::from(v)).collect();
            let err = max_abs(&got, &f64s(&run["final"]));
            assert!(err <= 1e-5, "{label}: final off by {err:e}");
        }
    }
}
