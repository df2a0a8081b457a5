//! The network's Linear shapes on three kernels (developer experiment for issue 3):
//! `y[m, n] = x[m, k] · Wᵀ` by the `gemm` crate with W in torch's layout `[n, k]` (read
//! transposed), by the `gemm` crate with W pre-transposed to `[k, n]`, and by our packed-weight
//! kernel (`model::kernels::packed`). Rounds are interleaved so all three see the same machine
//! noise; each prints its best. `RAYON_NUM_THREADS=2 cargo run --release --features tools --example packed_gemm`.
use std::time::Instant;

use unipose9d::model::kernels::{best_isa, packed};

/// `y = x · rhs` through the `gemm` crate, `rhs[p, j]` at `rhs[p·rs + j·cs]`.
fn gemm_crate(x: &[f32], rhs: &[f32], (rs, cs): (usize, usize), y: &mut [f32], mnk: [usize; 3]) {
    let [m, n, k] = mnk;
    let par = gemm::Parallelism::Rayon(rayon::current_num_threads());
    // SAFETY: x is m×k, rhs holds n·k elements addressed by (rs, cs), y is m×n, all alive and
    // unaliased.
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
            rhs.as_ptr(),
            cs as isize,
            rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

fn time(mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

fn main() {
    let isa = best_isa();
    for &(m, n, k) in &[
        (257, 1152, 384),
        (257, 1536, 384),
        (257, 384, 1536),
        (257, 384, 384),
        (256, 384, 588),
        (2048, 512, 512),
        (2048, 512, 2051),
        (2048, 128, 512),
        (4096, 128, 128),
        (1024, 2048, 1024),
    ] {
        let x: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 1000) as f32 * 1e-3)
            .collect();
        let w: Vec<f32> = (0..n * k)
            .map(|i| ((i * 104729) % 1000) as f32 * 1e-3)
            .collect();
        let mut wt = vec![0f32; n * k];
        for r in 0..n {
            for c in 0..k {
                wt[c * n + r] = w[r * k + c];
            }
        }
        let p = packed::PackedMatrix::from_rows(&w, n, k);
        let mut y = vec![0f32; m * n];
        let mut best = [f64::INFINITY; 3];
        for _ in 0..40 {
            best[0] = best[0].min(time(|| gemm_crate(&x, &w, (1, k), &mut y, [m, n, k])));
            best[1] = best[1].min(time(|| gemm_crate(&x, &wt, (n, 1), &mut y, [m, n, k])));
            best[2] = best[2].min(time(|| packed::matmul(isa, &x, m, &p, &mut y, false)));
        }
        let gf = |s: f64| 2.0 * (m * n * k) as f64 / s / 1e9;
        println!(
            "m={m:5} n={n:5} k={k:5}: gemm W[n,k] {:6.1}  gemm Wᵀ[k,n] {:6.1}  packed {:6.1} GFLOP/s",
            gf(best[0]),
            gf(best[1]),
            gf(best[2])
        );
    }
}
