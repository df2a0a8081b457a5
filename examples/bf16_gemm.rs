//! The network's large Linear shapes on the f32 packed kernel and on the bf16 tier's paths
//! (AVX512-BF16 `vdpbf16ps`, AMX `tdpbf16ps`, where this CPU has them): median milliseconds and
//! GFLOP/s per shape, one line each, in the order of `benches/torch_bf16_kernels.py` (the same
//! shapes in torch f32 and torch bf16 autocast). Paths run interleaved, round by round, so all see
//! the same machine noise.
//!
//! `RAYON_NUM_THREADS=2 cargo run --release --features tools --example bf16_gemm` (under
//! `/tmp/quiet.sh` when the machine is shared).
use std::time::Instant;

use unipose9d::model::MatmulPath;
use unipose9d::model::kernels::best_isa;
use unipose9d::model::kernels::bf16::{PackedBf16, matmul_bf16};
use unipose9d::model::kernels::packed::{self, Epilogue};

/// `(name, m, n, k)`: the paper config's Linear layers (ViT-S/14 at 224 px, N = 1024, T = 2048).
pub const SHAPES: &[(&str, usize, usize, usize)] = &[
    ("vit.qkv", 257, 1152, 384),
    ("vit.proj", 257, 384, 384),
    ("vit.fc1", 257, 1536, 384),
    ("vit.fc2", 257, 384, 1536),
    ("vit.patch_embed", 256, 384, 588),
    ("pointnet.radius_fc2 (chunk)", 4096, 128, 128),
    ("pointnet.fuse0", 1024, 256, 384),
    ("pair.split_point", 1024, 2048, 1024),
    ("pair.layer", 2048, 512, 512),
    ("nocs.layer", 2048, 512, 512),
    ("box.layer0", 2048, 256, 512),
];

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let isa = best_isa();
    let paths: Vec<MatmulPath> = [MatmulPath::Avx512Bf16, MatmulPath::Amx]
        .into_iter()
        .filter(|p| p.supported())
        .collect();
    println!(
        "threads {}, isa {isa:?}, bf16 paths {:?}",
        rayon::current_num_threads(),
        paths.iter().map(|p| p.name()).collect::<Vec<_>>()
    );
    println!(
        "{:28} {:>6} {:>6} {:>6} {:>10} {:>10} {:>10}",
        "shape", "m", "n", "k", "f32 ms", "bf16 ms", "path"
    );
    for &(name, m, n, k) in SHAPES {
        let x: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 1000) as f32 * 2e-3 - 1.0)
            .collect();
        let w: Vec<f32> = (0..n * k)
            .map(|i| ((i * 104729) % 1000) as f32 * 2e-3 - 1.0)
            .collect();
        let p32 = packed::PackedMatrix::from_rows(&w, n, k);
        let p16 = PackedBf16::from_rows(&w, n, k);
        let mut y = vec![0f32; m * n];
        let ep = Epilogue::default();
        let mut times = vec![Vec::new(); 1 + paths.len()];
        for _ in 0..25 {
            let t = Instant::now();
            packed::matmul_fused(isa, &x, m, &p32, &mut y, &ep);
            times[0].push(t.elapsed().as_secs_f64());
            for (i, &path) in paths.iter().enumerate() {
                let t = Instant::now();
                matmul_bf16(path, isa, &x, m, &p16, &mut y, &ep);
                times[1 + i].push(t.elapsed().as_secs_f64());
            }
        }
        let gflop = 2.0 * (m * n * k) as f64 * 1e-9;
        let f32_ms = median(times[0].clone()) * 1e3;
        for (i, &path) in paths.iter().enumerate() {
            let ms = median(times[1 + i].clone()) * 1e3;
            println!(
                "{name:28} {m:>6} {n:>6} {k:>6} {f32_ms:>10.3} {ms:>10.3} {:>10}  ({:.0} / {:.0} GFLOP/s)",
                path.name(),
                gflop / f32_ms * 1e3,
                gflop / ms * 1e3
            );
        }
    }
}
