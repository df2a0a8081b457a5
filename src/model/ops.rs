//! Primitive tensor operations of the network, each behind one small function.
//!
//! Every module of the network calls these instead of candle's ops directly, so the fast CPU kernels
//! (`model::kernels`) can replace candle's implementations in one place. Semantics are fixed by SPEC
//! §3: LayerNorm with the configured epsilon (1e-6), exact erf GELU, softmax over the last dim, and a
//! 3×3 convolution with padding 1 and bias.

use candle_core::{D, Result, Tensor};

/// `x · wᵀ + b` for `x` of shape `[..., in]`, `w` `[out, in]` (PyTorch layout), `b` `[out]`.
pub fn linear(x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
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

/// LayerNorm over the last dimension (biased variance, like `torch.nn.LayerNorm`).
pub fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    candle_nn::ops::layer_norm(&x.contiguous()?, weight, bias, eps as f32)
}

/// Exact GELU: `0.5 x (1 + erf(x / √2))` (`torch.nn.GELU()` default).
pub fn gelu_erf(x: &Tensor) -> Result<Tensor> {
    x.gelu_erf()
}

/// Softmax over the last dimension.
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    candle_nn::ops::softmax_last_dim(&x.contiguous()?)
}

/// ReLU.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    x.relu()
}

/// 2-D convolution, stride 1, the given zero padding, plus bias: `x` `[B, Cin, H, W]`, `w`
/// `[Cout, Cin, kh, kw]`, `b` `[Cout]`.
pub fn conv2d(x: &Tensor, w: &Tensor, b: &Tensor, padding: usize) -> Result<Tensor> {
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
