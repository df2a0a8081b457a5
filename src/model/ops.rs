//! Primitive tensor operations of the network, each behind one small function.
//!
//! Every module of the network calls these instead of candle's ops directly. Which implementation
//! runs is the [`Kernels`] value the network was built with (`KernelConfig` and `Precision` in
//! the configuration, no process-wide switch): the fast CPU kernels of [`super::kernels`]
//! (vectorized LayerNorm, erf GELU, softmax, fused attention, im2col convolution, packed Linear
//! in f32 or, in the bf16 tier, bf16 on AMX / AVX512-BF16) or candle's own ops (same math, for
//! side-by-side benchmarks and cross-checks). A Linear carries its choice in its
//! [`LinearWeight`]; the other ops take it as their first argument.
//! Semantics are fixed by CONVENTIONS §3: LayerNorm with the configured epsilon (1e-6), exact erf GELU,
//! softmax over the last dim, and a 3×3 convolution with padding 1 and bias.

use std::sync::Arc;

use candle_core::{D, DType, Result, Tensor};

pub use super::kernels::Act;
pub use super::kernels::select::{KernelConfig, Kernels, MatmulPath};
use super::kernels::{
    self,
    bf16::PackedBf16,
    packed::{PackedMatrix, PanelLayout},
};

/// Smallest input width whose Linear runs in bf16 in the bf16 tier (narrower layers, such as
/// the PointNet's 3-wide first layers and the NOCS head's `x_t` columns, stay f32).
pub const BF16_MIN_K: usize = 32;
/// Smallest output width whose Linear runs in bf16 (the box head's 3 outputs and the log-std's
/// one stay f32).
pub const BF16_MIN_N: usize = 16;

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

/// A Linear layer's weight `[out, in]` (PyTorch layout), held once, with the [`Kernels`] it
/// runs on.
///
/// With the fast kernels and packed Linear chosen, an `f32` CPU tensor is packed for the Linear
/// kernel ([`PackedMatrix`]; in the bf16 tier, for layers of at least [`BF16_MIN_K`] inputs and
/// [`BF16_MIN_N`] outputs on a CPU with a bf16 path, converted to bf16 [`PackedBf16`]) and the
/// tensor is dropped, so the process holds one copy of every weight. Otherwise it keeps the
/// tensor. [`LinearWeight::to_tensor`] rebuilds the tensor when needed. Cloning shares the data.
#[derive(Clone, Debug)]
pub struct LinearWeight {
    repr: Arc<WeightRepr>,
    kernels: Kernels,
}

#[derive(Debug)]
enum WeightRepr {
    Packed(PackedMatrix),
    Bf16(PackedBf16),
    Plain(Tensor),
}

impl LinearWeight {
    /// From `w` `[out, in]`, held as `kernels` chooses.
    pub fn new(w: Tensor, kernels: &Kernels) -> Result<Self> {
        let (n, k) = w.dims2()?;
        if kernels.packed() && w.dtype() == DType::F32 && w.device().is_cpu() {
            let rows = w.flatten_all()?.to_vec1::<f32>()?;
            let repr = if kernels.matmul() != MatmulPath::F32 && k >= BF16_MIN_K && n >= BF16_MIN_N
            {
                let w = PackedBf16::from_rows(&rows, n, k);
                WeightRepr::Bf16(if kernels.matmul() == MatmulPath::Emulated {
                    w.with_f32_copy(PanelLayout::for_isa(kernels.isa()))
                } else {
                    w
                })
            } else {
                let layout = PanelLayout::for_isa(kernels.isa());
                WeightRepr::Packed(PackedMatrix::from_rows_in(&rows, n, k, layout))
            };
            return Ok(Self::from_repr(repr, kernels));
        }
        Ok(Self::from_repr(WeightRepr::Plain(w), kernels))
    }

    fn from_repr(repr: WeightRepr, kernels: &Kernels) -> Self {
        LinearWeight {
            repr: Arc::new(repr),
            kernels: *kernels,
        }
    }

    /// The kernels this layer runs on.
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }

    /// What this layer's product runs on: the bf16 path when its weight is held in bf16, else
    /// [`MatmulPath::F32`].
    pub fn path(&self) -> MatmulPath {
        match &*self.repr {
            WeightRepr::Bf16(_) => self.kernels.matmul(),
            _ => MatmulPath::F32,
        }
    }

    /// `(out, in)`.
    pub fn dims(&self) -> (usize, usize) {
        match &*self.repr {
            WeightRepr::Packed(p) => (p.n(), p.k()),
            WeightRepr::Bf16(p) => (p.n(), p.k()),
            WeightRepr::Plain(t) => {
                let d = t.dims();
                (d[0], d[1])
            }
        }
    }

    /// The weight as a tensor `[out, in]` (a copy when packed; bf16-rounded values when held in
    /// bf16).
    pub fn to_tensor(&self) -> Result<Tensor> {
        let dev = &candle_core::Device::Cpu;
        match &*self.repr {
            WeightRepr::Packed(p) => Tensor::from_vec(p.to_rows(), (p.n(), p.k()), dev),
            WeightRepr::Bf16(p) => Tensor::from_vec(p.to_rows(), (p.n(), p.k()), dev),
            WeightRepr::Plain(t) => Ok(t.clone()),
        }
    }

    /// Input columns `[start, start + len)` (the part of the layer that sees one block of the
    /// input, CONVENTIONS §6 split first layers), held as the kernels choose for that width (columns of
    /// a bf16 weight keep their bf16-rounded values).
    pub fn columns(&self, start: usize, len: usize) -> Result<Self> {
        let (n, k) = self.dims();
        if start + len > k {
            candle_core::bail!("columns {start}+{len} past the weight's {k} inputs")
        }
        let rows = match &*self.repr {
            WeightRepr::Packed(p) => p.columns_to_rows(start, len),
            WeightRepr::Bf16(p) => p.columns_to_rows(start, len),
            WeightRepr::Plain(t) => {
                let part = t.narrow(1, start, len)?.contiguous()?;
                return Ok(Self::from_repr(WeightRepr::Plain(part), &self.kernels));
            }
        };
        let dev = &candle_core::Device::Cpu;
        Self::new(Tensor::from_vec(rows, (n, len), dev)?, &self.kernels)
    }
}

/// The packed `f32` form of a weight, for callers that run the packed kernel on their own
/// slices (the PointNet's fused neighbourhood chain) on the ISA of [`LinearWeight::kernels`]:
/// `Some` only when the weight's kernels held it packed in `f32` (not for candle ops or a
/// bf16-held weight, which those callers leave to [`linear_fused`]).
pub fn packed_f32(w: &LinearWeight) -> Option<&PackedMatrix> {
    match &*w.repr {
        WeightRepr::Packed(p) => Some(p),
        _ => None,
    }
}

/// The bf16 form of a weight and the path its kernels chose, for callers that run the bf16
/// kernel on their own slices (the fused ResLayer chains): `Some` only when the weight is held
/// in bf16.
pub fn packed_bf16(w: &LinearWeight) -> Option<(&PackedBf16, MatmulPath)> {
    match &*w.repr {
        WeightRepr::Bf16(p) => Some((p, w.kernels.matmul())),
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
    let k = &w.kernels;
    let all_f32 = [Some(x), b, residual]
        .into_iter()
        .flatten()
        .all(|t| t.dtype() == DType::F32 && t.device().is_cpu());
    match &*w.repr {
        WeightRepr::Packed(p) if all_f32 => {
            return kernels::linear_packed(k.isa(), x, p, b, residual, act);
        }
        WeightRepr::Bf16(p) if all_f32 => {
            return kernels::linear_bf16(k.matmul(), k.isa(), x, p, b, residual, act);
        }
        _ => {}
    }
    let wt = w.to_tensor()?;
    if k.fast() {
        let isa = k.isa();
        return match (residual, act) {
            (Some(r), Act::None) => kernels::linear_residual(x, &wt, b, r),
            (Some(r), Act::Relu) => kernels::linear_residual(x, &wt, b, r)?.relu(),
            (Some(r), Act::Gelu) => {
                kernels::gelu_erf(isa, &kernels::linear_residual(x, &wt, b, r)?)
            }
            (None, Act::None) => kernels::linear(isa, x, &wt, b, false),
            (None, Act::Relu) => kernels::linear(isa, x, &wt, b, true),
            (None, Act::Gelu) => kernels::linear_gelu(isa, x, &wt, b),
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
pub fn layer_norm(
    k: &Kernels,
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    eps: f64,
) -> Result<Tensor> {
    if k.fast() {
        kernels::layer_norm(k.isa(), x, weight, bias, eps as f32)
    } else {
        candle_nn::ops::layer_norm(&x.contiguous()?, weight, bias, eps as f32)
    }
}

/// Exact GELU: `0.5 x (1 + erf(x / √2))` (`torch.nn.GELU()` default).
pub fn gelu_erf(k: &Kernels, x: &Tensor) -> Result<Tensor> {
    if k.fast() {
        kernels::gelu_erf(k.isa(), x)
    } else {
        x.gelu_erf()
    }
}

/// Softmax over the last dimension.
pub fn softmax_last_dim(k: &Kernels, x: &Tensor) -> Result<Tensor> {
    if k.fast() {
        kernels::softmax_last_dim(k.isa(), x)
    } else {
        candle_nn::ops::softmax_last_dim(&x.contiguous()?)
    }
}

/// Multi-head self-attention core from the fused qkv projection `[B, L, 3D]` (rows q, k, v,
/// heads contiguous): `softmax(q kᵀ/√(D/H)) v`, heads concatenated, `[B, L, D]`.
pub fn attention(k: &Kernels, qkv: &Tensor, num_heads: usize) -> Result<Tensor> {
    if k.fast() {
        return kernels::attention(k.isa(), qkv, num_heads);
    }
    let (b, n, c3) = qkv.dims3()?;
    let c = c3 / 3;
    let h = num_heads;
    let hd = c / h;
    let qkv = qkv.reshape((b, n, 3, h, hd))?.permute((2, 0, 3, 1, 4))?;
    let scale = 1.0 / (hd as f64).sqrt();
    let q = (qkv.get(0)?.contiguous()? * scale)?;
    let kt = qkv.get(1)?.contiguous()?;
    let v = qkv.get(2)?.contiguous()?;
    let attn = candle_nn::ops::softmax_last_dim(&q.matmul(&kt.t()?)?)?;
    attn.matmul(&v)?.transpose(1, 2)?.reshape((b, n, c))
}

/// ReLU.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    x.relu()
}

/// 2-D convolution, stride 1, the given zero padding, plus bias: `x` `[B, Cin, H, W]`, `w`
/// `[Cout, Cin, kh, kw]`, `b` `[Cout]`.
pub fn conv2d(k: &Kernels, x: &Tensor, w: &Tensor, b: &Tensor, padding: usize) -> Result<Tensor> {
    if k.fast() {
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
