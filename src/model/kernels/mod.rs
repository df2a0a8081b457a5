//! Fast CPU kernels for the network's hot operations: LayerNorm,
//! exact-erf GELU, softmax, fused ViT attention, 3×3 (k×k) convolution by im2col + gemm, and a
//! fused Linear + bias (+ ReLU).
//!
//! They replace candle's CPU ops, which are 4–20× slower than torch's on this network. Each
//! function takes and returns candle tensors. The fast path needs `f32` tensors on the CPU; other
//! dtypes or devices fall back to candle's own ops (same math), and non-contiguous inputs are made
//! contiguous first. Work is split over rayon (rows, heads, channels); matrix products go through
//! the `gemm` crate (the one candle uses, with its AVX-512 microkernels picked at run time).
//! Elementwise math is vectorized by compiling one branch-free body per instruction set and
//! choosing at run time ([`simd`]), so the same binary runs on AVX2-only and older x86-64 CPUs.
//!
//! Numerics (all `f32` in and out):
//! - [`layer_norm`]: torch's two-pass mean / biased variance, accumulated in **f64**; the affine
//!   normalization `(x − mean)·rstd` in f64, the affine step in f32. Within ~1e-6 relative of
//!   torch (closer to exact than torch when the mean is large).
//! - [`gelu_erf`]: `0.5·x·(1+erf(x/√2))` with `1 + erf` computed as `erfc(−x/√2) = e^(P)`: within
//!   `1.1e-7·|x|` of exact (torch's erf: 1.5e-7), 2 ulp for `x > 0` ([`simd::gelu_erf_f32`]).
//! - [`softmax_last_dim`]: max-subtracted, exp accurate to ~2 ulp, f32 sums in 16 lanes.
//! - [`attention`], [`conv2d`], [`linear`]: f32 gemm (same summation as candle's matmul up to
//!   blocking order).
//! - [`linear_packed`]: the network's Linear layers, on weights packed once at load
//!   ([`packed::PackedMatrix`]) with our own microkernels; each output is one FMA chain from zero,
//!   then `residual + (Σ + bias)` and the activation, bitwise the same on every instruction set.

pub mod bf16;
pub mod packed;
mod rows;
pub mod select;
pub mod simd;

use candle_core::{CpuStorage, DType, Device, Storage, Tensor};
use gemm::Parallelism;
use rayon::prelude::*;

pub use simd::{Isa, best_isa, exp_f32, gelu_erf_f32};

type CResult<T> = candle_core::Result<T>;

// ------------------------------------------------------------------------------ helpers

/// Whether `t` can take the fast path (f32 on the CPU).
fn fast(t: &Tensor) -> bool {
    t.dtype() == DType::F32 && t.device().is_cpu()
}

/// Runs `f` on the contiguous `f32` data of `t` (which must be contiguous, f32, on the CPU).
pub(crate) fn with_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> CResult<R> {
    let (storage, layout) = t.storage_and_layout();
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("kernels: tensor is not contiguous")
    };
    match &*storage {
        Storage::Cpu(CpuStorage::F32(v)) => Ok(f(&v[start..end])),
        _ => candle_core::bail!("kernels: expected an f32 CPU tensor"),
    }
}

fn threads() -> usize {
    rayon::current_num_threads().max(1)
}

fn gemm_par() -> Parallelism {
    match threads() {
        1 => Parallelism::None,
        n => Parallelism::Rayon(n),
    }
}

std::thread_local! {
    /// Each thread's spare f32 buffers for [`with_buffers`].
    static BUFFERS: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` on `N` buffers of at least `len` elements each, taken from this thread's pool and
/// put back after, so a task that runs a chain of layers on its own block of rows does not
/// allocate and zero its activation buffers on every call. The contents are unspecified (a
/// previous task's values): callers write every element they read. Re-entrant (a nested call
/// takes other buffers).
pub(crate) fn with_buffers<const N: usize, R>(len: usize, f: impl FnOnce(&mut [Vec<f32>; N]) -> R) -> R {
    let mut bufs: [Vec<f32>; N] =
        std::array::from_fn(|_| BUFFERS.with(|p| p.borrow_mut().pop()).unwrap_or_default());
    for b in &mut bufs {
        if b.len() < len {
            b.resize(len, 0.0);
        }
    }
    let r = f(&mut bufs);
    BUFFERS.with(|p| p.borrow_mut().extend(bufs));
    r
}

/// Row blocks for `threads` workers: `threads · ⌈m / (threads · max_rows)⌉` blocks (so every
/// worker gets the same number), their starts at `⌊i·m / blocks⌋` rounded to a multiple of
/// `granule`: half-open ranges covering `0..m` in order, none empty, each a multiple of
/// `granule` long but the last, the sizes less than two granules apart. (Fixed-size blocks
/// leave a short last block and a count the workers may not divide: 2048 rows in blocks of 192
/// are ten blocks and one of 128, so one of two workers runs six of them, at least 1088 rows.)
pub(crate) fn balanced_blocks(
    m: usize,
    threads: usize,
    max_rows: usize,
    granule: usize,
) -> Vec<std::ops::Range<usize>> {
    let (threads, max_rows, granule) = (threads.max(1), max_rows.max(1), granule.max(1));
    let blocks = threads * m.div_ceil(threads * max_rows);
    let start = |i: usize| {
        if i >= blocks {
            m
        } else {
            (i * m / blocks) / granule * granule
        }
    };
    (0..blocks)
        .map(|i| start(i)..start(i + 1))
        .filter(|r| !r.is_empty())
        .collect()
}

/// `out` (rows of `width`) cut at `ranges` (in order, contiguous from row 0, as
/// [`balanced_blocks`] gives them): each range with its rows, for one task each.
pub(crate) fn split_rows<'a>(
    out: &'a mut [f32],
    width: usize,
    ranges: &[std::ops::Range<usize>],
) -> Vec<(std::ops::Range<usize>, &'a mut [f32])> {
    let mut parts = Vec::with_capacity(ranges.len());
    let mut rest = out;
    for r in ranges {
        let (part, tail) = std::mem::take(&mut rest).split_at_mut(r.len() * width);
        parts.push((r.clone(), part));
        rest = tail;
    }
    parts
}

/// A raw output pointer shared by rayon tasks that write disjoint parts of one buffer.
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: the pointer is only used to write disjoint regions, one task each, while the owning
// buffer outlives the parallel loop (see each use).
unsafe impl Send for SendPtr {}
// SAFETY: as above.
unsafe impl Sync for SendPtr {}

/// Row-major f32 matrix product through `gemm`:
/// `dst[i, j] (+)= scale · Σ_p lhs[i, p] · rhs[p, j]`, with explicit row/column strides.
///
/// # Safety
/// The pointers must be valid for every index the shapes and strides reach, and `dst` must not
/// overlap the inputs or be written concurrently elsewhere in the addressed elements.
#[allow(clippy::too_many_arguments)]
unsafe fn sgemm(
    (m, n, k): (usize, usize, usize),
    dst: *mut f32,
    dst_rs: usize,
    (lhs, lhs_rs, lhs_cs): (*const f32, usize, usize),
    (rhs, rhs_rs, rhs_cs): (*const f32, usize, usize),
    accumulate: bool,
    scale: f32,
    par: Parallelism,
) {
    // SAFETY: forwarded from the caller's contract; gemm reads lhs/rhs and writes dst only at
    // the strided positions of the given shapes.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs,
            lhs_cs as isize,
            lhs_rs as isize,
            rhs,
            rhs_cs as isize,
            rhs_rs as isize,
            if accumulate { 1.0 } else { 0.0 },
            scale,
            false,
            false,
            false,
            par,
        )
    }
}

// ------------------------------------------------------------------------------ LayerNorm

/// LayerNorm over the last dimension with weight and bias (`torch.nn.functional.layer_norm`):
/// `y = (x − mean)/√(var + eps)·weight + bias`, `var` biased. `weight`, `bias`: `[D]`, `D` the
/// last dimension of `x`. Statistics are two-pass, accumulated in f64.
pub fn layer_norm(
    isa: Isa,
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    eps: f32,
) -> CResult<Tensor> {
    let d = x.dim(candle_core::D::Minus1)?;
    if weight.dims1()? != d || bias.dims1()? != d {
        candle_core::bail!(
            "layer_norm: weight {:?} / bias {:?} do not match last dim {d} of {:?}",
            weight.shape(),
            bias.shape(),
            x.shape()
        )
    }
    if !(fast(x) && fast(weight) && fast(bias)) {
        return candle_nn::ops::layer_norm_slow(x, weight, bias, eps);
    }
    let x = x.contiguous()?;
    let (weight, bias) = (weight.contiguous()?, bias.contiguous()?);
    let mut out = vec![0f32; x.elem_count()];
    if let Some(rows_per_task) = rows::ELEMS_PER_TASK.checked_div(d) {
        let rows_per_task = rows_per_task.max(1);
        with_slice(&x, |xs| {
            with_slice(&weight, |w| {
                with_slice(&bias, |b| {
                    xs.par_chunks(rows_per_task * d)
                        .zip(out.par_chunks_mut(rows_per_task * d))
                        .for_each(|(xc, yc)| rows::layer_norm_rows(isa, xc, w, b, eps, yc));
                })
            })
        })???;
    }
    Tensor::from_vec(out, x.shape(), &Device::Cpu)
}

// ------------------------------------------------------------------------------ GELU

/// Exact GELU `0.5·x·(1 + erf(x/√2))` elementwise (torch's `gelu(approximate='none')`).
pub fn gelu_erf(isa: Isa, x: &Tensor) -> CResult<Tensor> {
    if !fast(x) {
        return x.gelu_erf();
    }
    let x = x.contiguous()?;
    let mut out = vec![0f32; x.elem_count()];
    with_slice(&x, |xs| {
        xs.par_chunks(rows::ELEMS_PER_TASK)
            .zip(out.par_chunks_mut(rows::ELEMS_PER_TASK))
            .for_each(|(xc, yc)| rows::gelu_slice(isa, xc, yc));
    })?;
    Tensor::from_vec(out, x.shape(), &Device::Cpu)
}

/// [`gelu_erf`] on a plain slice, in place (single-threaded).
pub fn gelu_erf_inplace(xs: &mut [f32]) {
    rows::gelu_inplace(best_isa(), xs)
}

// ------------------------------------------------------------------------------ softmax

/// Softmax over the last dimension (numerically stable: the row maximum is subtracted first).
pub fn softmax_last_dim(isa: Isa, x: &Tensor) -> CResult<Tensor> {
    if !fast(x) {
        return candle_nn::ops::softmax_last_dim(&x.contiguous()?);
    }
    let d = x.dim(candle_core::D::Minus1)?;
    let x = x.contiguous()?;
    let mut out = with_slice(&x, |xs| xs.to_vec())?;
    if let Some(rows_per_task) = rows::ELEMS_PER_TASK.checked_div(d) {
        let rows_per_task = rows_per_task.max(1);
        out.par_chunks_mut(rows_per_task * d)
            .for_each(|c| rows::softmax_rows(isa, c, d));
    }
    Tensor::from_vec(out, x.shape(), &Device::Cpu)
}

/// [`softmax_last_dim`] on a plain slice of rows of length `d`, in place (single-threaded).
pub fn softmax_rows_inplace(xs: &mut [f32], d: usize) {
    if d > 0 {
        rows::softmax_rows(best_isa(), xs, d)
    }
}

// ------------------------------------------------------------------------------ attention

/// Multi-head self-attention core for a ViT block, fused: `qkv` is the output of the block's
/// `qkv` Linear, `[B, L, 3·D]`, laid out as torch's `reshape(B, L, 3, H, D/H)` (q, then k, then
/// v; heads contiguous inside each). Returns `softmax(q kᵀ / √(D/H)) v` per head, heads
/// concatenated back: `[B, L, D]` (what `(attn @ v).transpose(1, 2).reshape(B, L, D)` gives).
///
/// The products read q, k, v in place through strides (no permute copies); rayon runs one
/// (batch, head) per task.
pub fn attention(isa: Isa, qkv: &Tensor, num_heads: usize) -> CResult<Tensor> {
    let (b, l, d3) = qkv.dims3()?;
    if num_heads == 0 || d3 % (3 * num_heads) != 0 {
        candle_core::bail!("attention: qkv width {d3} is not 3 × heads ({num_heads}) × head dim")
    }
    let d = d3 / 3;
    let dh = d / num_heads;
    let scale = 1.0 / (dh as f32).sqrt();
    if !fast(qkv) {
        return attention_reference(qkv, num_heads);
    }
    let qkv = qkv.contiguous()?;
    let mut out = vec![0f32; b * l * d];
    if l > 0 && dh > 0 {
        let out_ptr = SendPtr(out.as_mut_ptr());
        with_slice(&qkv, |src| {
            (0..b * num_heads).into_par_iter().for_each(|task| {
                let (bi, h) = (task / num_heads, task % num_heads);
                let base = &src[bi * l * d3..(bi + 1) * l * d3];
                let q = base[h * dh..].as_ptr();
                let k = base[d + h * dh..].as_ptr();
                let v = base[2 * d + h * dh..].as_ptr();
                let mut s = vec![0f32; l * l];
                // SAFETY: q, k, v address rows 0..l of a [l, 3d] block with row stride d3 and
                // dh columns from their start, all inside `base`; s is l×l.
                unsafe {
                    sgemm(
                        (l, l, dh),
                        s.as_mut_ptr(),
                        l,
                        (q, d3, 1),
                        (k, 1, d3),
                        false,
                        scale,
                        Parallelism::None,
                    );
                }
                rows::softmax_rows(isa, &mut s, l);
                let o = out_ptr;
                // SAFETY: this task alone writes columns h·dh..(h+1)·dh of rows bi·l..(bi+1)·l
                // of `out` ([b·l, d]), which outlives the parallel loop; v is read as above.
                unsafe {
                    sgemm(
                        (l, dh, l),
                        o.0.add(bi * l * d + h * dh),
                        d,
                        (s.as_ptr(), l, 1),
                        (v, d3, 1),
                        false,
                        1.0,
                        Parallelism::None,
                    );
                }
            });
        })?;
    }
    Tensor::from_vec(out, (b, l, d), &Device::Cpu)
}

/// [`attention`] written with candle ops (the reference the tests and benchmarks compare to).
pub fn attention_reference(qkv: &Tensor, num_heads: usize) -> CResult<Tensor> {
    let (b, l, d3) = qkv.dims3()?;
    let d = d3 / 3;
    let dh = d / num_heads;
    let qkv = qkv
        .reshape((b, l, 3, num_heads, dh))?
        .permute((2, 0, 3, 1, 4))?;
    let q = (qkv.get(0)?.contiguous()? * (1.0 / (dh as f64).sqrt()))?;
    let k = qkv.get(1)?.contiguous()?;
    let v = qkv.get(2)?.contiguous()?;
    let attn = q.matmul(&k.t()?)?;
    let attn = candle_nn::ops::softmax_last_dim(&attn)?;
    attn.matmul(&v)?.transpose(1, 2)?.reshape((b, l, d))
}

// ------------------------------------------------------------------------------ convolution

/// 2-D convolution, stride 1, zero padding `padding`, groups 1, with optional bias, by im2col +
/// gemm. `x`: `[B, C, H, W]`, `weight`: `[O, C, kh, kw]`, `bias`: `[O]`; returns
/// `[B, O, H + 2p − kh + 1, W + 2p − kw + 1]` (torch's `conv2d(x, w, b, padding=p)`).
pub fn conv2d(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    padding: usize,
) -> CResult<Tensor> {
    let (bsz, c, h, w) = x.dims4()?;
    let (o, cw, kh, kw) = weight.dims4()?;
    if cw != c {
        candle_core::bail!("conv2d: input has {c} channels, weight expects {cw}")
    }
    if let Some(bias) = bias
        && bias.dims1()? != o
    {
        candle_core::bail!("conv2d: bias {:?} does not match {o} outputs", bias.shape())
    }
    if h + 2 * padding < kh || w + 2 * padding < kw {
        candle_core::bail!("conv2d: kernel {kh}×{kw} larger than padded input {h}×{w}")
    }
    let all_fast = fast(x) && fast(weight) && bias.is_none_or(fast);
    if !all_fast {
        let y = x.conv2d(weight, padding, 1, 1, 1)?;
        return match bias {
            Some(bias) => y.broadcast_add(&bias.reshape((1, o, 1, 1))?),
            None => Ok(y),
        };
    }
    let (ho, wo) = (h + 2 * padding - kh + 1, w + 2 * padding - kw + 1);
    let (hw, kk) = (ho * wo, c * kh * kw);
    let x = x.contiguous()?;
    let weight = weight.contiguous()?;
    let bias = bias.map(|b| b.contiguous()).transpose()?;
    let mut out = vec![0f32; bsz * o * hw];
    if let Some(bias) = &bias {
        with_slice(bias, |bv| {
            for (chan, v) in out.chunks_exact_mut(hw.max(1)).enumerate() {
                v.fill(bv[chan % o]);
            }
        })?;
    }
    if hw == 0 || o == 0 {
        return Tensor::from_vec(out, (bsz, o, ho, wo), &Device::Cpu);
    }
    let mut cols = vec![0f32; kk * hw];
    with_slice(&x, |xs| {
        with_slice(&weight, |wv| {
            for bi in 0..bsz {
                let img = &xs[bi * c * h * w..(bi + 1) * c * h * w];
                // im2col: row (ci, ky, kx) holds the input shifted by (ky − p, kx − p).
                cols.par_chunks_mut(kh * kw * hw)
                    .enumerate()
                    .for_each(|(ci, rows_c)| {
                        let plane = &img[ci * h * w..(ci + 1) * h * w];
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let row = &mut rows_c[(ky * kw + kx) * hw..][..hw];
                                im2col_row(plane, (h, w), (ho, wo), (ky, kx), padding, row);
                            }
                        }
                    });
                // SAFETY: out[bi] is o×hw, weight o×kk, cols kk×hw, all contiguous row-major
                // and owned for the duration of the call.
                unsafe {
                    sgemm(
                        (o, hw, kk),
                        out[bi * o * hw..].as_mut_ptr(),
                        hw,
                        (wv.as_ptr(), kk, 1),
                        (cols.as_ptr(), hw, 1),
                        bias.is_some(),
                        1.0,
                        gemm_par(),
                    );
                }
            }
        })
    })??;
    Tensor::from_vec(out, (bsz, o, ho, wo), &Device::Cpu)
}

/// One im2col row: `row[oy·wo + ox] = plane[oy + ky − p, ox + kx − p]`, zero outside.
fn im2col_row(
    plane: &[f32],
    (h, w): (usize, usize),
    (ho, wo): (usize, usize),
    (ky, kx): (usize, usize),
    p: usize,
    row: &mut [f32],
) {
    // Valid output columns: 0 ≤ ox + kx − p < w.
    let ox0 = p.saturating_sub(kx);
    let ox1 = (w + p).saturating_sub(kx).min(wo);
    for oy in 0..ho {
        let dst = &mut row[oy * wo..(oy + 1) * wo];
        let iy = (oy + ky) as isize - p as isize;
        if iy < 0 || iy >= h as isize || ox0 >= ox1 {
            dst.fill(0.0);
            continue;
        }
        let src = &plane[iy as usize * w..(iy as usize + 1) * w];
        dst[..ox0].fill(0.0);
        dst[ox0..ox1].copy_from_slice(&src[ox0 + kx - p..ox1 + kx - p]);
        dst[ox1..].fill(0.0);
    }
}

// ------------------------------------------------------------------------------ Linear

/// Fused Linear: `y = x · weightᵀ + bias`, then ReLU if `relu` (torch's `F.linear` [+ `relu`]).
/// `x`: `[…, K]`, `weight`: `[N, K]` (torch layout), `bias`: `[N]`; returns `[…, N]`.
pub fn linear(
    isa: Isa,
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    relu: bool,
) -> CResult<Tensor> {
    let act = if relu { Act::Relu } else { Act::None };
    linear_impl(isa, x, weight, bias, None, act)
}

/// Fused Linear + exact GELU: `gelu_erf(x · weightᵀ + bias)` (the ViT MLP's first layer), in
/// place on the product's buffer (no second tensor).
pub fn linear_gelu(
    isa: Isa,
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
) -> CResult<Tensor> {
    linear_impl(isa, x, weight, bias, None, Act::Gelu)
}

/// The activation applied after a fused Linear.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Act {
    /// None.
    None,
    /// `max(0, ·)`.
    Relu,
    /// Exact erf GELU.
    Gelu,
}

/// Fused residual Linear: `y = residual + x · weightᵀ + bias` (`residual` with the output's
/// shape). The output buffer starts as `residual + bias` and the product is accumulated into it
/// by the gemm, so the sum costs no extra pass (ViT blocks, ResLayers' second layer).
pub fn linear_residual(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    residual: &Tensor,
) -> CResult<Tensor> {
    linear_impl(Isa::Scalar, x, weight, bias, Some(residual), Act::None)
}

fn linear_impl(
    isa: Isa,
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
    act: Act,
) -> CResult<Tensor> {
    let (n, kw) = weight.dims2()?;
    let (k, out_dims) = linear_shapes(x, (n, kw), bias, residual)?;
    let all_fast = fast(x) && fast(weight) && bias.is_none_or(fast) && residual.is_none_or(fast);
    if !all_fast {
        let m = x.elem_count() / k.max(1);
        let y = x.reshape((m, k))?.matmul(&weight.t()?)?;
        let y = match bias {
            Some(bias) => y.broadcast_add(bias)?,
            None => y,
        };
        let y = match act {
            Act::None => y,
            Act::Relu => y.relu()?,
            Act::Gelu => y.gelu_erf()?,
        };
        let y = y.reshape(out_dims)?;
        return match residual {
            Some(r) => r + y,
            None => Ok(y),
        };
    }
    let m = x.elem_count() / k.max(1);
    let x = x.contiguous()?;
    let weight = weight.contiguous()?;
    let (mut out, accumulate) = initial_output(m, n, bias, residual)?;
    if m > 0 && n > 0 && k > 0 {
        with_slice(&x, |xs| {
            with_slice(&weight, |wv| {
                // SAFETY: out is m×n, x m×k, weight n×k (read transposed: rhs[p, j] = w[j, p]),
                // all contiguous and alive for the call.
                unsafe {
                    sgemm(
                        (m, n, k),
                        out.as_mut_ptr(),
                        n,
                        (xs.as_ptr(), k, 1),
                        (wv.as_ptr(), 1, k),
                        accumulate,
                        1.0,
                        gemm_par(),
                    );
                }
            })
        })??;
    }
    activate(isa, &mut out, act);
    Tensor::from_vec(out, out_dims, &Device::Cpu)
}

/// Checks a Linear's shapes (`x` `[…, K]`, weight `[N, K]`, bias `[N]`, residual `[…, N]`);
/// returns `K` and the output dims.
fn linear_shapes(
    x: &Tensor,
    (n, kw): (usize, usize),
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
) -> CResult<(usize, Vec<usize>)> {
    let k = x.dim(candle_core::D::Minus1)?;
    if kw != k {
        candle_core::bail!("linear: input width {k} but weight is {n}×{kw}")
    }
    if let Some(bias) = bias
        && bias.dims1()? != n
    {
        candle_core::bail!("linear: bias {:?} does not match {n} outputs", bias.shape())
    }
    let mut out_dims = x.dims().to_vec();
    if let Some(last) = out_dims.last_mut() {
        *last = n;
    }
    if let Some(r) = residual
        && r.dims() != out_dims.as_slice()
    {
        candle_core::bail!(
            "linear: residual {:?} does not match the output {out_dims:?}",
            r.shape()
        )
    }
    Ok((k, out_dims))
}

/// The buffer a Linear's product is accumulated onto: `residual + bias` (one pass to build it),
/// `residual`, `bias` repeated, or nothing; and whether there is anything to accumulate onto.
fn initial_output(
    m: usize,
    n: usize,
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
) -> CResult<(Vec<f32>, bool)> {
    let bias = bias.map(|b| b.contiguous()).transpose()?;
    let out = match (residual, &bias) {
        (Some(r), Some(b)) => with_slice(&r.contiguous()?, |rv| {
            with_slice(b, |bv| {
                rv.chunks_exact(n.max(1))
                    .flat_map(|row| row.iter().zip(bv).map(|(x, b)| x + b))
                    .collect::<Vec<f32>>()
            })
        })??,
        (Some(r), None) => with_slice(&r.contiguous()?, |rv| rv.to_vec())?,
        (None, Some(b)) => with_slice(b, |bv| bv.repeat(m))?,
        (None, None) => vec![0f32; m * n],
    };
    Ok((out, bias.is_some() || residual.is_some()))
}

/// Applies a fused Linear's activation in place (parallel over chunks).
fn activate(isa: Isa, out: &mut [f32], act: Act) {
    match act {
        Act::None => {}
        Act::Relu => out
            .par_chunks_mut(rows::ELEMS_PER_TASK)
            .for_each(|c| rows::relu_inplace(isa, c)),
        Act::Gelu => out
            .par_chunks_mut(rows::ELEMS_PER_TASK)
            .for_each(|c| rows::gelu_inplace(isa, c)),
    }
}

/// Linear with a packed f32 weight ([`packed::PackedMatrix`], `[N, K]`):
/// `act(residual + x · Wᵀ + bias)` with `act` none / ReLU / GELU as in [`linear`],
/// [`linear_gelu`] and [`linear_residual`]. `x`: `[…, K]` f32 on the CPU.
pub fn linear_packed(
    isa: Isa,
    x: &Tensor,
    weight: &packed::PackedMatrix,
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
    act: Act,
) -> CResult<Tensor> {
    let dims = (weight.n(), weight.k());
    fused_linear(x, dims, bias, residual, act, |xs, m, out, ep| {
        packed::matmul_fused(isa, xs, m, weight, out, ep)
    })
}

/// [`linear_packed`] with a bf16 weight ([`bf16::PackedBf16`]) on the bf16 `path`: `x` rounded
/// to bf16, sums in f32, then the same f32 epilogue.
pub fn linear_bf16(
    path: select::MatmulPath,
    isa: Isa,
    x: &Tensor,
    weight: &bf16::PackedBf16,
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
    act: Act,
) -> CResult<Tensor> {
    let dims = (weight.n(), weight.k());
    fused_linear(x, dims, bias, residual, act, |xs, m, out, ep| {
        bf16::matmul_bf16(path, isa, xs, m, weight, out, ep)
    })
}

/// The tensor side of a fused Linear on a packed weight `(N, K)`: shape checks, contiguous f32
/// slices, then `product(x, m, out, epilogue)`.
fn fused_linear(
    x: &Tensor,
    (n, kw): (usize, usize),
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
    act: Act,
    product: impl Fn(&[f32], usize, &mut [f32], &packed::Epilogue),
) -> CResult<Tensor> {
    let (k, out_dims) = linear_shapes(x, (n, kw), bias, residual)?;
    if !(fast(x) && bias.is_none_or(fast) && residual.is_none_or(fast)) {
        candle_core::bail!("packed linear: needs f32 CPU tensors")
    }
    let m = x.elem_count() / k.max(1);
    let x = x.contiguous()?;
    let bias = bias.map(|b| b.contiguous()).transpose()?;
    let residual = residual.map(|r| r.contiguous()).transpose()?;
    // The product writes every output before it reads any (`accumulate: false`), so the buffer
    // is not zeroed first (zeroing the outputs was 8 % of a bf16 network profile). The elements
    // are viewed as `f32` only to be written; the length is set after.
    let mut buf: Vec<f32> = Vec::with_capacity(m * n);
    // SAFETY: the spare capacity holds m·n elements; every one is written by `product` below
    // before anything reads it (the kernels' contract with `accumulate: false`).
    let out =
        unsafe { std::slice::from_raw_parts_mut(buf.spare_capacity_mut().as_mut_ptr().cast::<f32>(), m * n) };
    // Bias, residual and activation are applied inside the product's cache-resident blocks.
    let run = |xs: &[f32], b: Option<&[f32]>, r: Option<&[f32]>, out: &mut [f32]| {
        let ep = packed::Epilogue {
            accumulate: false,
            bias: b,
            residual: r,
            act,
        };
        product(xs, m, out, &ep)
    };
    with_slice(&x, |xs| match (&bias, &residual) {
        (Some(b), Some(r)) => with_slice(b, |bv| {
            with_slice(r, |rv| run(xs, Some(bv), Some(rv), out))
        })?,
        (Some(b), None) => with_slice(b, |bv| run(xs, Some(bv), None, out)),
        (None, Some(r)) => with_slice(r, |rv| run(xs, None, Some(rv), out)),
        (None, None) => {
            run(xs, None, None, out);
            Ok(())
        }
    })??;
    // SAFETY: the product above wrote all m·n elements (it returns only after every task ran).
    unsafe { buf.set_len(m * n) };
    Tensor::from_vec(buf, out_dims, &Device::Cpu)
}

#[cfg(test)]
mod tests;
