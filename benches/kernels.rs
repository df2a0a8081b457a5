//! candle's op vs `unipose9d::model::kernels` at the network's shapes (ViT-S/14 at 224 px,
//! refine conv on the 16×16 grid, pair-head Linear at T = 2048). Compare with
//! `benches/torch_kernels.py` run in the same session:
//!
//! ```text
//! RAYON_NUM_THREADS=2 cargo bench --features tools --bench kernels
//! ```

use std::hint::black_box;

use candle_core::{Device, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use unipose9d::model::kernels::{self, best_isa};

fn rand(dims: &[usize], scale: f64) -> Tensor {
    (Tensor::rand(-1f32, 1f32, dims, &Device::Cpu).unwrap() * scale).unwrap()
}

fn layer_norm(c: &mut Criterion) {
    let x = rand(&[257, 384], 2.0);
    let w = rand(&[384], 1.0);
    let b = rand(&[384], 1.0);
    let mut g = c.benchmark_group("layer_norm_257x384");
    g.bench_function("candle", |bn| {
        bn.iter(|| candle_nn::ops::layer_norm(black_box(&x), &w, &b, 1e-6).unwrap())
    });
    g.bench_function("kernel", |bn| {
        bn.iter(|| kernels::layer_norm(best_isa(), black_box(&x), &w, &b, 1e-6).unwrap())
    });
    g.finish();
}

fn gelu(c: &mut Criterion) {
    let x = rand(&[257, 1536], 4.0);
    let mut g = c.benchmark_group("gelu_erf_257x1536");
    g.bench_function("candle", |bn| bn.iter(|| black_box(&x).gelu_erf().unwrap()));
    g.bench_function("kernel", |bn| {
        bn.iter(|| kernels::gelu_erf(best_isa(), black_box(&x)).unwrap())
    });
    g.finish();
}

fn softmax(c: &mut Criterion) {
    let x = rand(&[6, 257, 257], 8.0);
    let mut g = c.benchmark_group("softmax_6x257x257");
    g.bench_function("candle", |bn| {
        bn.iter(|| candle_nn::ops::softmax_last_dim(black_box(&x)).unwrap())
    });
    g.bench_function("kernel", |bn| {
        bn.iter(|| kernels::softmax_last_dim(best_isa(), black_box(&x)).unwrap())
    });
    g.finish();
}

fn attention(c: &mut Criterion) {
    let qkv = rand(&[1, 257, 3 * 384], 2.0);
    let mut g = c.benchmark_group("attention_1x257x384_h6");
    g.bench_function("candle", |bn| {
        bn.iter(|| kernels::attention_reference(black_box(&qkv), 6).unwrap())
    });
    g.bench_function("kernel", |bn| {
        bn.iter(|| kernels::attention(best_isa(), black_box(&qkv), 6).unwrap())
    });
    g.finish();
}

fn conv(c: &mut Criterion) {
    let x = rand(&[1, 384, 16, 16], 1.0);
    let w = rand(&[384, 384, 3, 3], 0.02);
    let b = rand(&[384], 0.1);
    let b4 = b.reshape((1, 384, 1, 1)).unwrap();
    let mut g = c.benchmark_group("conv3x3_384_16x16");
    g.sample_size(20);
    g.bench_function("candle", |bn| {
        bn.iter(|| {
            black_box(&x)
                .conv2d(&w, 1, 1, 1, 1)
                .unwrap()
                .broadcast_add(&b4)
                .unwrap()
        })
    });
    g.bench_function("kernel", |bn| {
        bn.iter(|| kernels::conv2d(black_box(&x), &w, Some(&b), 1).unwrap())
    });
    g.finish();
}

fn linear(c: &mut Criterion) {
    let x = rand(&[2048, 2051], 1.0);
    let w = rand(&[512, 2051], 0.02);
    let b = rand(&[512], 0.1);
    let lin = candle_nn::Linear::new(w.clone(), Some(b.clone()));
    let mut g = c.benchmark_group("linear_relu_2048x2051x512");
    g.sample_size(20);
    g.bench_function("candle", |bn| {
        use candle_core::Module;
        bn.iter(|| lin.forward(black_box(&x)).unwrap().relu().unwrap())
    });
    g.bench_function("kernel", |bn| {
        bn.iter(|| kernels::linear(best_isa(), black_box(&x), &w, Some(&b), true).unwrap())
    });
    g.finish();
}

/// Plain candle matmul throughput (what `gemm` delivers through candle), to compare with torch's.
fn matmul(c: &mut Criterion) {
    let a = rand(&[1024, 1024], 1.0);
    let bm = rand(&[1024, 1024], 1.0);
    let mut g = c.benchmark_group("matmul_1024_f32");
    g.sample_size(20);
    g.bench_function("candle", |bn| {
        bn.iter(|| black_box(&a).matmul(&bm).unwrap())
    });
    g.finish();
}

criterion_group!(
    benches, layer_norm, gelu, softmax, attention, conv, linear, matmul
);
criterion_main!(benches);
