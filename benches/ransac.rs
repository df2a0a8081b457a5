//! Geometry benchmarks (CONVENTIONS §8): one full 3-hop solve at T = 2048 pairs, H = 512 hypotheses per
//! hop (the issue's target: < 5 ms on one core — run with `RAYON_NUM_THREADS=1`), the scoring
//! loop alone (residuals/s, runtime-dispatched AVX2 vs the SSE2 baseline build), and the 3×3
//! minimal fit: Horn fast path vs the faer SVD Kabsch.
//!
//! ```sh
//! RAYON_NUM_THREADS=1 cargo bench --features tools --bench ransac
//! python3 benches/open3d_ransac.py   # same correspondences through Open3D, prints the ratio
//! ```
//! The data are `synthetic::generate(seeded(7), T = 2048, 30% outliers, 2% noise)`, exactly what
//! `cargo run --release --example make_pairs -- DIR 2048` writes for the Open3D script.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use unipose9d::geometry::ransac::{
    PairSoA, ScoringTransform, count_inliers, count_inliers_portable, fit_hypothesis, tau_squared,
};
use unipose9d::geometry::synthetic::{SyntheticSpec, generate};
use unipose9d::geometry::{RansacConfig, calibrate_pairs, kabsch, kabsch_fast, solve_pairs};
use unipose9d::rng::seeded;

fn bench(c: &mut Criterion) {
    let spec = SyntheticSpec {
        pairs: 2048,
        ..SyntheticSpec::default()
    };
    let mut rng = seeded(7);
    let s = generate(&mut rng, &spec);
    let config = RansacConfig::default();
    let input = s.input();

    let mut g = c.benchmark_group("solve");
    // correspondence residuals evaluated per solve: hops × H × 2T
    g.throughput(Throughput::Elements((3 * 512 * 2 * 2048) as u64));
    g.bench_function("3hop_T2048_H512", |b| {
        b.iter(|| {
            let mut r = seeded(1);
            black_box(solve_pairs(black_box(&input), &config, &mut r).unwrap())
        })
    });
    g.finish();

    let cal = calibrate_pairs(&input, 1e-3).unwrap();
    let soa = PairSoA::new(&cal);
    let rigid = fit_hypothesis(&cal, [0, 1]);
    let h = ScoringTransform::new(&rigid, soa.origin);
    let tau2 = tau_squared(0.1 * s.truth.size.max_element());
    let mut g = c.benchmark_group("score_one_hypothesis_T2048");
    g.throughput(Throughput::Elements((2 * 2048) as u64));
    g.bench_function("dispatched", |b| {
        b.iter(|| black_box(count_inliers(black_box(&soa), black_box(&h), tau2)))
    });
    g.bench_function("baseline_sse2", |b| {
        b.iter(|| black_box(count_inliers_portable(black_box(&soa), black_box(&h), tau2)))
    });
    g.finish();

    let src = [
        cal.scaled_1[0],
        cal.scaled_2[0],
        cal.scaled_1[1],
        cal.scaled_2[1],
    ];
    let dst = [
        cal.points_1[0],
        cal.points_2[0],
        cal.points_1[1],
        cal.points_2[1],
    ];
    let mut g = c.benchmark_group("minimal_fit_4pts");
    g.bench_function("horn_jacobi", |b| {
        b.iter(|| black_box(kabsch_fast(black_box(&src), black_box(&dst))))
    });
    g.bench_function("faer_svd", |b| {
        b.iter(|| black_box(kabsch::<DVec3>(black_box(&src), black_box(&dst), None).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
