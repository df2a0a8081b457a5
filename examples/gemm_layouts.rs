//! Which operand layout makes the `gemm` crate fastest for the network's Linear shapes
//! (developer experiment for issue 3): y[m, n] = x[m, k] · W, W stored as torch's [n, k]
//! (read transposed) or pre-transposed to [k, n]. `cargo run --release --example gemm_layouts`.
use std::time::Instant;

fn run(m: usize, n: usize, k: usize, transposed_store: bool, reps: usize) -> f64 {
    let x: Vec<f32> = (0..m * k)
        .map(|i| ((i * 7919) % 1000) as f32 * 1e-3)
        .collect();
    let w: Vec<f32> = (0..n * k)
        .map(|i| ((i * 104729) % 1000) as f32 * 1e-3)
        .collect();
    let wt: Vec<f32> = {
        let mut t = vec![0f32; n * k];
        for r in 0..n {
            for c in 0..k {
                t[c * n + r] = w[r * k + c];
            }
        }
        t
    };
    let mut y = vec![0f32; m * n];
    let par = gemm::Parallelism::Rayon(rayon::current_num_threads());
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t0 = Instant::now();
        // SAFETY: x is m×k, w and wt hold n·k elements, y is m×n, all alive and unaliased; the
        // strides below address exactly those ranges.
        unsafe {
            if transposed_store {
                // rhs[p, j] = wt[p * n + j]: row stride n, col stride 1.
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
                    wt.as_ptr(),
                    1,
                    n as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    par,
                );
            } else {
                // rhs[p, j] = w[j * k + p]: row stride 1, col stride k.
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
        best = best.min(t0.elapsed().as_secs_f64());
    }
    2.0 * (m * n * k) as f64 / best / 1e9
}

fn main() {
    for &(m, n, k) in &[
        (257, 1152, 384),
        (257, 1536, 384),
        (257, 384, 1536),
        (257, 384, 384),
        (4096, 128, 128),
        (2048, 128, 256),
    ] {
        let a = run(m, n, k, false, 30);
        let b = run(m, n, k, true, 30);
        println!(
            "m={m:5} n={n:5} k={k:5}: W[n,k] (torch) {a:6.1} GFLOP/s   W^T[k,n] {b:6.1} GFLOP/s"
        );
    }
}
