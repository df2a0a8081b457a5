//! End-to-end estimation at the paper's config (ViT-S/14, N = 1024, T = 2048, GM-ODE 16 × 2,
//! 3 hops × 512 hypotheses) with golden random-init weights, on the committed sample frame
//! (`samples/synth/`), 1, 4 and 16 objects per frame (masks repeated). Prints the per-stage
//! breakdown of one call and the peak RSS (Linux `VmHWM`) to stderr.
//!
//! Run: `RAYON_NUM_THREADS=2 cargo bench --features tools --bench estimate`; compare with
//! `conformance/bench_torch.py` (torch CPU, 2 threads) on the same machine in the same session.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use unipose9d::estimator::{Estimator, EstimatorConfig};
use unipose9d::io::{Frame, Mask, load_mask};
use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_network;

fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/synth");
    let frame = Frame::load(
        root.join("rgb.png"),
        root.join("depth.png"),
        1.0,
        root.join("intrinsics.json"),
        None,
    )
    .expect("sample frame"); // ok: bench setup
    let base: Vec<Mask> = ["mask_0.png", "mask_1.png"]
        .iter()
        .map(|m| load_mask(root.join(m)).expect("mask")) // ok: bench setup
        .collect();
    let net = golden_network(&ModelConfig::vits14(), 1).expect("golden weights"); // ok: bench setup
    let est = Estimator::from_network(net, EstimatorConfig::default()).expect("estimator"); // ok: bench setup
    let mut g = c.benchmark_group("estimate_vits14_paper");
    g.sample_size(10);
    for n in [1usize, 4, 16] {
        let masks: Vec<Mask> = (0..n).map(|i| base[i % 2].clone()).collect();
        let t = std::time::Instant::now();
        let out = est.estimate(&frame, &masks);
        let wall = t.elapsed().as_secs_f64();
        if let Some(Ok(e)) = out.first() {
            eprintln!(
                "{n} objects: {wall:.3} s per frame, {:.3} s per object, {:.2} objects/s; \
                 object 0 stages {:?}",
                wall / n as f64,
                n as f64 / wall,
                e.timings
            );
        }
        g.bench_function(format!("{n}_objects"), |b| {
            b.iter(|| est.estimate(&frame, &masks))
        });
    }
    g.finish();
    if let Some(m) = peak_rss_mib() {
        eprintln!("peak RSS {m:.0} MiB");
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
