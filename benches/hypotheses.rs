//! Cost of ranked pose hypotheses (`EstimatorConfig::hypotheses`): the whole estimate of the
//! committed sample frame's two masked objects (`samples/synth/`, shipped weights, paper config)
//! with M = 1 and M = 4, side by side in one run, and the geometry alone (2048 synthetic pairs,
//! 3 hops × 512 hypotheses) with M = 1 and M = 4. Prints the M = 4 / M = 1 ratios to stderr.
//!
//! Run: `RAYON_NUM_THREADS=2 cargo bench --bench hypotheses` (under a quiet machine).

use std::path::Path;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use unipose9d::estimator::{Estimator, EstimatorConfig};
use unipose9d::geometry::synthetic::{SyntheticSpec, generate};
use unipose9d::geometry::{HypothesisConfig, RansacConfig, solve_pairs_hypotheses};
use unipose9d::io::{Frame, Mask, load_mask};
use unipose9d::rng::seeded;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let sample = root.join("samples/synth");
    let frame = Frame::load(
        sample.join("rgb.png"),
        sample.join("depth.png"),
        1.0,
        sample.join("intrinsics.json"),
        None,
    )
    .expect("sample frame"); // ok: bench setup
    let masks: Vec<Mask> = ["mask_0.png", "mask_1.png"]
        .iter()
        .map(|m| load_mask(sample.join(m)).expect("mask")) // ok: bench setup
        .collect();
    let weights = root.join("weights/unipose9d.safetensors");
    let est = |m: usize| {
        let cfg = EstimatorConfig {
            hypotheses: m,
            ..EstimatorConfig::default()
        };
        Estimator::load(&weights, cfg).expect("shipped weights") // ok: bench setup
    };
    let (e1, e4) = (est(1), est(4));

    let mut g = c.benchmark_group("hypotheses_estimate_sample");
    g.sample_size(10);
    g.bench_function("m1", |b| b.iter(|| e1.estimate(&frame, &masks)));
    g.bench_function("m4", |b| b.iter(|| e4.estimate(&frame, &masks)));
    g.finish();

    let spec = SyntheticSpec::default();
    let p = generate(&mut seeded(3), &spec);
    let cfg = RansacConfig::default();
    let hyp = HypothesisConfig::default();
    let mut g = c.benchmark_group("hypotheses_geometry_2048_pairs");
    for m in [1usize, 4] {
        g.bench_function(format!("m{m}"), |b| {
            b.iter(|| solve_pairs_hypotheses(&p.input(), &cfg, &hyp, m, None, &mut seeded(5)))
        });
    }
    g.finish();

    // Interleaved wall-clock ratio over 10 rounds (the criterion numbers above are the record).
    let (mut t1, mut t4) = (0.0, 0.0);
    for _ in 0..10 {
        let t = Instant::now();
        let _ = e1.estimate(&frame, &masks);
        t1 += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _ = e4.estimate(&frame, &masks);
        t4 += t.elapsed().as_secs_f64();
    }
    eprintln!(
        "sample frame ({} objects): M=1 {:.1} ms, M=4 {:.1} ms per frame, ratio {:.3}",
        masks.len(),
        t1 * 100.0,
        t4 * 100.0,
        t4 / t1
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
