//! Row kernels on `f32` slices: LayerNorm, softmax, GELU and ReLU. Each has a per-ISA build
//! (see [`super::simd`]); the public tensor functions in [`super`] split the work over rayon.

use super::simd::{LANES, exp_f32, gelu_erf_f32, multiversion};

/// Rows per rayon task for the elementwise kernels (keeps tasks around 16 K elements).
pub(crate) const ELEMS_PER_TASK: usize = 1 << 14;

// ------------------------------------------------------------------------------ LayerNorm

/// Two-pass LayerNorm of one row, statistics accumulated in f64:
/// `mean = Σx/n`, `var = Σ(x−mean)²/n` (biased, like torch), `rstd = 1/√(var+eps)`, then
/// `x̂ = (x − mean)·rstd` in f64, `y = x̂·w + b` in f32.
#[inline(always)]
fn layer_norm_row_body(x: &[f32], w: &[f32], b: &[f32], eps: f32, y: &mut [f32]) {
    let n = x.len();
    const L: usize = 8;
    let mut acc = [0f64; L];
    let chunks = x.chunks_exact(L);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..L {
            acc[i] += c[i] as f64;
        }
    }
    let mut sum: f64 = acc.iter().sum();
    for v in rest {
        sum += *v as f64;
    }
    let mean = sum / n as f64;
    let mut acc = [0f64; L];
    let chunks = x.chunks_exact(L);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..L {
            let d = c[i] as f64 - mean;
            acc[i] = d.mul_add(d, acc[i]);
        }
    }
    let mut ss: f64 = acc.iter().sum();
    for v in rest {
        let d = *v as f64 - mean;
        ss = d.mul_add(d, ss);
    }
    let var = ss / n as f64;
    let rstd = 1.0 / (var + eps as f64).sqrt();
    // x − mean in f64 so that a large mean costs no accuracy; the affine step in f32.
    for (((y, x), w), b) in y.iter_mut().zip(x).zip(w).zip(b) {
        let xn = ((*x as f64 - mean) * rstd) as f32;
        *y = xn.mul_add(*w, *b);
    }
}

#[inline(always)]
fn layer_norm_rows_body(x: &[f32], w: &[f32], b: &[f32], eps: f32, y: &mut [f32]) {
    let d = w.len();
    for (xr, yr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
        layer_norm_row_body(xr, w, b, eps, yr);
    }
}

multiversion!(
    /// LayerNorm of every row of `x` (row length `w.len()`) into `y`.
    pub(crate) fn layer_norm_rows(x: &[f32], w: &[f32], b: &[f32], eps: f32, y: &mut [f32]) => layer_norm_rows_body
);

// ------------------------------------------------------------------------------ softmax

/// Numerically stable softmax of one row in place: `e^(x−max) / Σ e^(x−max)`. NaN anywhere in
/// the row makes the whole row NaN (as in torch).
#[inline(always)]
fn softmax_row_body(row: &mut [f32]) {
    let mut m = [f32::NEG_INFINITY; LANES];
    let mut chunks = row.chunks_exact(LANES);
    for c in &mut chunks {
        for i in 0..LANES {
            m[i] = if c[i] > m[i] { c[i] } else { m[i] };
        }
    }
    let mut max = f32::NEG_INFINITY;
    for v in m.iter().chain(chunks.remainder()) {
        max = if *v > max { *v } else { max };
    }
    let mut s = [0f32; LANES];
    let mut chunks = row.chunks_exact_mut(LANES);
    for c in &mut chunks {
        for i in 0..LANES {
            let e = exp_f32(c[i] - max);
            c[i] = e;
            s[i] += e;
        }
    }
    let mut tail = 0f32;
    for v in chunks.into_remainder() {
        let e = exp_f32(*v - max);
        *v = e;
        tail += e;
    }
    // Pairwise lane reduction.
    let mut width = LANES / 2;
    while width > 0 {
        for i in 0..width {
            s[i] += s[i + width];
        }
        width /= 2;
    }
    let inv = 1.0 / (s[0] + tail);
    for v in row.iter_mut() {
        *v *= inv;
    }
}

#[inline(always)]
fn softmax_rows_body(x: &mut [f32], d: usize) {
    for r in x.chunks_exact_mut(d) {
        softmax_row_body(r);
    }
}

multiversion!(
    /// Softmax of every row (length `d`) of `x`, in place.
    pub(crate) fn softmax_rows(x: &mut [f32], d: usize) => softmax_rows_body
);

// ------------------------------------------------------------------------------ elementwise

#[inline(always)]
fn gelu_body(x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y = gelu_erf_f32(*x);
    }
}

multiversion!(
    /// `y = gelu_erf(x)` elementwise.
    pub(crate) fn gelu_slice(x: &[f32], y: &mut [f32]) => gelu_body
);

#[inline(always)]
fn gelu_inplace_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = gelu_erf_f32(*v);
    }
}

multiversion!(
    /// `x = gelu_erf(x)` elementwise, in place.
    pub(crate) fn gelu_inplace(x: &mut [f32]) => gelu_inplace_body
);

#[inline(always)]
fn relu_inplace_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        // NaN stays NaN (torch's relu propagates NaN).
        *v = if *v < 0.0 { 0.0 } else { *v };
    }
}

multiversion!(
    /// [`relu_inplace_body`] compiled for each instruction set (its AVX2 build goes unused:
    /// [`relu_inplace`] sends AVX2 to [`relu_avx2`]).
    fn relu_inplace_mv(x: &mut [f32]) => relu_inplace_body
);

/// `x = max(x, 0)` elementwise, in place; NaN stays NaN, −0.0 stays −0.0. AVX2 runs
/// [`relu_avx2`] (full stores), every other ISA the portable select.
pub(crate) fn relu_inplace(isa: super::simd::Isa, x: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if isa == super::simd::Isa::Avx2 && isa.supported() {
        // SAFETY: the CPU supports AVX2 + FMA (checked just above).
        return unsafe { relu_avx2(x) };
    }
    relu_inplace_mv(isa, x)
}

/// ReLU with explicit `vmaxps(0, x)`: it returns `x` unless `0 > x`, the same select as
/// [`relu_inplace_body`] (NaN and −0.0 kept), bitwise. The portable select is a store of zero
/// where `x < 0`, which LLVM emits for AVX2 as `vmaskmovps` masked stores; those are microcoded
/// on AMD Zen: on a Zen 3 core the portable loop took 0.51 ns per element and this one 0.09
/// (rows of 32, in L1), and in a profile the masked stores held 32 % of the Linear epilogue's
/// samples (42 % with the instruction after them, where their samples skid).
/// (AVX-512 masks its stores with `k` registers, which are not slow; it keeps the portable code.)
///
/// # Safety
/// The CPU supports AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn relu_avx2(x: &mut [f32]) {
    use std::arch::x86_64::{_mm256_loadu_ps, _mm256_max_ps, _mm256_setzero_ps, _mm256_storeu_ps};
    let zero = _mm256_setzero_ps();
    let mut chunks = x.chunks_exact_mut(8);
    for c in &mut chunks {
        // SAFETY: `c` is 8 contiguous f32 (unaligned loads and stores).
        unsafe {
            let v = _mm256_loadu_ps(c.as_ptr());
            _mm256_storeu_ps(c.as_mut_ptr(), _mm256_max_ps(zero, v));
        }
    }
    relu_inplace_body(chunks.into_remainder());
}

/// `o = res + (o + b)` elementwise (a Linear's epilogue, torch's order).
#[inline(always)]
fn residual_bias_body(o: &mut [f32], res: &[f32], b: &[f32]) {
    for ((o, x), y) in o.iter_mut().zip(res).zip(b) {
        *o = x + (*o + y);
    }
}

/// `o += x` elementwise.
#[inline(always)]
fn add_body(o: &mut [f32], x: &[f32]) {
    for (o, x) in o.iter_mut().zip(x) {
        *o += x;
    }
}

/// A block of an output matrix that one task owns: rows of stride `n` starting at `ptr`.
pub(crate) struct BlockRows {
    ptr: *mut f32,
    n: usize,
}

impl BlockRows {
    /// # Safety
    /// For every `(r, c0, c1)` later passed to [`BlockRows::row`], `ptr + r·n + c0 .. c1` must be
    /// valid, written by nobody else while this value lives.
    pub(crate) unsafe fn new(ptr: *mut f32, n: usize) -> Self {
        BlockRows { ptr, n }
    }

    #[inline(always)]
    fn row(&mut self, r: usize, (c0, c1): (usize, usize)) -> &mut [f32] {
        // SAFETY: the constructor's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(r * self.n + c0), c1 - c0) }
    }
}

/// A Linear's epilogue on rows `r0..r1`, columns `c0..c1` of `out`: `residual + (o + bias)`
/// (each part optional), then the activation, one pass per row; the same operations per element
/// as [`relu_inplace`] and [`gelu_inplace`] for the activation.
#[inline(always)]
fn finish_block_body(
    out: &mut BlockRows,
    rows: (usize, usize),
    cols: (usize, usize),
    parts: (Option<&[f32]>, Option<&[f32]>),
    act: super::Act,
) {
    finish_block_with(out, rows, cols, parts, act, relu_inplace_body)
}

/// [`finish_block_body`] with the ReLU given (the AVX2 build passes [`relu_avx2`]).
#[inline(always)]
fn finish_block_with(
    out: &mut BlockRows,
    (r0, r1): (usize, usize),
    (c0, c1): (usize, usize),
    (residual, bias): (Option<&[f32]>, Option<&[f32]>),
    act: super::Act,
    relu: impl Fn(&mut [f32]),
) {
    let n = out.n;
    for r in r0..r1 {
        let o = out.row(r, (c0, c1));
        let span = r * n + c0..r * n + c1;
        match (residual, bias) {
            (Some(res), Some(b)) => residual_bias_body(o, &res[span], &b[c0..c1]),
            (Some(res), None) => add_body(o, &res[span]),
            (None, Some(b)) => add_body(o, &b[c0..c1]),
            (None, None) => {}
        }
        match act {
            super::Act::Relu => relu(o),
            super::Act::Gelu => gelu_inplace_body(o),
            super::Act::None => {}
        }
    }
}

multiversion!(
    /// [`finish_block_body`] compiled for each instruction set (one dispatch per block; its AVX2
    /// build goes unused: [`finish_block`] sends AVX2 to [`finish_block_avx2`]).
    fn finish_block_mv(
        out: &mut BlockRows,
        rows: (usize, usize),
        cols: (usize, usize),
        parts: (Option<&[f32]>, Option<&[f32]>),
        act: super::Act,
    ) => finish_block_body
);

/// A Linear's epilogue on a block ([`finish_block_body`]), for `isa`; on AVX2 its ReLU is
/// [`relu_avx2`].
pub(crate) fn finish_block(
    isa: super::simd::Isa,
    out: &mut BlockRows,
    rows: (usize, usize),
    cols: (usize, usize),
    parts: (Option<&[f32]>, Option<&[f32]>),
    act: super::Act,
) {
    #[cfg(target_arch = "x86_64")]
    if isa == super::simd::Isa::Avx2 && isa.supported() {
        // SAFETY: the CPU supports AVX2 + FMA (checked just above).
        return unsafe { finish_block_avx2(out, rows, cols, parts, act) };
    }
    finish_block_mv(isa, out, rows, cols, parts, act)
}

/// [`finish_block_body`] compiled for AVX2 + FMA with [`relu_avx2`].
///
/// # Safety
/// The CPU supports AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn finish_block_avx2(
    out: &mut BlockRows,
    rows: (usize, usize),
    cols: (usize, usize),
    parts: (Option<&[f32]>, Option<&[f32]>),
    act: super::Act,
) {
    // SAFETY: this function's own features (AVX2 + FMA) are the ones `relu_avx2` needs.
    finish_block_with(out, rows, cols, parts, act, |o| unsafe { relu_avx2(o) })
}
