//! GM-ODE sampler arithmetic at the paper's size (B = 2048 pairs, Kc = 32, 16 × 2): the crate's
//! f64-per-pair rayon implementation (`unipose9d::sampler::sample`) against the same order-1 step
//! written with candle f32 tensor ops. The "network" returns a fixed GM, so only the sampler's own
//! work is timed. Run: `cargo bench --features tools --bench sampler` (`RAYON_NUM_THREADS` sets the
//! threads).
//!
//! `mixture_order1` / `mixture_order2` are the sampler's whole mixture part as the estimator runs
//! it (the network left out): each step parses the head's raw output with `GmOutput::from_raw`
//! (log-softmax of the logits), then the u → x0 conversion, the optional order-2 correction and
//! the substeps. `sampler 16 × 2` of `unipose9d bench` minus 16 `nocs head, one evaluation` is the
//! same part plus the tensor copies of the head's output.

use candle_core::{D, Device, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use unipose9d::rng::seeded;
use unipose9d::sampler::{GmOutput, SamplerConfig, flow_schedule, sample, standard_normals};

const B: usize = 2048;
const K: usize = 32;
const C: usize = 6;

/// A fixed raw head output `[B, K·C + K]` (standard normals) and its log-std `[B]`.
fn fixed_raw() -> (Vec<f32>, Vec<f32>) {
    let mut rng = seeded(1);
    (
        standard_normals(&mut rng, B * (K * C + K)),
        vec![-1.0f32; B],
    )
}

fn fixed_gm() -> GmOutput {
    let (raw, logstd) = fixed_raw();
    GmOutput::from_raw(&raw, &logstd, B, K, C).expect("shapes") // ok: bench setup
}

/// Order-1 GM-ODE with candle tensor ops (the alternative the crate does not use).
fn sample_candle(
    gm: &GmOutput,
    x_init: &[f32],
    cfg: &SamplerConfig,
) -> candle_core::Result<Vec<f32>> {
    let dev = Device::Cpu;
    let n = cfg.total_substeps();
    let (_, sig) = flow_schedule(n, cfg.shift);
    let mut x = Tensor::from_slice(x_init, (B, C), &dev)?;
    let means_u = Tensor::from_slice(&gm.means, (B, K, C), &dev)?;
    let logw = Tensor::from_slice(&gm.logw, (B, K), &dev)?;
    let logstd = Tensor::from_slice(&gm.logstd, (B, 1), &dev)?;
    for i in 0..cfg.num_steps {
        let j0 = i * cfg.num_substeps;
        let sb = sig[j0];
        let x_b = x.clone();
        let means = x_b.unsqueeze(1)?.broadcast_sub(&(&means_u * sb)?)?;
        let ls = (&logstd + sb.max(1e-6).ln())?;
        for s in 0..cfg.num_substeps {
            let j = j0 + s;
            let (sg, sg_to) = (sig[j], sig[j + 1]);
            let x0 = if s == 0 {
                let w = candle_nn::ops::softmax_last_dim(&logw)?;
                w.unsqueeze(2)?.broadcast_mul(&means)?.sum(1)?
            } else {
                let (st, ss) = (sg.max(1e-6), sb.max(1e-6));
                let (r, rb) = ((1.0 - st) / st, (1.0 - ss) / ss);
                let zeta = r * r - rb * rb;
                let nu = ((&x * (r / st))? - (&x_b * (rb / ss))?)?;
                let var = (&ls * 2.0)?.exp()?;
                let denom = ((&var * zeta)? + 1.0)?.clamp(1e-6, f64::INFINITY)?;
                let nu3 = nu.unsqueeze(1)?;
                let mu2 = (nu3.broadcast_mul(&var.unsqueeze(2)?)?.broadcast_add(&means))?
                    .broadcast_div(&denom.unsqueeze(2)?)?;
                let quad = means
                    .broadcast_mul(&(nu3.broadcast_sub(&(&means * (0.5 * zeta))?))?)?
                    .sum(D::Minus1)?
                    .broadcast_div(&denom)?;
                let w = candle_nn::ops::softmax_last_dim(&(&logw + quad)?)?;
                w.unsqueeze(2)?.broadcast_mul(&mu2)?.sum(1)?
            };
            x = (&x + ((&x - x0)? * ((sg_to - sg) / sg))?)?;
        }
    }
    x.flatten_all()?.to_vec1()
}

fn bench(c: &mut Criterion) {
    let gm = fixed_gm();
    let x_init = standard_normals(&mut seeded(2), B * C);
    let cfg = SamplerConfig::default();
    let head = |_: &[f32], _: f64| Ok(gm.clone());
    let a = sample(&head, &x_init, C, &cfg, false).expect("sample").x; // ok: bench
    let b = sample_candle(&gm, &x_init, &cfg).expect("candle"); // ok: bench
    let diff = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (p - q).abs())
        .fold(0f32, f32::max);
    eprintln!("max |slices − candle| = {diff:e}");
    let mut g = c.benchmark_group("sampler_b2048_k32_16x2");
    g.sample_size(10);
    g.bench_function("slices_f64_rayon", |b| {
        b.iter(|| sample(&head, &x_init, C, &cfg, false).expect("sample")) // ok: bench
    });
    g.bench_function("candle_f32_tensors", |b| {
        b.iter(|| sample_candle(&gm, &x_init, &cfg).expect("candle")) // ok: bench
    });
    let (raw, logstd) = fixed_raw();
    let parse = |_: &[f32], _: f64| GmOutput::from_raw(&raw, &logstd, B, K, C);
    for (name, order) in [("mixture_order1", 1u8), ("mixture_order2", 2)] {
        let cfg = SamplerConfig {
            order,
            ..SamplerConfig::default()
        };
        g.bench_function(name, |b| {
            b.iter(|| sample(&parse, &x_init, C, &cfg, false).expect("sample")) // ok: bench
        });
    }
    g.bench_function("head_clone_only", |b| {
        b.iter(|| {
            for _ in 0..16 {
                std::hint::black_box(gm.clone());
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
