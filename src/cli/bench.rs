//! `unipose9d bench`: times the paper-config network on this CPU without a weights file.
//!
//! The network is the paper's (ViT-S/14 at 224 px, N = 1024 points, T = 2048 pairs, GM-ODE
//! 16 × 2, 3 hops × 512 hypotheses) with the golden random-init weights generated in-process
//! ([`unipose9d::model::golden_init`], the same weights as the golden cases); the input is the
//! shipped sample frame `samples/synth/` (its two masks, repeated for more objects). Random weights
//! time exactly like trained ones: every stage's work depends only on the shapes.
//!
//! Reported per stage (one object): the median and best wall time over `--repeats`, the GFLOP the
//! stage performs (2 per multiply-add, counted from the shapes) and the GFLOP/s; then, for each
//! `--objects` count, one whole [`Estimator::estimate`] call per repeat: time per frame and per
//! object and the peak resident memory of that call (Linux `VmHWM`, reset before each count).
//! `floor_ms` is the stage's GFLOP at the measured f32 FMA peak of the pool's threads.
//!
//! Everything runs in a local rayon pool of `--threads` threads (default: the core count); the
//! process-wide pool is not touched. Output: a table, or JSON with `--json` (read by
//! `conformance/bench_side_by_side.py`, layout in `docs/PERFORMANCE.md`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use candle_core::Module;
use serde::Serialize;
use unipose9d::estimator::{Estimator, EstimatorConfig, draw_pairs, network_inputs};
use unipose9d::io::{Frame, Mask, load_mask};
use unipose9d::model::golden_init::golden_network_with;
use unipose9d::model::{ModelConfig, Precision, UniPose9DNet};
use unipose9d::rng::{ChaCha8Rng, SeedableRng};
use unipose9d::sampler::{self, GmOutput};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Objects per frame for the end-to-end runs (comma separated).
    #[arg(long, value_delimiter = ',', default_value = "1,4,16")]
    pub objects: Vec<usize>,
    /// Numeric precision of the large matrix products: f32 or bf16.
    #[arg(long, default_value = "f32")]
    pub precision: Precision,
    /// Worker threads of the benchmark's pool (default: the core count).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Timed repeats per stage and per object count (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Untimed runs before the timed ones.
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    /// The sample frame folder (rgb.png, depth.png, intrinsics.json, mask_0.png, mask_1.png).
    #[arg(long, default_value = "samples/synth")]
    pub sample: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One timed stage.
#[derive(Debug, Serialize)]
pub struct StageReport {
    /// Short stable key (`dinov2`, `visual`, `pointnet`, `pair_encoder`, `box_head`, `nocs_eval`,
    /// `sampler`).
    pub key: String,
    pub name: String,
    pub ms_median: f64,
    pub ms_min: f64,
    pub gflop: f64,
    /// GFLOP / median time.
    pub gflops: f64,
    /// GFLOP at the measured peak (ms).
    pub floor_ms: f64,
}

/// One end-to-end object count.
#[derive(Debug, Serialize)]
pub struct EndToEnd {
    pub objects: usize,
    pub ms_per_frame_median: f64,
    pub ms_per_frame_min: f64,
    pub ms_per_object: f64,
    /// Sum of every stage's GFLOP for all objects.
    pub gflop: f64,
    /// Peak resident set of the process during these calls (MB = 10⁶ bytes); `None` off Linux.
    pub peak_rss_mb: Option<f64>,
    /// Where the median call's time went, per object (the estimator's own per-object timings,
    /// averaged over the objects; with several objects in flight they overlap in wall time).
    pub phases_ms_per_object: Phases,
}

/// Mean per-object phase times of one `estimate` call (ms), from [`unipose9d::estimator::StageTimings`].
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct Phases {
    /// Mask → points, pair and noise draws.
    pub preprocess: f64,
    /// The network up to pair features and box sizes.
    pub encode: f64,
    /// The NOCS head's pair columns and the GM-ODE sampler.
    pub sampler: f64,
    /// Calibration, N-hop RANSAC and the confidence signals.
    pub pose: f64,
}

/// The whole report (`--json`).
#[derive(Debug, Serialize)]
pub struct BenchReport {
    pub engine: String,
    pub precision: String,
    pub threads: usize,
    pub isa: String,
    /// What the large matrix products ran on: `f32`, `avx512-bf16` or `amx` (`f32` is also the
    /// bf16 tier's fallback on a CPU without bf16 instructions).
    pub matmul: String,
    /// Measured f32 FMA peak of the pool's threads (GFLOP/s).
    pub peak_gflops: f64,
    pub config: String,
    pub repeats: usize,
    pub stages: Vec<StageReport>,
    pub end_to_end: Vec<EndToEnd>,
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if args.repeats == 0 {
        bail!("--repeats must be ≥ 1");
    }
    if args.objects.is_empty() || args.objects.contains(&0) {
        bail!("--objects needs counts ≥ 1, got {:?}", args.objects);
    }
    let threads = args.threads.unwrap_or(0);
    let pool = std::sync::Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .context("cannot start the worker threads")?,
    );
    let report = pool.install(|| bench(&args, pool.clone()))?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report)?;
    }
    Ok(())
}

/// The sample folder: as given, or (for the default) the one in the source tree this binary was
/// built from.
fn sample_dir(arg: &Path) -> PathBuf {
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/synth");
    if !arg.exists() && arg == Path::new("samples/synth") && built.exists() {
        built
    } else {
        arg.to_path_buf()
    }
}

fn load_sample(dir: &Path) -> anyhow::Result<(Frame, Vec<Mask>)> {
    let frame = Frame::load(
        dir.join("rgb.png"),
        dir.join("depth.png"),
        1.0,
        dir.join("intrinsics.json"),
        None,
    )
    .with_context(|| format!("cannot load the sample frame in {}", dir.display()))?;
    let masks = ["mask_0.png", "mask_1.png"]
        .iter()
        .map(|m| load_mask(dir.join(m)))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("cannot load the sample masks in {}", dir.display()))?;
    Ok((frame, masks))
}

/// Median and minimum of `repeats` timed runs of `f` (ms), after `warmup` untimed ones.
fn time_ms<T>(
    warmup: usize,
    repeats: usize,
    mut f: impl FnMut() -> anyhow::Result<T>,
) -> anyhow::Result<(f64, f64)> {
    for _ in 0..warmup {
        f()?;
    }
    let mut ts = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t0 = Instant::now();
        std::hint::black_box(f()?);
        ts.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    ts.sort_by(f64::total_cmp);
    Ok((ts[ts.len() / 2], ts[0]))
}

fn bench(args: &BenchArgs, pool: std::sync::Arc<rayon::ThreadPool>) -> anyhow::Result<BenchReport> {
    let (frame, masks) = load_sample(&sample_dir(&args.sample))?;
    let cfg = ModelConfig::vits14();
    let est_cfg = EstimatorConfig {
        precision: args.precision,
        ..EstimatorConfig::paper()
    };
    let est = Estimator::from_network(
        golden_network_with(&cfg, 1, &est_cfg.resolved_kernels()).context("golden weights")?,
        est_cfg.clone(),
    )
    .with_context(|| format!("--precision {}", args.precision))?
    .with_thread_pool(pool);
    let net = est.network();
    let peak = peak_gflops();
    let flops = StageFlops::new(&cfg, est_cfg.preprocess.num_points, est_cfg.num_pairs);
    let num_steps = est_cfg.sampler.num_steps;

    // One object's inputs, drawn as the estimator draws them.
    let mut rng = ChaCha8Rng::seed_from_u64(est_cfg.seed);
    let prep =
        unipose9d::preprocess::preprocess(&frame, &masks[0], &est.config().preprocess, &mut rng)?;
    let pairs = draw_pairs(&mut rng, prep.points.len(), est_cfg.num_pairs);
    let noise = sampler::standard_normals(&mut rng, est_cfg.num_pairs * 6);
    let inputs = network_inputs(&prep, &pairs)?;
    let enc = net.encode(&inputs)?;
    let (w, r) = (args.warmup, args.repeats);

    let mut stages = Vec::new();
    let mut push = |key: &str, name: &str, gflop: f64, (med, min): (f64, f64)| {
        stages.push(StageReport {
            key: key.to_string(),
            name: name.to_string(),
            ms_median: med,
            ms_min: min,
            gflop,
            gflops: gflop / (med * 1e-3),
            floor_ms: gflop / peak * 1e3,
        })
    };
    let v = &net.visual;
    push(
        "dinov2",
        "dinov2",
        flops.dinov2,
        time_ms(w, r, || Ok(v.backbone.forward_tokens(&inputs.crop)?))?,
    );
    push(
        "visual",
        "visual (dinov2 + refine + sample + W_v)",
        flops.dinov2 + flops.visual_rest,
        time_ms(w, r, || {
            Ok(v.forward_stages(&inputs.crop, &inputs.uv, inputs.window)?)
        })?,
    );
    push(
        "pointnet",
        "pointnet",
        flops.pointnet,
        time_ms(w, r, || Ok(net.pointnet.forward_stages(&inputs.points)?))?,
    );
    push(
        "pair_encoder",
        "pair encoder",
        flops.pair_encoder,
        time_ms(w, r, || {
            Ok(net.pair_encoder.forward_pairs(
                &inputs.points,
                &enc.point_feat,
                &inputs.pairs,
                enc.roi_scale,
            )?)
        })?,
    );
    push(
        "box_head",
        "box head",
        flops.box_head,
        time_ms(w, r, || Ok(net.box_head.forward(&enc.pair_feat)?))?,
    );
    let head = &net.nocs_head;
    let pair_part = head.pair_part(&enc.pair_feat)?;
    let x_t =
        candle_core::Tensor::from_slice(&noise, (est_cfg.num_pairs, 6), &candle_core::Device::Cpu)?;
    push(
        "nocs_eval",
        "nocs head, one evaluation",
        flops.nocs_eval,
        time_ms(w, r, || {
            let time = head.time_part(&[500.0], &candle_core::Device::Cpu)?;
            Ok(head.forward_split(&pair_part, &time, &x_t)?)
        })?,
    );
    let gm_head =
        |x: &[f32], t: f64| -> unipose9d::Result<GmOutput> { eval_head(net, &pair_part, x, t) };
    push(
        "sampler",
        "sampler (16 × 2, network + mixture)",
        flops.nocs_eval * num_steps as f64,
        time_ms(w, r, || {
            Ok(sampler::sample(
                &gm_head,
                &noise,
                6,
                &est_cfg.sampler,
                false,
            )?)
        })?,
    );

    let per_object = flops.total(num_steps);
    let mut end_to_end = Vec::new();
    for &n in &args.objects {
        let objs: Vec<Mask> = (0..n).map(|i| masks[i % masks.len()].clone()).collect();
        reset_peak_rss();
        // Every timed call's wall time (ms) and its mean per-object phases.
        let mut calls: Vec<(f64, Phases)> = Vec::new();
        let (med, min) = time_ms(w, r, || {
            let t0 = Instant::now();
            let out = est.estimate(&frame, &objs);
            let wall = t0.elapsed().as_secs_f64() * 1e3;
            let mut ph = Phases::default();
            for e in out {
                let t = e.context("estimate failed")?.timings;
                ph.preprocess += t.preprocess_s * 1e3 / n as f64;
                ph.encode += t.encode_s * 1e3 / n as f64;
                ph.sampler += t.sampler_s * 1e3 / n as f64;
                ph.pose += t.pose_s * 1e3 / n as f64;
            }
            calls.push((wall, ph));
            Ok(())
        })?;
        // The phases of the median call (warm-up calls come first and are skipped).
        let timed = &mut calls[w..];
        timed.sort_by(|a, b| a.0.total_cmp(&b.0));
        let phases = timed
            .get(timed.len() / 2)
            .map_or(Phases::default(), |c| c.1);
        end_to_end.push(EndToEnd {
            objects: n,
            ms_per_frame_median: med,
            ms_per_frame_min: min,
            ms_per_object: med / n as f64,
            gflop: per_object * n as f64,
            peak_rss_mb: peak_rss_mb(),
            phases_ms_per_object: phases,
        });
    }
    Ok(BenchReport {
        engine: format!("unipose9d {}", env!("CARGO_PKG_VERSION")),
        precision: args.precision.to_string(),
        threads: rayon::current_num_threads(),
        isa: format!("{:?}", unipose9d::model::kernels::best_isa()),
        matmul: est.kernels().matmul().name().to_string(),
        peak_gflops: peak,
        config: format!(
            "ViT-S/14 {} px, N = {}, T = {}, GM-ODE {} × {}, {} hops × {}",
            cfg.image_size,
            est_cfg.preprocess.num_points,
            est_cfg.num_pairs,
            est_cfg.sampler.num_steps,
            est_cfg.sampler.num_substeps,
            est_cfg.ransac.hops,
            est_cfg.ransac.hypotheses
        ),
        repeats: r,
        stages,
        end_to_end,
    })
}

/// The NOCS head at `(x_t, t)` from precomputed pair columns, as the estimator evaluates it.
fn eval_head(
    net: &UniPose9DNet,
    pair: &unipose9d::model::heads::NocsPairPart,
    x_t: &[f32],
    t: f64,
) -> unipose9d::Result<GmOutput> {
    let dev = candle_core::Device::Cpu;
    let c = net.cfg.nocs_channels;
    let b = x_t.len() / c;
    let x = candle_core::Tensor::from_slice(x_t, (b, c), &dev)?;
    let head = &net.nocs_head;
    let time = head.time_part(&[t as f32], &dev)?;
    let out = head.forward_split(pair, &time, &x)?;
    let raw: Vec<f32> = out.raw.flatten_all()?.to_vec1()?;
    let logstd: Vec<f32> = out.logstd.flatten_all()?.to_vec1()?;
    GmOutput::from_raw(&raw, &logstd, b, net.cfg.gm_components, c)
}

/// FLOP (2 per multiply-add) of each stage at `N` points and `T` pairs, counted from the shapes
/// of the products the engine runs (elementwise work not counted).
#[derive(Debug, Clone, Copy)]
pub struct StageFlops {
    pub dinov2: f64,
    pub visual_rest: f64,
    pub pointnet: f64,
    pub pair_encoder: f64,
    pub box_head: f64,
    /// The sampler's pair columns, once per call.
    pub nocs_pair_part: f64,
    pub nocs_eval: f64,
}

/// GFLOP of a `[m, k] × [k, n]` product.
fn mm(m: usize, k: usize, n: usize) -> f64 {
    2.0 * (m * k * n) as f64 * 1e-9
}

/// A ResLayer `a → b` on `m` rows (fc1, fc2 and fc0 when the widths differ).
fn reslayer(m: usize, a: usize, b: usize) -> f64 {
    mm(m, a, b) + mm(m, b, b) + if a != b { mm(m, a, b) } else { 0.0 }
}

fn chain(m: usize, d_in: usize, dims: &[usize]) -> f64 {
    let mut a = d_in;
    let mut s = 0.0;
    for &b in dims {
        s += reslayer(m, a, b);
        a = b;
    }
    s
}

impl StageFlops {
    pub fn new(cfg: &ModelConfig, n: usize, t: usize) -> Self {
        let v = &cfg.vit;
        let g = cfg.grid();
        let l = 1 + v.num_register_tokens + g * g;
        let d = v.embed_dim;
        let block = mm(l, d, 3 * d)
            + 2.0 * mm(l, d, l)
            + mm(l, d, d)
            + mm(l, d, v.mlp_ratio * d)
            + mm(l, v.mlp_ratio * d, d);
        let dinov2 = mm(g * g, 3 * v.patch_size * v.patch_size, d) + v.depth as f64 * block;
        let visual_rest = mm(g * g, 9 * d, d) + mm(n, d, cfg.embed_dim);
        let p = &cfg.pointnet;
        let rd = p.radius_dims.last().copied().unwrap_or(3);
        let fd = p.fuse_dims.last().copied().unwrap_or(rd * p.radii.len());
        let pointnet = p
            .neighbours
            .iter()
            .map(|&k| chain(n * k, 3, &p.radius_dims))
            .sum::<f64>()
            + chain(n, rd * p.radii.len(), &p.fuse_dims)
            + mm(n, fd, cfg.embed_dim);
        let w = cfg.pair_dim;
        let fdim = 2 * cfg.embed_dim;
        // First layer split by input block when N < T (the engine's order), plain otherwise.
        let first = if n < t {
            mm(n, fdim, 4 * w) + 2.0 * mm(t, 3, w) + mm(t, w, w)
        } else {
            reslayer(t, 3 + 2 * fdim, w)
        };
        let pair_encoder = first + chain(t, w, &vec![w; cfg.pair_layers.saturating_sub(1)]);
        let box_head = chain(t, w, &cfg.box_dims);
        let h = cfg.nocs_dims.first().copied().unwrap_or(w);
        let nocs_pair_part = 2.0 * mm(t, cfg.pair_dim, h);
        let mut dims = cfg.nocs_dims.clone();
        dims.push(cfg.gm_output_dim());
        let hidden = dims[dims.len() - 2];
        let nocs_eval = 2.0 * mm(t, cfg.nocs_channels, h)
            + mm(t, h, h)
            + chain(t, h, &dims[1..])
            + mm(t, hidden, 1)
            + 2.0 * mm(1, cfg.time_dim, h);
        StageFlops {
            dinov2,
            visual_rest,
            pointnet,
            pair_encoder,
            box_head,
            nocs_pair_part,
            nocs_eval,
        }
    }

    /// One object's whole network and sampler (`steps` NOCS evaluations).
    pub fn total(&self, steps: usize) -> f64 {
        self.dinov2
            + self.visual_rest
            + self.pointnet
            + self.pair_encoder
            + self.box_head
            + self.nocs_pair_part
            + self.nocs_eval * steps as f64
    }
}

/// f32 fused multiply-add peak of the current pool (GFLOP/s): every thread runs independent FMA
/// chains on registers for a fixed count; the best of three rounds.
fn peak_gflops() -> f64 {
    use rayon::prelude::*;
    let threads = rayon::current_num_threads();
    const ITERS: usize = 120_000_000;
    let mut best = 0f64;
    for _ in 0..3 {
        let t0 = Instant::now();
        let flop: f64 = (0..threads).into_par_iter().map(|_| fma_loop(ITERS)).sum();
        let gf = flop / t0.elapsed().as_secs_f64() * 1e-9;
        best = best.max(gf);
    }
    best
}

/// Runs `iters` rounds of independent FMA chains; returns the FLOP done.
fn fma_loop(iters: usize) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above).
            return unsafe { fma512(iters) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            return unsafe { fma256(iters) };
        }
    }
    let mut acc = [1.0f32; 8];
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = a.mul_add(0.999_999, 1e-7);
        }
    }
    std::hint::black_box(acc);
    16.0 * iters as f64
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma512(iters: usize) -> f64 {
    use std::arch::x86_64::*;
    let m = _mm512_set1_ps(0.999_999);
    let a = _mm512_set1_ps(1e-7);
    let mut acc = [_mm512_set1_ps(1.0); 12];
    for _ in 0..iters / 12 {
        for r in acc.iter_mut() {
            *r = _mm512_fmadd_ps(*r, m, a);
        }
    }
    std::hint::black_box(acc);
    (iters / 12 * 12) as f64 * 32.0
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma256(iters: usize) -> f64 {
    use std::arch::x86_64::*;
    let m = _mm256_set1_ps(0.999_999);
    let a = _mm256_set1_ps(1e-7);
    let mut acc = [_mm256_set1_ps(1.0); 12];
    for _ in 0..iters / 12 {
        for r in acc.iter_mut() {
            *r = _mm256_fmadd_ps(*r, m, a);
        }
    }
    std::hint::black_box(acc);
    (iters / 12 * 12) as f64 * 16.0
}

/// Resets the process's peak-RSS mark (Linux `clear_refs` 5); a no-op elsewhere.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident set since the last reset (MB), from `/proc/self/status` `VmHWM`.
fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0 / 1e6)
}

fn print_table(r: &BenchReport) -> anyhow::Result<()> {
    outln!(
        "{} · {} (matrix products on {}) · {} threads · {} · peak {:.0} GFLOP/s",
        r.engine,
        r.precision,
        r.matmul,
        r.threads,
        r.isa,
        r.peak_gflops
    );
    outln!("{}; median of {} repeats", r.config, r.repeats);
    outln!(
        "{:<42} {:>9} {:>9} {:>8} {:>9} {:>9}",
        "stage (1 object)",
        "ms",
        "best ms",
        "GFLOP",
        "GFLOP/s",
        "floor ms"
    );
    for s in &r.stages {
        outln!(
            "{:<42} {:>9.1} {:>9.1} {:>8.2} {:>9.1} {:>9.1}",
            s.name,
            s.ms_median,
            s.ms_min,
            s.gflop,
            s.gflops,
            s.floor_ms
        );
    }
    outln!(
        "{:<10} {:>12} {:>12} {:>10} {:>12}   per object: {:>10} {:>8} {:>8} {:>8}",
        "objects",
        "ms / frame",
        "ms / object",
        "GFLOP/s",
        "peak RSS MB",
        "preprocess",
        "encode",
        "sampler",
        "pose"
    );
    for e in &r.end_to_end {
        let p = &e.phases_ms_per_object;
        outln!(
            "{:<10} {:>12.1} {:>12.1} {:>10.1} {:>12}               {:>10.1} {:>8.1} {:>8.1} {:>8.1}",
            e.objects,
            e.ms_per_frame_median,
            e.ms_per_object,
            e.gflop / (e.ms_per_frame_median * 1e-3),
            e.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}")),
            p.preprocess,
            p.encode,
            p.sampler,
            p.pose
        );
    }
    Ok(())
}
