//! Network stage timings on the CPU, to compare with `conformance/bench_torch.py` (same stages,
//! same inputs: the `vits14_224` golden case's crop, points and pixels with golden ViT-S/14
//! weights, base seed 1; T = 2048 pairs).
//!
//! `cargo bench --features cli --bench model` (set `RAYON_NUM_THREADS` / run on 2 cores to match
//! torch's `set_num_threads(2)`). Group `kernels` uses the fast kernels (the default),
//! `kernels_bf16` the bf16 tier (AMX / AVX512-BF16 where the CPU has them), group `candle_ops`
//! the same network on candle's own ops (before/after in one run).

use std::path::Path;

use candle_core::{DType, Device, Module, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use unipose9d::model::golden_init::golden_network_with;
use unipose9d::model::network::{NetworkInputs, roi_scale};
use unipose9d::model::visual::CropWindow;
use unipose9d::model::{KernelConfig, Kernels, ModelConfig, Precision};
use unipose9d::rng::{Rng, seeded};

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("conformance/cases/vits14_224");
    let case = unipose9d::tools::conformance::Case::load(&dir).expect("vits14_224 case");
    let cfg = ModelConfig::vits14();
    let get = |n: &str| case.tensor(n).expect(n).to_dtype(DType::F32).expect(n);
    let crop = get("input.crop");
    let points = get("input.points");
    let uv = get("input.uv");
    let p = &case.spec.params;
    let f = |k: &str| {
        p[k].as_f64()
            .unwrap_or_else(|| p["side"].as_f64().expect("side"))
    };
    let window = CropWindow {
        x0: f("x0"),
        y0: f("y0"),
        side_w: f("side_w"),
        side_h: f("side_h"),
    };
    let n = points.dim(0).expect("N");
    let t = 2048usize;
    let mut rng = seeded(7);
    let mut pairs = Vec::with_capacity(2 * t);
    for _ in 0..t {
        let a = (rng.next_u64() % n as u64) as i64;
        let mut b = (rng.next_u64() % (n as u64 - 1)) as i64;
        if b >= a {
            b += 1;
        }
        pairs.extend([a, b]);
    }
    let pairs = Tensor::from_vec(pairs, (t, 2), &Device::Cpu).expect("pairs");
    let x_t = Tensor::randn(0f32, 1.0, (t, 6), &Device::Cpu).expect("x_t");
    let times: Vec<f32> = (0..t).map(|i| (i % 1000) as f32).collect();
    let inputs = NetworkInputs {
        crop: crop.clone(),
        points: points.clone(),
        uv: uv.clone(),
        window,
        pairs: pairs.clone(),
    };
    let r = roi_scale(&points).expect("r");

    let bf16 = Kernels::new(&KernelConfig::default(), Precision::Bf16);
    let groups = [
        ("kernels", Kernels::default()),
        ("kernels_bf16", bf16),
        ("candle_ops", Kernels::candle()),
    ];
    for (group, kernels) in groups {
        // Each network holds its Linear weights as its kernels want them (packed f32 / bf16).
        let net = golden_network_with(&cfg, 1, &kernels).expect("golden network");
        let enc = net.encode(&inputs).expect("encode");
        let (_, refined, _) = net.visual.grid(&crop).expect("grid");
        let mut g = c.benchmark_group(group);
        g.sample_size(10);
        g.bench_function("dinov2_s14_224", |b| {
            b.iter(|| {
                net.visual
                    .backbone
                    .forward_patch_tokens(&crop)
                    .expect("dino")
            })
        });
        g.bench_function("refine_conv_16x16", |b| {
            let grid = enc
                .visual
                .patch_tokens
                .t()
                .and_then(|x| x.reshape((1, 384, 16, 16)))
                .expect("grid");
            b.iter(|| net.visual.refine_conv.forward(&grid).expect("conv"))
        });
        g.bench_function("visual_refine_sample_proj", |b| {
            b.iter(|| {
                let _ = &refined;
                let grid = enc.visual.patch_tokens.t()?.reshape((1, 384, 16, 16))?;
                let refined = net.visual.refine_conv.forward(&grid)?.squeeze(0)?;
                let uvv: Vec<[f32; 2]> = uv
                    .to_vec2::<f32>()?
                    .into_iter()
                    .map(|r| [r[0], r[1]])
                    .collect();
                let gxy = unipose9d::model::visual::grid_locations(&uvv, window, 16, 16);
                let s = net.visual.sample(&refined, &gxy)?;
                net.visual.proj.forward(&s)
            })
        });
        g.bench_function("pointnet_n1024", |b| {
            b.iter(|| net.pointnet.forward_stages(&points).expect("pointnet"))
        });
        g.bench_function("pair_encoder_t2048", |b| {
            b.iter(|| {
                net.pair_encoder
                    .forward_pairs(&points, &enc.point_feat, &pairs, r)
                    .expect("pairs")
            })
        });
        g.bench_function("box_head_t2048", |b| {
            b.iter(|| net.box_head.forward(&enc.pair_feat).expect("box"))
        });
        g.bench_function("nocs_head_t2048", |b| {
            b.iter(|| {
                net.nocs_head
                    .forward(&enc.pair_feat, &x_t, &times)
                    .expect("nocs")
            })
        });
        let pair_part = net.nocs_head.pair_part(&enc.pair_feat).expect("pair part");
        let time_part = net
            .nocs_head
            .time_part(&[500.0], &Device::Cpu)
            .expect("time part");
        g.bench_function("nocs_head_split_step_t2048", |b| {
            b.iter(|| {
                net.nocs_head
                    .forward_split(&pair_part, &time_part, &x_t)
                    .expect("nocs split")
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
