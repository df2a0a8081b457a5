//! Primitive tensor operations of the network, each behind one small function.
//!
//! Every module of the network calls these instead of candle's ops directly. By default they run
//! the fast CPU kernels of [`super::kernels`] (vectorized LayerNorm, erf GELU, softmax, fused
//! attention, im2col convolution, fused Linear + ReLU); [`set_fast_kernels`]`(false)` switches the
//! process back to candle's own ops (same math, for side-by-side benchmarks and cross-checks).
//! Semantics are fixed by CONVENTIONS §3: LayerNorm with the configured epsilon (1e-6), exact erf GELU,
//! softmax over the last dim, and a 3×3 convolution with padding 1 and bias.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use candle_core::{D, DType, Result, Tensor};

pub use super::kernels::Act;
use super::kernels::{self, packed::PackedMatrix};

static FAST: AtomicBool = AtomicBool::new(true);

/// Chooses the fast kernels (`true`, the default) or candle's own ops for the whole process.
pub fn set_fast_kernels(on: bool) {
    FAST.store(on, Ordering::Relaxed);
}

/// Whether the fast kernels are in use.
pub fn fast_kernels() -> bool {
    FAST.load(Ordering::Relaxed)
}

fn candle_linear(x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
    let dims = x.dims();
    let k = dims[dims.len() - 1];
    let rows = x.elem_count() / k.max(1);
    let x2 = x.reshape((rows, k))?;
    let y = x2.matmul(&w.t()?)?;
    let y = match b {
        Some(b) => y.broadcast_add(b)?,
        None => y,
    };
    let mut out_dims = dims.to_vec();
    let last = out_dims.len() - 1;
    out_dims[last] = w.dim(0)?;
    y.reshape(out_dims)
}

/// Whether Linear weights are packed for our kernel (default) or kept as tensors for the `gemm`
/// crate: `UNIPOSE9D_PACKED=0` chooses the latter (for side-by-side benchmarks).
fn packing_enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("UNIPOSE9D_PACKED").map_or(true, |v| v != "0"))
}

/// A Linear layer's weight `[out, in]` (PyTorch layout), held once.
///
/// Built while the fast kernels are on ([`set_fast_kernels`], the default) from an `f32` CPU
/// tensor, it is packed for the Linear kernel ([`PackedMatrix`]) and the tensor is
/// dropped, so the process holds one copy of every weight. Otherwise (candle ops chosen, or
/// another dtype or device) it keeps the tensor. Either form computes the same function in either
/// mode: [`LinearWeight::to_tensor`] rebuilds the tensor for candle's ops when needed. Cloning
/// shares the data.
#[derive(Clone, Debug)]
pub struct LinearWeight(Arc<WeightRepr>);

#[derive(Debug)]
enum WeightRepr {
    Packed(PackedMatrix),
    Plain(Tensor),
}

impl LinearWeight {
    /// From `w` `[out, in]`: packed when the fast kernels are on and `w` is `f32` on the CPU.
    pub fn new(w: Tensor) -> Result<Self> {
        let (n, k) = w.dims2()?;
        if fast_kernels() && packing_enabled() && w.dtype() == DType::F32 && w.device().is_cpu() {
            let rows = w.flatten_all()?.to_vec1::<f32>()?;
            return Ok(LinearWeight(Arc::new(WeightRepr::Packed(
                PackedMatrix::from_rows(&rows, n, k),
            ))));
        }
        Ok(Self::plain(w))
    }

    /// Keeps `w` `[out, in]` as a tensor (never packed).
    fn plain(w: Tensor) -> Self {
        LinearWeight(Arc::new(WeightRepr::Plain(w)))
    }

    /// `(out, in)`.
    pub fn dims(&self) -> (usize, usize) {
        match &*self.0 {
            WeightRepr::Packed(p) => (p.n(), p.k()),
            WeightRepr::Plain(t) => {
                let d = t.dims();
                (d[0], d[1])
            }
        }
    }

    /// The weight as a tensor `[out, in]` (a copy when packed).
    pub fn to_tensor(&self) -> Result<Tensor> {
        match &*self.0 {
            WeightRepr::Packed(p) => {
                Tensor::from_vec(p.to_rows(), (p.n(), p.k()), &candle_core::Device::Cpu)
            }
            WeightRepr::Plain(t) => Ok(t.clone()),
        }
    }

    /// Input columns `[start, start + len)` (the part of the layer that sees one block of the
    /// input, CONVENTIONS §6 split first layers), in the same form as `self`.
    pub fn columns(&self, start: usize, len: usize) -> Result<Self> {
        let (n, k) = self.dims();
        if start + len > k {
            candle_core::bail!("columns {start}+{len} past the weight's {k} inputs")
        }
        match &*self.0 {
            WeightRepr::Packed(p) => Ok(LinearWeight(Arc::new(WeightRepr::Packed(
                PackedMatrix::from_rows(&p.columns_to_rows(start, len), n, len),
            )))),
            WeightRepr::Plain(t) => Ok(Self::plain(t.narrow(1, start, len)?.contiguous()?)),
        }
    }
}

/// The packed `f32` form of a weight, for callers that run the packed kernel on their own
/// slices (the PointNet's fused neighbourhood chain): `Some` only while the fast kernels are on
/// and the weight is held packed.
pub fn packed_f32(w: &LinearWeight) -> Option<&PackedMatrix> {
    match &*w.0 {
        WeightRepr::Packed(p) if fast_kernels() => Some(p),
        _ => None,
    }
}

/// `act(residual + (x · wᵀ + b))`, each part optional (one fused pass in the fast path).
pub fn linear_fused(
    x: &Tensor,
    w: &LinearWeight,
    b: Option<&Tensor>,
    residual: Option<&Tensor>,
    act: Act,
) -> Result<Tensor> {
    if fast_kernels()
        && let WeightRepr::Packed(p) = &*w.0
    {
        let all_f32 = [Some(x), b, residual]
            .into_iter()
            .flatten()
            .all(|t| t.dtype() == DType::F32 && t.device().is_cpu());
        if all_f32 {
            return kernels::linear_packed(x, p, b, residual, act);
        }
    }
    let wt = w.to_tensor()?;
    if fast_kernels() {
        return match (residual, act) {
            (Some(r), Act::None) => kernels::linear_residual(x, &wt, b, r),
            (Some(r), Act::Relu) => kernels::linear_residual(x, &wt, b, r)?.relu(),
            (Some(r), Act::Gelu) => kernels::gelu_erf(&kernels::linear_residual(x, &wt, b, r)?),
            (None, Act::None) => kernels::linear(x, &wt, b, false),
            (None, Act::Relu) => kernels::linear(x, &wt, b, true),
            (None, Act::Gelu) => kernels::linear_gelu(x, &wt, b),
        };
    }
    let y = candle_linear(x, &wt, b)?;
    let y = match residual {
        Some(r) => (r + y)?,
        None => y,
    };
    match act {
        Act::None => Ok(y),
        Act::Relu => y.relu(),
        Act::Gelu => y.gelu_erf(),
    }
}

/// `x · wᵀ + b` for `x` of shape `[..., in]`, `w` `[out, in]` (PyTorch layout), `b` `[out]`.
pub fn linear(x: &Tensor, w: &LinearWeight, b: Option<&Tensor>) -> Result<Tensor> {
    linear_fused(x, w, b, None, Act::None)
}

/// `residual + x · wᵀ + b` (fused into the gemm in the fast path).
pub fn linear_residual(
    x: &Tensor,
    w: &LinearWeight,
    b: Option<&Tensor>,
    residual: &Tensor,
) -> Result<Tensor> {
    linear_fused(x, w, b, Some(residual), Act::None)
}

/// `gelu_erf(x · wᵀ + b)` (fused in the fast path).
pub fn linear_gelu(x: &Tensor, w: &LinearWeight, b: Option<&Tensor>) -> Result<Tensor> {
    linear_fused(x, w, b, None, Act::Gelu)
}

/// `relu(x · wᵀ + b)` (fused in the fast path).
pub fn linear_relu(x: &Tensor, w: &LinearWeight, b: Option<&Tensor>) -> Result<Tensor> {
    linear_fused(x, w, b, None, Act::Relu)
}

/// LayerNorm over the last dimension (biased variance, like `torch.nn.LayerNorm`).
pub fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    if fast_kernels() {
        kernels::layer_norm(x, weight, bias, eps as f32)
    } else {
        candle_nn::ops::layer_norm(&x.contiguous()?, weight, bias, eps as f32)
    }
}

/// Exact GELU: `0.5 x (1 + erf(x / √2))` (`torch.nn.GELU()` default).
pub fn gelu_erf(x: &Tensor) -> Result<Tensor> {
    if fast_kernels() {
        kernels::gelu_erf(x)
    } else {
        x.gelu_erf()
    }
}

/// Softmax over the last dimension.
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    if fast_kernels() {
        kernels::softmax_last_dim(x)
    } else {
        candle_nn::ops::softmax_last_dim(&x.contiguous()?)
    }
}

/// Multi-head self-attention core from the fused qkv projection `[B, L, 3D]` (rows q, k, v,
/// heads contiguous): `softmax(q kᵀ/√(D/H)) v`, heads concatenated, `[B, L, D]`.
pub fn attention(qkv: &Tensor, num_heads: usize) -> Result<Tensor> {
    if fast_kernels() {
        return kernels::attention(qkv, num_heads);
    }
    let (b, n, c3) = qkv.dims3()?;
    let c = c3 / 3;
    let h = num_heads;
    let hd = c / h;
    let qkv = qkv.reshape((b, n, 3, h, hd))?.permute((2, 0, 3, 1, 4))?;
    let scale = 1.0 / (hd as f64).sqrt();
    let q = (qkv.get(0)?.contiguous()? * scale)?;
    let k = qkv.get(1)?.contiguous()?;
    let v = qkv.get(2)?.contiguous()?;
    let attn = softmax_last_dim(&q.matmul(&k.t()?)?)?;
    attn.matmul(&v)?.transpose(1, 2)?.reshape((b, n, c))
}

/// ReLU.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    x.relu()
}

/// 2-D convolution, stride 1, the given zero padding, plus bias: `x` `[B, Cin, H, W]`, `w`
/// `[Cout, Cin, kh, kw]`, `b` `[Cout]`.
pub fn conv2d(x: &Tensor, w: &Tensor, b: &Tensor, padding: usize) -> Result<Tensor> {
    if fast_kernels() {
        return kernels::conv2d(x, w, Some(b), padding);
    }
    let y = x.conv2d(w, padding, 1, 1, 1)?;
    let c = b.dim(0)?;
    y.broadcast_add(&b.reshape((1, c, 1, 1))?)
}

/// Max over dimension `dim`.
pub fn max_over(x: &Tensor, dim: usize) -> Result<Tensor> {
    x.max(dim)
}

/// Log-softmax over the last dimension.
pub fn log_softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    candle_nn::ops::log_softmax(x, D::Minus1)
}
