//! ResLayer, the residual MLP block of the geometric branch and the heads (CONVENTIONS §5, CPPF++):
//! `out = fc2(relu(fc1(x))) + (fc0(x) if d_in ≠ d_out else x)`, no activation after the sum.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::kernels::bf16::{self, PackedBf16};
use super::kernels::packed::{self, Epilogue, PackedMatrix};
use super::kernels::{self, Isa};
use super::ops::{self, Act, Kernels, LinearWeight, MatmulPath};

/// Rows per task of [`FusedChain::forward_rows`] (at most; the blocks are evened out over the
/// threads): a block's four activation buffers stay in the core's L2 cache.
const ROW_BLOCK: usize = 192;
/// Largest chain (its weights' bytes) that [`forward_chain`] runs fused over blocks of rows: each
/// task streams every weight once per block, which pays while they stay in a core's L2 cache
/// (the box head's 1.4 MB) and loses to the per-layer split (each thread a share of the panels)
/// when they do not (the NOCS head's 2 MB 512 → 512 layer).
const FUSED_WEIGHT_BYTES: usize = 3 << 19;
/// [`FUSED_WEIGHT_BYTES`] for a chain held all in bf16 on the AMX / AVX512-BF16 kernel: its
/// blocks are fast enough that streaming the weights from L3 once per block costs less than
/// streaming the activations through memory between layers (the pair encoder's four 512 → 512
/// ResLayers, 4 MB).
const FUSED_WEIGHT_BYTES_BF16: usize = 6 << 20;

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

/// Applies a chain of layers in order. With packed weights (f32, or bf16 in the bf16 tier) within
/// the fused chains' weight limit and a 2-D f32 input the chain runs fused over blocks of rows
/// (one task per block, all layers in cache; bitwise the same).
pub fn forward_chain(layers: &[ResLayer], x: &Tensor) -> Result<Tensor> {
    if let (Some(first), Some(last)) = (layers.first(), layers.last())
        && x.dtype() == candle_core::DType::F32
        && x.device().is_cpu()
        && x.rank() == 2
        && x.dim(1)? == first.d_in
        && let Some(chain) = FusedChain::new(layers)?
        && chain.weight_bytes() <= chain.fuse_limit()
    {
        let m = x.dim(0)?;
        let x = x.contiguous()?;
        let y = kernels::with_slice(&x, |xs| chain.forward_rows(xs, m, first.d_in))?;
        return Tensor::from_vec(y, (m, last.d_out), x.device());
    }
    let mut h = x.clone();
    for l in layers {
        h = l.forward(&h)?;
    }
    Ok(h)
}

/// The weight of a [`FusedLin`]: packed f32, or bf16 with the path it runs on.
enum FusedWeight<'a> {
    F32(&'a PackedMatrix),
    Bf16(&'a PackedBf16, MatmulPath),
}

/// One Linear of a [`FusedChain`]: the packed weight and its bias.
pub(crate) struct FusedLin<'a> {
    w: FusedWeight<'a>,
    /// `(n, k)`.
    dims: (usize, usize),
    bias: Vec<f32>,
    /// The instruction set the layer's [`Kernels`] chose.
    isa: Isa,
}

impl<'a> FusedLin<'a> {
    /// `l` with its bias; `None` when the weight is not held packed or the bias is not f32.
    pub(crate) fn new(l: &'a Lin) -> Result<Option<Self>> {
        if l.bias.dtype() != candle_core::DType::F32 {
            return Ok(None);
        }
        Ok(Self::with_bias(&l.weight, l.bias.to_vec1::<f32>()?))
    }

    /// `weight` with `bias` (`[n]` values); `None` when the weight is not held packed.
    pub(crate) fn with_bias(weight: &'a LinearWeight, bias: Vec<f32>) -> Option<Self> {
        let w = match (ops::packed_f32(weight), ops::packed_bf16(weight)) {
            (Some(w), _) => FusedWeight::F32(w),
            (None, Some((w, path))) => FusedWeight::Bf16(w, path),
            (None, None) => return None,
        };
        Some(FusedLin {
            w,
            dims: weight.dims(),
            bias,
            isa: weight.kernels().isa(),
        })
    }

    /// Output width.
    pub(crate) fn n(&self) -> usize {
        self.dims.0
    }

    /// The weight's bytes as held.
    fn bytes(&self) -> usize {
        let (n, k) = self.dims;
        match self.w {
            FusedWeight::F32(_) => 4 * n * k,
            FusedWeight::Bf16(..) => 2 * n * k,
        }
    }

    /// This layer's epilogue: its bias, then `residual` and `act`.
    fn epilogue<'b>(&'b self, residual: Option<&'b [f32]>, act: Act) -> Epilogue<'b> {
        Epilogue {
            accumulate: false,
            bias: Some(&self.bias),
            residual,
            act,
        }
    }

    /// `out = next(relu(self(x))) + residual` with `relu(self(x))` handed to `next` in bf16:
    /// rounded in this layer's tiles with the instruction of `next`'s own conversion and read
    /// as `next`'s converted input, so the same bits as [`Self::run`] twice, without the f32
    /// store, reload and conversion between them. Runs (and returns true) only when both
    /// weights are held in bf16 on the AVX512-BF16 kernel and `next` reads this layer's output;
    /// otherwise runs nothing and returns false.
    pub(crate) fn run_relu_into_via_bf16(
        &self,
        next: &FusedLin,
        (x, rows): (&[f32], usize),
        residual: Option<&[f32]>,
        out: &mut [f32],
    ) -> bool {
        let (FusedWeight::Bf16(w1, p1), FusedWeight::Bf16(w2, p2)) = (&self.w, &next.w) else {
            return false;
        };
        let ep1 = self.epilogue(None, Act::Relu);
        if *p1 != MatmulPath::Avx512Bf16
            || *p2 != MatmulPath::Avx512Bf16
            || next.dims.1 != self.n()
            || !bf16::bf16_output_supported(*p1, &ep1)
        {
            return false;
        }
        let ld = w2.padded_k();
        let ep2 = next.epilogue(residual, Act::None);
        bf16::with_bf16_output(rows * ld, |a1| {
            bf16::matmul_bf16_to_bf16(self.isa, (x, rows), w1, (a1, ld), &ep1);
            bf16::matmul_bf16_from_bf16(next.isa, (a1, rows), w2, &mut out[..rows * next.n()], &ep2);
        });
        true
    }

    /// `out = act(residual + (x · Wᵀ + b))` on `rows` rows (the kernel's fused epilogue, as
    /// [`ops::linear_fused`] runs it), on the calling thread.
    pub(crate) fn run(
        &self,
        x: &[f32],
        rows: usize,
        residual: Option<&[f32]>,
        act: Act,
        out: &mut [f32],
    ) {
        let ep = self.epilogue(residual, act);
        let out = &mut out[..rows * self.n()];
        match self.w {
            FusedWeight::F32(w) => {
                packed::matmul_fused_on((self.isa, false), (x, rows), w, out, &ep)
            }
            FusedWeight::Bf16(w, path) => {
                bf16::matmul_bf16_on((path, self.isa, false), (x, rows), w, out, &ep)
            }
        }
    }
}

/// A ResLayer chain on packed weights, run on slices, one block of rows per task: every layer
/// runs on four buffers the task reuses, so the intermediate activations stay in the core's cache
/// and nothing but the block's result leaves the task ([`FusedChain::forward_rows`]; the
/// PointNet's per-radius chain also gathers its neighbourhoods and max-pools inside the task).
/// Each Linear is the same kernel call with the same epilogue as [`ResLayer`]'s tensor path (f32
/// or bf16, as the weight is held), whose every output is one sum in a fixed order independent
/// of the blocking, so the result is bitwise that path's (and independent of the thread count).
/// On the AVX512-BF16 kernel `relu(fc1(x))`, read by `fc2` alone, goes from one to the other in
/// bf16 ([`FusedLin::run_relu_into_via_bf16`]): rounded in `fc1`'s tiles with the instruction `fc2`'s own
/// conversion uses, so the same bits, without an f32 store, reload and conversion pass between
/// them (one bf16 NOCS evaluation 1.4 % faster twice, the PointNet 2.3 and 4.6 %: best of 300
/// and 80 calls alternating with the f32 hand-over, 2 threads, golden weights).
pub(crate) struct FusedChain<'a> {
    /// Per layer: `(fc0, fc1, fc2)`, `fc0` only when the widths differ.
    layers: Vec<(Option<FusedLin<'a>>, FusedLin<'a>, FusedLin<'a>)>,
    pub(crate) width_max: usize,
    pub(crate) width_out: usize,
}

impl<'a> FusedChain<'a> {
    /// `None` when a weight is not held packed (candle ops chosen, another dtype).
    pub(crate) fn new(layers: &'a [ResLayer]) -> Result<Option<Self>> {
        let mut out = Vec::with_capacity(layers.len());
        let mut width_max = 3;
        for l in layers {
            let fc0 = match &l.fc0 {
                Some(f) => match FusedLin::new(f)? {
                    Some(f) => Some(f),
                    None => return Ok(None),
                },
                None => None,
            };
            let (Some(fc1), Some(fc2)) = (FusedLin::new(&l.fc1)?, FusedLin::new(&l.fc2)?) else {
                return Ok(None);
            };
            width_max = width_max.max(l.d_in).max(l.d_out);
            out.push((fc0, fc1, fc2));
        }
        let width_out = layers.last().map_or(3, |l| l.d_out);
        Ok(Some(FusedChain {
            layers: out,
            width_max,
            width_out,
        }))
    }

    /// The largest chain that [`forward_chain`] runs fused: [`FUSED_WEIGHT_BYTES`] when any
    /// weight is f32, [`FUSED_WEIGHT_BYTES_BF16`] when all are bf16.
    pub(crate) fn fuse_limit(&self) -> usize {
        let all_bf16 = self.layers.iter().all(|(fc0, fc1, fc2)| {
            [fc0.as_ref(), Some(fc1), Some(fc2)]
                .into_iter()
                .flatten()
                .all(|f| matches!(f.w, FusedWeight::Bf16(..)))
        });
        if all_bf16 { FUSED_WEIGHT_BYTES_BF16 } else { FUSED_WEIGHT_BYTES }
    }

    /// The bytes of the chain's weights as held.
    pub(crate) fn weight_bytes(&self) -> usize {
        self.layers
            .iter()
            .map(|(fc0, fc1, fc2)| fc0.as_ref().map_or(0, FusedLin::bytes) + fc1.bytes() + fc2.bytes())
            .sum()
    }

    /// The chain on `rows` rows of width `d_in`, read from `input` (or from `bufs[0]` when
    /// `None`); the result (`rows × width_out`) is written to `output` (or left in `bufs[0]`).
    /// Each buffer holds `rows × width_max`.
    pub(crate) fn run_layers(
        &self,
        bufs: &mut [Vec<f32>; 4],
        rows: usize,
        d_in: usize,
        input: Option<&[f32]>,
        mut output: Option<&mut [f32]>,
    ) {
        let [cur, a1, skip, next] = bufs;
        let mut d = d_in;
        let last = self.layers.len().saturating_sub(1);
        for (li, (fc0, fc1, fc2)) in self.layers.iter().enumerate() {
            let x = match input {
                Some(xs) if li == 0 => &xs[..rows * d],
                _ => &cur[..rows * d],
            };
            let w = fc1.n();
            let residual: &[f32] = match fc0 {
                Some(f) => {
                    f.run(x, rows, None, Act::None, skip);
                    &skip[..rows * w]
                }
                None => x,
            };
            let to_output = li == last && output.is_some();
            let dest: &mut [f32] = match output.as_deref_mut() {
                Some(o) if to_output => o,
                _ => next,
            };
            // relu(fc1(x)) is read by fc2 alone: handed over in bf16 where both run on the
            // AVX512-BF16 kernel, else through `a1`.
            if !fc1.run_relu_into_via_bf16(fc2, (x, rows), Some(residual), dest) {
                fc1.run(x, rows, None, Act::Relu, a1);
                fc2.run(&a1[..rows * w], rows, Some(residual), Act::None, dest);
            }
            if to_output {
                return;
            }
            std::mem::swap(cur, next);
            d = w;
        }
    }

    /// The chain on `x` (`[m, d_in]` row-major, `d_in` the first layer's input width):
    /// `[m, width_out]`, in blocks of rows, one rayon task each (about [`ROW_BLOCK`] rows, the
    /// same number of blocks per thread, evened out: [`kernels::balanced_blocks`]).
    pub(crate) fn forward_rows(&self, x: &[f32], m: usize, d_in: usize) -> Vec<f32> {
        use rayon::prelude::*;
        let c = self.width_out;
        let mut out = vec![0f32; m * c];
        if m == 0 || c == 0 {
            return out;
        }
        // Whole row tiles of the f32 microkernels (12 rows on AVX-512, 6 on AVX2).
        let ranges = kernels::balanced_blocks(m, rayon::current_num_threads(), ROW_BLOCK, 12);
        let block = ranges.iter().map(|r| r.len()).max().unwrap_or(0);
        let width = self.width_max.max(d_in);
        kernels::split_rows(&mut out, c, &ranges)
            .into_par_iter()
            .for_each(|(r, o)| {
                let xs = &x[r.start * d_in..r.end * d_in];
                kernels::with_buffers(block * width, |bufs| {
                    self.run_layers(bufs, r.len(), d_in, Some(xs), Some(o))
                });
            });
        out
    }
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

    /// The fused row-block chain is bitwise the layer-by-layer tensor path, for any thread
    /// count, on shapes with row tails and a projection and an identity skip.
    #[test]
    fn fused_chain_is_bitwise_the_layer_by_layer_path() {
        use crate::model::{KernelConfig, Precision};
        // f32, and the bf16 tier (hardware, and emulated on any CPU) with layers wide enough to
        // be held in bf16.
        for (precision, kc, dims) in [
            (Precision::F32, KernelConfig::default(), [24usize, 24, 3]),
            (Precision::Bf16, KernelConfig::default(), [48, 48, 32]),
            (Precision::Bf16, KernelConfig::bf16_emulated(), [48, 48, 32]),
        ] {
            check_fused_chain(Kernels::new(&kc, precision), &dims);
        }
    }

    fn check_fused_chain(kernels: Kernels, dims: &[usize]) {
        let d_in = 40;
        let mut m = HashMap::new();
        let mut a = d_in;
        let mut phase = 0.0f32;
        let mut rand = |len: usize| -> Vec<f32> {
            phase += 0.37;
            (0..len).map(|i| (i as f32 * 0.713 + phase).sin()).collect()
        };
        for (i, &b) in dims.iter().enumerate() {
            let mut put = |name: &str, shape: &[usize]| {
                let len = shape.iter().product();
                m.insert(format!("{i}.{name}"), t(&rand(len), shape));
            };
            put("fc1.weight", &[b, a]);
            put("fc1.bias", &[b]);
            put("fc2.weight", &[b, b]);
            put("fc2.bias", &[b]);
            if a != b {
                put("fc0.weight", &[b, a]);
                put("fc0.bias", &[b]);
            }
            a = b;
        }
        let vb = VarBuilder::from_tensors(m, DType::F32, &Device::Cpu);
        let layers = res_chain(vb, d_in, dims, &kernels).unwrap();
        assert!(FusedChain::new(&layers).unwrap().is_some());
        if kernels.precision() == crate::model::Precision::Bf16
            && kernels.matmul() != MatmulPath::F32
        {
            assert!(layers.iter().all(|l| l.fc2.weight.path() != MatmulPath::F32));
        }
        let rows = 413;
        let x = t(&rand(rows * d_in), &[rows, d_in]);
        let mut want = x.clone();
        for l in &layers {
            want = l.forward(&want).unwrap();
        }
        let want: Vec<f32> = want.flatten_all().unwrap().to_vec1().unwrap();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let got = pool.install(|| forward_chain(&layers, &x)).unwrap();
            assert_eq!(got.dims(), &[rows, dims[dims.len() - 1]]);
            let got: Vec<f32> = got.flatten_all().unwrap().to_vec1().unwrap();
            assert_eq!(got, want, "{:?}, {threads} threads", kernels.matmul());
        }
    }
}
