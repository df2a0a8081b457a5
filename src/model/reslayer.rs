//! ResLayer, the residual MLP block of the geometric branch and the heads (CONVENTIONS §5, CPPF++):
//! `out = fc2(relu(fc1(x))) + (fc0(x) if d_in ≠ d_out else x)`, no activation after the sum.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::ops::{self, Kernels, LinearWeight};

/// A linear layer in PyTorch layout (`weight` `[out, in]`, `bias` `[out]`), applied with
/// [`ops::linear`]. The weight is held once, packed for the Linear kernel ([`LinearWeight`]).
#[derive(Clone, Debug)]
pub struct Lin {
    pub weight: LinearWeight,
    pub bias: Tensor,
}

impl Lin {
    /// Loads `weight` `[d_out, d_in]` and `bias` `[d_out]` under `vb`.
    pub fn new(vb: VarBuilder, d_in: usize, d_out: usize, k: &Kernels) -> Result<Self> {
        Self::new_scaled(vb, d_in, d_out, None, k)
    }

    /// As [`Lin::new`], with the output rows (and bias) multiplied by `gamma` `[d_out]` before
    /// packing when given: a Linear followed by a per-channel scale (LayerScale), as one Linear.
    pub fn new_scaled(
        vb: VarBuilder,
        d_in: usize,
        d_out: usize,
        gamma: Option<&Tensor>,
        k: &Kernels,
    ) -> Result<Self> {
        let mut weight = vb.get((d_out, d_in), "weight")?;
        let mut bias = vb.get(d_out, "bias")?;
        if let Some(g) = gamma {
            weight = weight.broadcast_mul(&g.reshape((d_out, 1))?)?;
            bias = (&bias * g)?;
        }
        Ok(Lin {
            weight: LinearWeight::new(weight, k)?,
            bias,
        })
    }

    /// The columns `[start, start + len)` of the weight (no bias): the part of the layer that sees
    /// one block of the input (CONVENTIONS §6, split first layers).
    pub fn columns(&self, start: usize, len: usize) -> Result<LinearWeight> {
        self.weight.columns(start, len)
    }
    /// `x wᵀ + b`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        ops::linear(x, &self.weight, Some(&self.bias))
    }
}

/// `out = fc2(relu(fc1(x))) + (fc0(x) if d_in ≠ d_out else x)` (CONVENTIONS §5).
#[derive(Clone, Debug)]
pub struct ResLayer {
    pub fc0: Option<Lin>,
    pub fc1: Lin,
    pub fc2: Lin,
    pub d_in: usize,
    pub d_out: usize,
}

impl ResLayer {
    /// Loads `fc1`, `fc2` and (only when `d_in ≠ d_out`) `fc0` under `vb`.
    pub fn new(vb: VarBuilder, d_in: usize, d_out: usize, k: &Kernels) -> Result<Self> {
        let fc0 = if d_in != d_out {
            Some(Lin::new(vb.pp("fc0"), d_in, d_out, k)?)
        } else {
            None
        };
        Ok(ResLayer {
            fc0,
            fc1: Lin::new(vb.pp("fc1"), d_in, d_out, k)?,
            fc2: Lin::new(vb.pp("fc2"), d_out, d_out, k)?,
            d_in,
            d_out,
        })
    }

    /// Finishes the layer from precomputed pre-activations: `h1 = fc1(x)` and `skip` = `fc0(x)`
    /// (or `x` itself when the widths match). Used by the split first layer of the NOCS head.
    pub fn finish(&self, h1: &Tensor, skip: &Tensor) -> Result<Tensor> {
        self.finish_activated(&ops::relu(h1)?, skip)
    }

    /// As [`ResLayer::finish`] from `relu(fc1(x))`.
    pub fn finish_activated(&self, a1: &Tensor, skip: &Tensor) -> Result<Tensor> {
        ops::linear_residual(a1, &self.fc2.weight, Some(&self.fc2.bias), skip)
    }
}

impl Module for ResLayer {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let a1 = ops::linear_relu(x, &self.fc1.weight, Some(&self.fc1.bias))?;
        match &self.fc0 {
            Some(fc0) => self.finish_activated(&a1, &fc0.forward(x)?),
            None => self.finish_activated(&a1, x),
        }
    }
}

/// A chain of ResLayers `dims[0] → dims[1] → …` at `vb.pp(0)`, `vb.pp(1)`, ….
pub fn res_chain(
    vb: VarBuilder,
    d_in: usize,
    dims: &[usize],
    k: &Kernels,
) -> Result<Vec<ResLayer>> {
    let mut layers = Vec::with_capacity(dims.len());
    let mut a = d_in;
    for (i, &b) in dims.iter().enumerate() {
        layers.push(ResLayer::new(vb.pp(i), a, b, k)?);
        a = b;
    }
    Ok(layers)
}

/// Applies a chain of layers in order.
pub fn forward_chain(layers: &[ResLayer], x: &Tensor) -> Result<Tensor> {
    let mut h = x.clone();
    for l in layers {
        h = l.forward(&h)?;
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use std::collections::HashMap;

    fn t(v: &[f32], shape: &[usize]) -> Tensor {
        Tensor::from_slice(v, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn reslayer_math_by_hand() {
        // 2 → 1 with projection: fc1 = [1, -1] b 0.5, fc2 = [2] b -1, fc0 = [0.5, 0.25] b 1.
        let mut m = HashMap::new();
        m.insert("fc1.weight".to_string(), t(&[1.0, -1.0], &[1, 2]));
        m.insert("fc1.bias".to_string(), t(&[0.5], &[1]));
        m.insert("fc2.weight".to_string(), t(&[2.0], &[1, 1]));
        m.insert("fc2.bias".to_string(), t(&[-1.0], &[1]));
        m.insert("fc0.weight".to_string(), t(&[0.5, 0.25], &[1, 2]));
        m.insert("fc0.bias".to_string(), t(&[1.0], &[1]));
        let vb = VarBuilder::from_tensors(m, DType::F32, &Device::Cpu);
        let l = ResLayer::new(vb, 2, 1, &Kernels::default()).unwrap();
        let x = t(&[3.0, 1.0, 0.0, 4.0], &[2, 2]);
        let y: Vec<f32> = l
            .forward(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        // row 0: h1 = 3 - 1 + 0.5 = 2.5 → fc2 = 4; skip = 1.5 + 0.25 + 1 = 2.75 → 6.75
        // row 1: h1 = -4 + 0.5 = -3.5 → relu 0 → fc2 = -1; skip = 0 + 1 + 1 = 2 → 1
        assert_eq!(y, vec![6.75, 1.0]);
    }

    #[test]
    fn identity_skip_when_widths_match() {
        let mut m = HashMap::new();
        m.insert("fc1.weight".to_string(), t(&[1.0], &[1, 1]));
        m.insert("fc1.bias".to_string(), t(&[0.0], &[1]));
        m.insert("fc2.weight".to_string(), t(&[-1.0], &[1, 1]));
        m.insert("fc2.bias".to_string(), t(&[0.0], &[1]));
        let vb = VarBuilder::from_tensors(m, DType::F32, &Device::Cpu);
        let l = ResLayer::new(vb, 1, 1, &Kernels::default()).unwrap();
        assert!(l.fc0.is_none());
        let y: Vec<f32> = l
            .forward(&t(&[2.0, -3.0], &[2, 1]))
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        // 2 → relu 2 → -2 + 2 = 0; -3 → relu 0 → 0 + -3 = -3 (no activation after the sum)
        assert_eq!(y, vec![0.0, -3.0]);
    }
}
