//! Packed-weight Linear kernel against the `gemm` crate on the network's Linear shapes
//! (developer experiment for issue 3). `cargo run --release --example packed_gemm`.
use std::time::Instant;

use unipose9d::model::kernels::{best_isa, packed};

fn gemm_crate(x: &[f32], w: &[f32], y: &mut [f32], (m, n, k): (usize, usize, usize)) {
    let par = gemm::Parallelism::Rayon(rayon::current_num_threads());
    // SAFETY: x is m×k, w n×k (read transposed), y m×n, all alive and unaliased.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            y.as_mut_ptr(),
            1,
            n as isize,
            false,
            x.as_ptr(),
            1,
            k as isize,
            w.as_ptr(),
            k as isize,
            1,
            0.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

fn best(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut b = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f();
        b = b.min(t.elapsed().as_secs_f64());
    }
    b
}

fn main() {
    if std::env::var_os("CHAIN").is_some() {
        return chain();
    }
    let isa = best_isa();
    for &(m, n, k) in &[
        (257, 1152, 384),
        (257, 1536, 384),
        (257, 384, 1536),
        (257, 384, 384),
        (256, 384, 588),
        (2048, 512, 512),
        (2048, 512, 256),
        (4096, 128, 128),
        (1024, 256, 384),
        (2048, 512, 2051),
        (1024, 2048, 1024),
        (2048, 128, 512),
    ] {
        let x: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 1000) as f32 * 1e-3)
            .collect();
        let w: Vec<f32> = (0..n * k)
            .map(|i| ((i * 104729) % 1000) as f32 * 1e-3)
            .collect();
        let p = packed::PackedMatrix::from_rows(&w, n, k);
        let mut y = vec![0f32; m * n];
        let mut y2 = vec![0f32; m * n];
        let fl = 2.0 * (m * n * k) as f64 / 1e9;
        // Interleaved rounds so that both see the same machine noise; best of all rounds.
        let mcs = [
            (192usize, 128usize),
            (192, 192),
            (192, 256),
            (96, 128),
            (384, 128),
        ];
        let mut a = f64::INFINITY;
        let mut b = [f64::INFINITY; 5];
        for _ in 0..20 {
            a = a.min(best(2, || gemm_crate(&x, &w, &mut y, (m, n, k))));
            for (i, &mc) in mcs.iter().enumerate() {
                b[i] = b[i].min(best(2, || {
                    packed::matmul_blocked(
                        isa,
                        &x,
                        m,
                        &p,
                        &mut y2,
                        &packed::Epilogue::default(),
                        mc,
                    )
                }));
            }
        }
        let err = y
            .iter()
            .zip(&y2)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        print!(
            "m={m:5} n={n:5} k={k:5}: gemm crate {:6.1} GFLOP/s  packed mc=",
            fl / a
        );
        for (i, &mc) in mcs.iter().enumerate() {
            print!(" {mc:?}: {:6.1}", fl / b[i]);
        }
        println!("  (max diff {err:.1e})");
    }
}

/// A chain like the pair encoder's: each product reads the previous one's output and
/// accumulates onto a freshly built bias buffer.
#[allow(dead_code)]
pub fn chain() {
    let isa = best_isa();
    let (m, n) = (2048usize, 512usize);
    let w: Vec<f32> = (0..n * n)
        .map(|i| ((i * 104729) % 1000) as f32 * 2e-6 - 1e-3)
        .collect();
    let p = packed::PackedMatrix::from_rows(&w, n, n);
    let bias: Vec<f32> = (0..n).map(|i| i as f32 * 1e-3).collect();
    let mut x: Vec<f32> = (0..m * n)
        .map(|i| ((i * 7919) % 1000) as f32 * 1e-3)
        .collect();
    for mode in 0..3 {
        let mut ts = vec![];
        for _ in 0..20 {
            let mut out = if mode == 2 {
                vec![0f32; m * n]
            } else {
                bias.repeat(m)
            };
            let t = Instant::now();
            packed::matmul(isa, &x, m, &p, &mut out, mode != 2);
            ts.push(t.elapsed().as_secs_f64());
            if mode >= 1 {
                x = out;
            }
        }
        ts.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let fl = 2.0 * (m * n * n) as f64 / 1e9;
        println!(
            "chain mode {mode}: best {:.1} median {:.1} GFLOP/s",
            fl / ts[0],
            fl / ts[10]
        );
    }
}
