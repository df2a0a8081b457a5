//! Synthetic generator throughput: one 640×480 scene (render + sensor model), and the full write
//! path (render + PNG encoding) per scene.

use criterion::{Criterion, criterion_group, criterion_main};
use unipose9d::tools::synth::{SynthConfig, generate, generate_scene};

fn bench(c: &mut Criterion) {
    let cfg = SynthConfig::default();
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    let mut i = 0usize;
    g.bench_function("render_scene_640x480", |b| {
        b.iter(|| {
            i += 1;
            generate_scene(&cfg, 1, i)
        })
    });
    let dir = std::env::temp_dir().join("unipose9d-bench-synth");
    g.bench_function("generate_and_write_1_scene_640x480", |b| {
        b.iter(|| generate(&dir, 1, 1, &cfg))
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
