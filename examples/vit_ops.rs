//! Developer per-op timing of one DINOv2-S/14 block at 224 px (257 tokens) on golden weights:
//! LayerNorm, qkv, attention, proj (+ residual), fc1 (+ GELU), fc2 (+ residual), the patch
//! embedding, the position-embedding interpolation, the visual branch's tail (W_v on 1024 points,
//! the refine conv, sampling then W_v against `VisualBranch::project`, the sampling alone), the
//! 12 blocks alone and the whole backbone;
//! median (and minimum) of `REPEATS` runs in a local pool of `THREADS`:
//! `cargo run --release --features tools --example vit_ops -- THREADS REPEATS [OP]`.
use std::time::Instant;

use candle_core::{Device, Tensor};
use unipose9d::model::golden_init::golden_network_with;
use unipose9d::model::kernels::select::{KernelConfig, Kernels};
use unipose9d::model::ops::{self, Act};
use unipose9d::model::{ModelConfig, Precision};

/// Median and minimum wall time in ms of `repeats` calls of `f`, after one warm-up call.
fn median(mut f: impl FnMut(), repeats: usize) -> (f64, f64) {
    f();
    let mut ts = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        f();
        ts.push(1e3 * start.elapsed().as_secs_f64());
    }
    ts.sort_by(f64::total_cmp);
    (ts[ts.len() / 2], ts[0])
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let threads: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(2);
    let repeats: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(21);
    let only = args.next();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let cfg = ModelConfig::vits14();
    let k = Kernels::new(&KernelConfig::default(), Precision::F32);
    let net = golden_network_with(&cfg, 1, &k)?;
    let vit = &net.visual.backbone;
    let blk = &vit.blocks[0];
    let dev = Device::Cpu;
    let crop = Tensor::randn(0f32, 1.0, (1, 3, 224, 224), &dev)?;
    let x = Tensor::randn(0f32, 1.0, (1, 257, 384), &dev)?;
    let h = ops::layer_norm(&k, &x, &blk.norm1.weight, &blk.norm1.bias, 1e-6)?;
    let qkv = ops::linear(&h, &blk.attn.qkv.weight, Some(&blk.attn.qkv.bias))?;
    let a = ops::attention(&k, &qkv, 6)?;
    let f = ops::linear_gelu(&h, &blk.mlp.fc1.weight, Some(&blk.mlp.fc1.bias))?;
    let mut rows: Vec<(String, (f64, f64))> = Vec::new();
    pool.install(|| {
        let mut t = |name: &str, f: &mut dyn FnMut()| {
            if only.as_ref().is_some_and(|o| o != name) {
                return;
            }
            let ms = median(f, repeats);
            rows.push((name.to_string(), ms));
        };
        t("layer_norm", &mut || {
            std::hint::black_box(
                ops::layer_norm(&k, &x, &blk.norm1.weight, &blk.norm1.bias, 1e-6).unwrap(),
            );
        });
        t("qkv", &mut || {
            std::hint::black_box(
                ops::linear(&h, &blk.attn.qkv.weight, Some(&blk.attn.qkv.bias)).unwrap(),
            );
        });
        t("attention", &mut || {
            std::hint::black_box(ops::attention(&k, &qkv, 6).unwrap());
        });
        t("proj+res", &mut || {
            let p = &blk.attn.proj;
            std::hint::black_box(ops::linear_residual(&a, &p.weight, Some(&p.bias), &x).unwrap());
        });
        t("fc1", &mut || {
            let p = &blk.mlp.fc1;
            std::hint::black_box(
                ops::linear_fused(&h, &p.weight, Some(&p.bias), None, Act::None).unwrap(),
            );
        });
        t("fc1+gelu", &mut || {
            let p = &blk.mlp.fc1;
            std::hint::black_box(ops::linear_gelu(&h, &p.weight, Some(&p.bias)).unwrap());
        });
        t("fc2+res", &mut || {
            let p = &blk.mlp.fc2;
            std::hint::black_box(ops::linear_residual(&f, &p.weight, Some(&p.bias), &x).unwrap());
        });
        t("block", &mut || {
            std::hint::black_box(candle_core::Module::forward(blk, &x).unwrap());
        });
        t("patch_embed", &mut || {
            std::hint::black_box(vit.patch_embed.forward(&crop).unwrap());
        });
        t("pos_embed", &mut || {
            std::hint::black_box(
                vit.interpolate_pos_encoding(cfg.grid(), cfg.grid())
                    .unwrap(),
            );
        });
        t("12 blocks", &mut || {
            let mut y = x.clone();
            for b in &vit.blocks {
                y = candle_core::Module::forward(b, &y).unwrap();
            }
            std::hint::black_box(y);
        });
        let sampled = Tensor::randn(0f32, 1.0, (1024, 384), &dev).unwrap();
        t("W_v", &mut || {
            std::hint::black_box(net.visual.proj.forward(&sampled).unwrap());
        });
        let grid = Tensor::randn(0f32, 1.0, (1, 384, 16, 16), &dev).unwrap();
        t("refine conv", &mut || {
            std::hint::black_box(net.visual.refine_conv.forward(&grid).unwrap());
        });
        let refined = Tensor::randn(0f32, 1.0, (384, 16, 16), &dev).unwrap();
        let gxy: Vec<[f32; 2]> = (0..1024)
            .map(|i| [(i % 31) as f32 * 0.5, (i % 29) as f32 * 0.5])
            .collect();
        t("sample+W_v", &mut || {
            let s = net.visual.sample(&refined, &gxy).unwrap();
            std::hint::black_box(net.visual.proj.forward(&s).unwrap());
        });
        t("project", &mut || {
            std::hint::black_box(net.visual.project(&refined, &gxy).unwrap());
        });
        t("sample", &mut || {
            std::hint::black_box(net.visual.sample(&refined, &gxy).unwrap());
        });
        t("backbone", &mut || {
            std::hint::black_box(vit.forward_tokens(&crop).unwrap());
        });
    });
    let per_block: f64 = rows
        .iter()
        .filter(|(n, _)| {
            [
                "layer_norm",
                "qkv",
                "attention",
                "proj+res",
                "fc1+gelu",
                "fc2+res",
            ]
            .contains(&n.as_str())
        })
        .map(|(n, (ms, _))| if n == "layer_norm" { 2.0 * ms } else { *ms })
        .sum();
    println!("threads {threads}");
    for (n, (ms, min)) in &rows {
        println!(
            "{n:12} {ms:8.3} ms (min {min:7.3})   ×12 = {:7.2}",
            ms * 12.0
        );
    }
    println!(
        "sum of ops per block {per_block:.3} ms, ×12 = {:.2}",
        per_block * 12.0
    );
    Ok(())
}
