//! Developer timing of single network stages on golden weights (the DINOv2 backbone at 224 px
//! , the box head at T = 2048 and the PointNet at N = 1024), median of `REPEATS` runs, in a local pool of `THREADS` threads:
//! `cargo run --release --features tools --example stage_times -- THREADS REPEATS [f32|bf16]
//! [dinov2,box_head,pointnet]`.
use std::time::Instant;

use candle_core::{Device, Module, Tensor};
use unipose9d::model::golden_init::golden_network_with;
use unipose9d::model::kernels::select::{KernelConfig, Kernels};
use unipose9d::model::{ModelConfig, Precision};

fn median(mut f: impl FnMut(), repeats: usize) -> f64 {
    f();
    let mut ts: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ts.sort_by(f64::total_cmp);
    ts[ts.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let threads: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(2);
    let repeats: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(11);
    let precision = match args.get(3).map(String::as_str) {
        Some("bf16") => Precision::Bf16,
        _ => Precision::F32,
    };
    let stages = args.get(4).cloned().unwrap_or("dinov2,box_head".into());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let cfg = ModelConfig::vits14();
    let k = Kernels::new(&KernelConfig::default(), precision);
    let net = golden_network_with(&cfg, 1, &k)?;
    let dev = Device::Cpu;
    let crop = Tensor::randn(0f32, 1.0, (1, 3, 224, 224), &dev)?;
    let pf = Tensor::randn(0f32, 1.0, (2048, cfg.pair_dim), &dev)?;
    // 1024 points in a 20 cm cube 0.6 m in front of the camera.
    let pts = ((Tensor::rand(0f32, 1.0, (1024, 3), &dev)? * 0.2)? + 0.5)?;
    let mut out = Vec::new();
    pool.install(|| {
        for s in stages.split(',') {
            let ms = match s {
                "dinov2" => median(
                    || {
                        std::hint::black_box(net.visual.backbone.forward_tokens(&crop).unwrap());
                    },
                    repeats,
                ),
                "box_head" => median(
                    || {
                        std::hint::black_box(net.box_head.forward(&pf).unwrap());
                    },
                    repeats * 4,
                ),
                "pointnet" => median(
                    || {
                        std::hint::black_box(net.pointnet.forward_stages(&pts).unwrap());
                    },
                    repeats,
                ),
                _ => continue,
            };
            out.push(format!("\"{s}\": {ms:.2}"));
        }
    });
    println!("engine {precision:?} {threads} {{{}}}", out.join(", "));
    Ok(())
}
