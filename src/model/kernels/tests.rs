//! Kernel tests: each kernel against candle's op and against f64 math, on realistic and odd
//! shapes, non-contiguous inputs, NaN, and on every instruction-set variant this CPU runs.
//! Test-only: declared as `#[cfg(test)] mod tests;` in `kernels/mod.rs`.

use super::*;
use candle_core::{D, IndexOp};

/// SplitMix64 → uniform f32 in [lo, hi).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        let u = (self.next() >> 40) as f32 / (1u64 << 24) as f32;
        lo + (hi - lo) * u
    }
    fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
    fn tensor(&mut self, dims: &[usize], lo: f32, hi: f32) -> Tensor {
        let n = dims.iter().product();
        Tensor::from_vec(self.vec(n, lo, hi), dims, &Device::Cpu).unwrap()
    }
}

fn flat(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// max |a − b| / max(max |b|, tiny).
fn max_rel(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs() as f64)).max(1e-30);
    let err = a
        .iter()
        .zip(b)
        .fold(0f64, |m, (x, y)| m.max((*x as f64 - *y as f64).abs()));
    err / scale
}

fn ulp_distance(a: f32, b: f32) -> u32 {
    fn key(x: f32) -> i64 {
        let i = x.to_bits() as i32 as i64;
        if i < 0 { i64::from(i32::MIN) - i } else { i }
    }
    (key(a) - key(b)).unsigned_abs() as u32
}

// ------------------------------------------------------------------------------ scalar math

#[test]
fn exp_matches_f64_exp_to_a_few_ulp() {
    let mut worst = 0u32;
    let mut x = -87.0f32;
    while x <= 88.0 {
        let got = exp_f32(x);
        let want = (x as f64).exp() as f32;
        worst = worst.max(ulp_distance(got, want));
        x += 0.000_731;
    }
    assert!(worst <= 2, "exp max ulp error {worst}");
    assert_eq!(exp_f32(0.0), 1.0);
    assert_eq!(exp_f32(-200.0), 0.0);
    assert_eq!(exp_f32(f32::NEG_INFINITY), 0.0);
    assert!(exp_f32(f32::NAN).is_nan());
}

#[test]
fn gelu_matches_f64_formula() {
    // 0.5·x·erfc(−x/√2) in f64 (libm's erfc keeps full relative accuracy in the tails).
    let exact = |x: f32| {
        let xd = x as f64;
        0.5 * xd * libm::erfc(-xd / std::f64::consts::SQRT_2)
    };
    let (mut worst_scaled, mut worst_pos_ulp, mut worst_neg_rel) = (0f64, 0u32, 0f64);
    let mut x = -12.0f32;
    while x <= 12.0 {
        let got = gelu_erf_f32(x);
        let want = exact(x);
        // Absolute error of 1 + erf, the measure torch's GELU is held to (its erf: 1.5e-7).
        worst_scaled = worst_scaled.max((got as f64 - want).abs() / (x as f64).abs().max(1e-3));
        if x > 0.0 {
            worst_pos_ulp = worst_pos_ulp.max(ulp_distance(got, want as f32));
        } else if x < 0.0 && x > -3.0 {
            // No cancellation for x < 0 (1 + erf rounded in f32 loses up to 1e-5 by x = −3).
            worst_neg_rel = worst_neg_rel.max(((got as f64 - want) / want).abs());
        }
        x += 0.000_97;
    }
    assert!(worst_scaled <= 1.1e-7, "GELU error / |x| {worst_scaled:e}");
    assert!(worst_pos_ulp <= 2, "GELU ulp error for x > 0: {worst_pos_ulp}");
    assert!(worst_neg_rel <= 2e-6, "GELU relative error for −3 < x < 0: {worst_neg_rel:e}");
    // The tails: exactly x (rounded 1 + erf = 2) and exactly zero (1 + erf = 0), as torch.
    for x in [5.6f32, 7.0, 100.0, 3e38] {
        assert_eq!(gelu_erf_f32(x), x);
        assert_eq!(gelu_erf_f32(-x), 0.0, "GELU({})", -x);
    }
    assert_eq!(gelu_erf_f32(0.0), 0.0);
    assert!(gelu_erf_f32(f32::NAN).is_nan());
    assert_eq!(gelu_erf_f32(f32::INFINITY), f32::INFINITY);
    assert!(gelu_erf_f32(f32::NEG_INFINITY).is_nan(), "∞·0, as torch");
}

// ------------------------------------------------------------------------------ ISA variants

#[test]
fn every_isa_variant_gives_identical_bits() {
    let isas = Isa::all_supported();
    assert!(isas.contains(&Isa::Scalar));
    let mut rng = Rng(7);
    let d = 389;
    let x = rng.vec(d * 5, -9.0, 9.0);
    let w = rng.vec(d, -2.0, 2.0);
    let b = rng.vec(d, -1.0, 1.0);
    let mut ref_ln = vec![0f32; x.len()];
    rows::layer_norm_rows(Isa::Scalar, &x, &w, &b, 1e-6, &mut ref_ln);
    let mut ref_sm = x.clone();
    rows::softmax_rows(Isa::Scalar, &mut ref_sm, d);
    let mut ref_ge = vec![0f32; x.len()];
    rows::gelu_slice(Isa::Scalar, &x, &mut ref_ge);
    for isa in isas {
        let mut ln = vec![0f32; x.len()];
        rows::layer_norm_rows(isa, &x, &w, &b, 1e-6, &mut ln);
        let mut sm = x.clone();
        rows::softmax_rows(isa, &mut sm, d);
        let mut ge = vec![0f32; x.len()];
        rows::gelu_slice(isa, &x, &mut ge);
        let mut ge2 = x.clone();
        rows::gelu_inplace(isa, &mut ge2);
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&ln), bits(&ref_ln), "layer_norm {isa:?}");
        assert_eq!(bits(&sm), bits(&ref_sm), "softmax {isa:?}");
        assert_eq!(bits(&ge), bits(&ref_ge), "gelu {isa:?}");
        assert_eq!(bits(&ge2), bits(&ref_ge), "gelu in place {isa:?}");
    }
}

// ------------------------------------------------------------------------------ LayerNorm

fn layer_norm_f64(x: &[f32], w: &[f32], b: &[f32], eps: f64) -> Vec<f64> {
    let d = w.len();
    let mut out = Vec::with_capacity(x.len());
    for row in x.chunks(d) {
        let mean = row.iter().map(|v| *v as f64).sum::<f64>() / d as f64;
        let var = row.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
        let rstd = 1.0 / (var + eps).sqrt();
        for j in 0..d {
            out.push((row[j] as f64 - mean) * rstd * w[j] as f64 + b[j] as f64);
        }
    }
    out
}

#[test]
fn layer_norm_matches_f64_and_candle() {
    let mut rng = Rng(1);
    for (dims, offset) in [
        (vec![257usize, 384], 0.0f32),
        (vec![2, 7, 37], 0.0),
        (vec![3, 1], 0.0),
        (vec![33, 384], 300.0), // large mean: two-pass keeps full accuracy
    ] {
        let d = *dims.last().unwrap();
        let x = (rng.tensor(&dims, -3.0, 3.0) + offset as f64).unwrap();
        let w = rng.tensor(&[d], -2.0, 2.0);
        let b = rng.tensor(&[d], -1.0, 1.0);
        let got = flat(&layer_norm(best_isa(), &x, &w, &b, 1e-6).unwrap());
        let want = layer_norm_f64(&flat(&x), &flat(&w), &flat(&b), 1e-6);
        let scale = want.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-30);
        let err = got
            .iter()
            .zip(&want)
            .fold(0f64, |m, (g, w)| m.max((*g as f64 - w).abs()));
        assert!(
            err / scale < 1e-6,
            "{dims:?}: rel err {:e} vs f64",
            err / scale
        );
        if offset == 0.0 {
            let cand = flat(&candle_nn::ops::layer_norm(&x, &w, &b, 1e-6).unwrap());
            assert!(max_rel(&got, &cand) < 1e-5, "{dims:?} vs candle");
        }
    }
}

#[test]
fn layer_norm_non_contiguous_nan_and_fallback() {
    let mut rng = Rng(2);
    let xt = rng.tensor(&[40, 19], -1.0, 1.0).t().unwrap(); // [19, 40], strided
    assert!(!xt.is_contiguous());
    let w = rng.tensor(&[40], 0.5, 1.5);
    let b = rng.tensor(&[40], -0.5, 0.5);
    let got = flat(&layer_norm(best_isa(), &xt, &w, &b, 1e-5).unwrap());
    let want = flat(&candle_nn::ops::layer_norm(&xt.contiguous().unwrap(), &w, &b, 1e-5).unwrap());
    assert!(max_rel(&got, &want) < 1e-5);
    // f64 tensors take candle's path and agree.
    let x64 = xt.to_dtype(DType::F64).unwrap();
    let (w64, b64) = (
        w.to_dtype(DType::F64).unwrap(),
        b.to_dtype(DType::F64).unwrap(),
    );
    let y64 = layer_norm(best_isa(), &x64, &w64, &b64, 1e-5).unwrap();
    assert_eq!(y64.dtype(), DType::F64);
    assert!(max_rel(&flat(&y64.to_dtype(DType::F32).unwrap()), &got) < 1e-5);
    // A NaN poisons its own row only.
    let mut v = rng.vec(3 * 40, -1.0, 1.0);
    v[45] = f32::NAN;
    let x = Tensor::from_vec(v, (3, 40), &Device::Cpu).unwrap();
    let y = flat(&layer_norm(best_isa(), &x, &w, &b, 1e-5).unwrap());
    assert!(y[40..80].iter().all(|v| v.is_nan()));
    assert!(y[..40].iter().chain(&y[80..]).all(|v| v.is_finite()));
    // Bad shapes are errors, not panics.
    assert!(layer_norm(best_isa(), &x, &b.i(..39).unwrap(), &b, 1e-5).is_err());
}

// ------------------------------------------------------------------------------ GELU

#[test]
fn gelu_tensor_matches_candle_and_handles_strides() {
    let mut rng = Rng(3);
    let x = rng.tensor(&[257, 1536], -6.0, 6.0);
    let got = flat(&gelu_erf(best_isa(), &x).unwrap());
    let cand = flat(&x.gelu_erf().unwrap());
    assert!(max_rel(&got, &cand) < 1e-6);
    let xt = rng.tensor(&[17, 33], -4.0, 4.0).t().unwrap();
    let got = flat(&gelu_erf(best_isa(), &xt).unwrap());
    let want: Vec<f32> = flat(&xt).iter().map(|v| gelu_erf_f32(*v)).collect();
    assert_eq!(got, want);
    let mut s = vec![-1.0f32, 0.0, 1.0, f32::NAN];
    gelu_erf_inplace(&mut s);
    assert!(s[3].is_nan());
    assert_eq!(s[1], 0.0);
    assert!((s[2] - 0.841_344_7).abs() < 1e-6);
}

// ------------------------------------------------------------------------------ softmax

#[test]
fn softmax_matches_f64_and_candle() {
    let mut rng = Rng(4);
    for dims in [
        vec![6usize, 257, 257],
        vec![5, 1],
        vec![3, 31],
        vec![2, 3, 1000],
    ] {
        let x = rng.tensor(&dims, -20.0, 20.0);
        let got = flat(&softmax_last_dim(best_isa(), &x).unwrap());
        let d = *dims.last().unwrap();
        let xv = flat(&x);
        for (row, grow) in xv.chunks(d).zip(got.chunks(d)) {
            let m = row.iter().fold(f64::NEG_INFINITY, |m, v| m.max(*v as f64));
            let s: f64 = row.iter().map(|v| (*v as f64 - m).exp()).sum();
            for (v, g) in row.iter().zip(grow) {
                let want = (*v as f64 - m).exp() / s;
                // f32 rounding of x − max (half an ulp of |x − max|) is inherent, as in torch.
                let tol = want * (4e-7 + 1.2e-7 * (*v as f64 - m).abs()) + 1e-38;
                assert!((*g as f64 - want).abs() <= tol, "{g} vs {want}");
            }
        }
        let cand = flat(&candle_nn::ops::softmax_last_dim(&x).unwrap());
        assert!(max_rel(&got, &cand) < 1e-5);
    }
}

#[test]
fn softmax_special_values() {
    let inf = f32::INFINITY;
    let x = Tensor::from_vec(
        vec![1.0, -inf, 2.0, -inf, 0.5, f32::NAN, 1e30, -1e30, 3.0],
        (3, 3),
        &Device::Cpu,
    )
    .unwrap();
    let y = flat(&softmax_last_dim(best_isa(), &x).unwrap());
    let e = (1.0f64 / (1.0 + 1f64.exp())) as f32;
    assert!((y[0] - e).abs() < 1e-7 && y[1] == 0.0 && (y[2] - (1.0 - e)).abs() < 1e-7);
    assert!(y[3..6].iter().all(|v| v.is_nan()), "NaN poisons the row");
    assert_eq!(&y[6..9], &[1.0, 0.0, 0.0]);
    // Non-contiguous input.
    let mut rng = Rng(5);
    let xt = rng.tensor(&[21, 13], -3.0, 3.0).t().unwrap();
    let got = flat(&softmax_last_dim(best_isa(), &xt).unwrap());
    let want = flat(&candle_nn::ops::softmax_last_dim(&xt.contiguous().unwrap()).unwrap());
    assert!(max_rel(&got, &want) < 1e-6);
    let mut rows = vec![0.0f32, 0.0, 0.0, 0.0];
    softmax_rows_inplace(&mut rows, 2);
    assert_eq!(rows, vec![0.5; 4]);
}

// ------------------------------------------------------------------------------ attention

#[test]
fn attention_matches_candle_ops() {
    let mut rng = Rng(6);
    for (b, l, d, h) in [
        (1usize, 257usize, 384usize, 6usize),
        (2, 19, 40, 4),
        (1, 1, 6, 3),
    ] {
        let qkv = rng.tensor(&[b, l, 3 * d], -2.0, 2.0);
        let got = attention(best_isa(), &qkv, h).unwrap();
        assert_eq!(got.dims(), &[b, l, d]);
        let want = attention_reference(&qkv, h).unwrap();
        let rel = max_rel(&flat(&got), &flat(&want));
        assert!(rel < 1e-5, "attention {b}×{l}×{d}/{h}: rel {rel:e}");
    }
    // Strided input: qkv sliced out of a wider tensor.
    let wide = rng.tensor(&[2, 23, 3 * 40 + 5], -1.0, 1.0);
    let qkv = wide.narrow(D::Minus1, 2, 120).unwrap();
    assert!(!qkv.is_contiguous());
    let got = flat(&attention(best_isa(), &qkv, 5).unwrap());
    let want = flat(&attention_reference(&qkv.contiguous().unwrap(), 5).unwrap());
    assert!(max_rel(&got, &want) < 1e-5);
    assert!(attention(best_isa(), &qkv, 7).is_err());
}

// ------------------------------------------------------------------------------ conv

#[test]
fn conv2d_matches_candle() {
    let mut rng = Rng(8);
    for (b, c, o, h, w, k, p) in [
        (1usize, 384usize, 384usize, 16usize, 16usize, 3usize, 1usize),
        (2, 5, 7, 9, 11, 3, 1),
        (1, 3, 4, 6, 5, 1, 0),
        (1, 2, 3, 4, 7, 5, 2),
        (3, 4, 2, 1, 1, 3, 1),
    ] {
        let fan = (c * k * k) as f32;
        let x = rng.tensor(&[b, c, h, w], -1.0, 1.0);
        let wt = rng.tensor(&[o, c, k, k], -1.0 / fan.sqrt(), 1.0 / fan.sqrt());
        let bias = rng.tensor(&[o], -0.5, 0.5);
        let got = conv2d(&x, &wt, Some(&bias), p).unwrap();
        let want = x
            .conv2d(&wt, p, 1, 1, 1)
            .unwrap()
            .broadcast_add(&bias.reshape((1, o, 1, 1)).unwrap())
            .unwrap();
        assert_eq!(got.dims(), want.dims());
        let rel = max_rel(&flat(&got), &flat(&want));
        assert!(rel <= 1e-5, "conv {b}×{c}×{h}×{w} k{k} p{p}: rel {rel:e}");
        let nob = conv2d(&x, &wt, None, p).unwrap();
        let want = x.conv2d(&wt, p, 1, 1, 1).unwrap();
        assert!(max_rel(&flat(&nob), &flat(&want)) <= 1e-5);
    }
    // Non-contiguous input (NHWC storage viewed as NCHW).
    let nhwc = rng.tensor(&[1, 6, 5, 4], -1.0, 1.0);
    let x = nhwc.permute((0, 3, 1, 2)).unwrap();
    let wt = rng.tensor(&[3, 4, 3, 3], -0.3, 0.3);
    let got = flat(&conv2d(&x, &wt, None, 1).unwrap());
    let want = flat(&x.contiguous().unwrap().conv2d(&wt, 1, 1, 1, 1).unwrap());
    assert!(max_rel(&got, &want) <= 1e-5);
    assert!(conv2d(&x, &rng.tensor(&[3, 5, 3, 3], 0.0, 1.0), None, 1).is_err());
}

// ------------------------------------------------------------------------------ Linear

#[test]
fn linear_matches_candle() {
    let mut rng = Rng(9);
    for (dims, n, with_bias, relu) in [
        (vec![2048usize, 2051usize], 512usize, true, true),
        (vec![3, 5, 7], 9, false, true),
        (vec![4, 13], 1, true, false),
    ] {
        let k = *dims.last().unwrap();
        let x = rng.tensor(&dims, -1.0, 1.0);
        let wt = rng.tensor(&[n, k], -0.1, 0.1);
        let bias = rng.tensor(&[n], -0.5, 0.5);
        let got = linear(best_isa(), &x, &wt, with_bias.then_some(&bias), relu).unwrap();
        let m = x.elem_count() / k;
        let mut want = x.reshape((m, k)).unwrap().matmul(&wt.t().unwrap()).unwrap();
        if with_bias {
            want = want.broadcast_add(&bias).unwrap();
        }
        if relu {
            want = want.relu().unwrap();
        }
        let mut out_dims = dims.clone();
        *out_dims.last_mut().unwrap() = n;
        assert_eq!(got.dims(), &out_dims[..]);
        let rel = max_rel(&flat(&got), &flat(&want));
        assert!(rel < 1e-5, "linear {dims:?}→{n}: rel {rel:e}");
    }
    // NaN passes through ReLU.
    let x = Tensor::from_vec(vec![f32::NAN, -1.0, 2.0], (3, 1), &Device::Cpu).unwrap();
    let one = Tensor::from_vec(vec![1.0f32], (1, 1), &Device::Cpu).unwrap();
    let y = flat(&linear(best_isa(), &x, &one, None, true).unwrap());
    assert!(y[0].is_nan());
    assert_eq!(&y[1..], &[0.0, 2.0]);
    // Strided input.
    let xs = rng.tensor(&[6, 4], -1.0, 1.0).t().unwrap();
    let wt = rng.tensor(&[5, 6], -1.0, 1.0);
    let got = flat(&linear(best_isa(), &xs, &wt, None, false).unwrap());
    let want = flat(&xs.matmul(&wt.t().unwrap()).unwrap());
    assert!(max_rel(&got, &want) < 1e-6);
    assert!(linear(best_isa(), &x, &rng.tensor(&[2, 3], 0.0, 1.0), None, false).is_err());
}

// ------------------------------------------------------------------------------ AVX2-only CPUs

#[test]
fn small_shapes_all_kernels() {
    let mut rng = Rng(10);
    let x = rng.tensor(&[5, 37], -3.0, 3.0);
    let w = rng.tensor(&[37], -1.0, 1.0);
    let b = rng.tensor(&[37], -1.0, 1.0);
    let got = flat(&layer_norm(best_isa(), &x, &w, &b, 1e-6).unwrap());
    let want = flat(&candle_nn::ops::layer_norm(&x, &w, &b, 1e-6).unwrap());
    assert!(max_rel(&got, &want) < 1e-5);
    assert!(
        max_rel(
            &flat(&gelu_erf(best_isa(), &x).unwrap()),
            &flat(&x.gelu_erf().unwrap())
        ) < 1e-6
    );
    let got = flat(&softmax_last_dim(best_isa(), &x).unwrap());
    let want = flat(&candle_nn::ops::softmax_last_dim(&x).unwrap());
    assert!(max_rel(&got, &want) < 1e-6);
    let qkv = rng.tensor(&[2, 9, 72], -2.0, 2.0);
    let got = flat(&attention(best_isa(), &qkv, 3).unwrap());
    let want = flat(&attention_reference(&qkv, 3).unwrap());
    assert!(max_rel(&got, &want) < 1e-5);
    let img = rng.tensor(&[1, 5, 7, 7], -1.0, 1.0);
    let cw = rng.tensor(&[6, 5, 3, 3], -0.3, 0.3);
    let cb = rng.tensor(&[6], -0.3, 0.3);
    let got = flat(&conv2d(&img, &cw, Some(&cb), 1).unwrap());
    let want = img.conv2d(&cw, 1, 1, 1, 1).unwrap();
    let want = flat(
        &want
            .broadcast_add(&cb.reshape((1, 6, 1, 1)).unwrap())
            .unwrap(),
    );
    assert!(max_rel(&got, &want) < 1e-5);
    let lx = rng.tensor(&[19, 37], -1.0, 1.0);
    let lw = rng.tensor(&[21, 37], -0.3, 0.3);
    let lb = rng.tensor(&[21], -0.3, 0.3);
    let got = flat(&linear(best_isa(), &lx, &lw, Some(&lb), true).unwrap());
    let want = lx.matmul(&lw.t().unwrap()).unwrap();
    let want = flat(&want.broadcast_add(&lb).unwrap().relu().unwrap());
    assert!(max_rel(&got, &want) < 1e-5);
}

/// Inside the emulated Haswell run below: AVX-512 is not reported, so neither our kernels nor
/// gemm (which checks `avx512f` at run time) may pick AVX-512 code.
#[test]
fn isa_detection_matches_the_cpu() {
    if std::env::var("UNIPOSE9D_EMULATED_CPU").as_deref() == Ok("Haswell") {
        #[cfg(target_arch = "x86_64")]
        assert!(!is_x86_feature_detected!("avx512f"));
        assert!(Isa::Avx2.supported());
        assert!(!Isa::Avx512.supported());
        assert_eq!(best_isa(), Isa::Avx2);
    }
    let best = best_isa();
    assert!(best.supported());
    assert!(Isa::all_supported().contains(&best));
}

/// The AVX-512 build must still run on AVX2-only machines. When `qemu-x86_64` is installed this
/// re-runs the small kernel tests (including gemm through `linear`, `conv2d`, `attention`) in
/// this very test binary on an emulated Haswell CPU (AVX2 + FMA, no AVX-512); otherwise it says
/// it was skipped.
#[test]
fn kernels_run_on_an_emulated_avx2_only_cpu() {
    if std::env::var_os("UNIPOSE9D_EMULATED_CPU").is_some() || !cfg!(target_arch = "x86_64") {
        return;
    }
    let qemu = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|p| p.join("qemu-x86_64"))
            .find(|p| p.is_file())
    });
    let Some(qemu) = qemu else {
        eprintln!("skipped: qemu-x86_64 not installed (apt-get install qemu-user)");
        return;
    };
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(qemu)
        .args(["-cpu", "Haswell"])
        .arg(exe)
        .args([
            "--exact",
            "--test-threads=1",
            "model::kernels::tests::small_shapes_all_kernels",
            "model::kernels::tests::isa_detection_matches_the_cpu",
            "model::kernels::tests::every_isa_variant_gives_identical_bits",
            "model::kernels::packed::tests::every_isa_is_bitwise_the_sequential_fma_chain",
            "model::kernels::packed::tests::every_epilogue_combination_is_the_chain_then_the_elementwise_steps",
            "model::kernels::packed::tests::epilogue_keeps_nan_and_infinities_bitwise",
            "model::kernels::tests::relu_variants_are_bitwise_the_portable_select",
        ])
        .env("UNIPOSE9D_EMULATED_CPU", "Haswell")
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stdout.contains("7 passed"),
        "emulated Haswell run failed:\n{stdout}\n{stderr}"
    );
}

// ------------------------------------------------------------------------------ ReLU stores

/// The AVX2 ReLU (explicit `vmaxps`, full stores) and the AVX2 epilogue that uses it return,
/// bit for bit, what the portable select returns: NaN kept, −0.0 kept, +0.0 for negatives, on
/// lengths that are not a multiple of the vector width.
#[test]
fn relu_variants_are_bitwise_the_portable_select() {
    let mut rng = Rng(41);
    let special = [f32::NAN, -0.0, 0.0, -1e-40, 1e-40, f32::NEG_INFINITY, f32::INFINITY, -3.5];
    for len in [0usize, 1, 7, 8, 9, 31, 32, 33, 100] {
        let mut x = rng.vec(len, -2.0, 2.0);
        for (i, v) in special.iter().enumerate() {
            if i < len {
                x[(i * 5) % len] = *v;
            }
        }
        let want: Vec<u32> = x
            .iter()
            .map(|&v| if v < 0.0 { 0.0f32 } else { v }.to_bits())
            .collect();
        for isa in Isa::all_supported() {
            let mut y = x.clone();
            rows::relu_inplace(isa, &mut y);
            let got: Vec<u32> = y.iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, want, "relu {isa:?}, len {len}");
        }
    }
    // The epilogue: residual + (o + bias), then ReLU, on a block inside a wider matrix.
    let (m, n, (r0, r1), (c0, c1)) = (5usize, 45usize, (1usize, 4usize), (3usize, 42usize));
    let o = rng.vec(m * n, -2.0, 2.0);
    let res = rng.vec(m * n, -1.0, 1.0);
    let bias = rng.vec(n, -1.0, 1.0);
    let mut want = o.clone();
    for r in r0..r1 {
        for c in c0..c1 {
            let v = res[r * n + c] + (o[r * n + c] + bias[c]);
            want[r * n + c] = if v < 0.0 { 0.0 } else { v };
        }
    }
    for isa in Isa::all_supported() {
        for parts in [(Some(&res[..]), Some(&bias[..])), (None, None)] {
            let mut got = o.clone();
            // SAFETY: `got` is m × n, rows r0..r1 < m, columns c0..c1 ≤ n; nothing else writes it.
            let mut block = unsafe { rows::BlockRows::new(got.as_mut_ptr(), n) };
            rows::finish_block(isa, &mut block, (r0, r1), (c0, c1), parts, Act::Relu);
            let expect: Vec<u32> = if parts.0.is_some() {
                want.iter().map(|v| v.to_bits()).collect()
            } else {
                let mut e = o.clone();
                for r in r0..r1 {
                    rows::relu_inplace(Isa::Scalar, &mut e[r * n + c0..r * n + c1]);
                }
                e.iter().map(|v| v.to_bits()).collect()
            };
            let got: Vec<u32> = got.iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, expect, "finish_block {isa:?}, residual+bias {}", parts.0.is_some());
        }
    }
}

// ------------------------------------------------------------------------------ row blocks

#[test]
fn balanced_blocks_cover_the_rows_evenly() {
    use super::balanced_blocks;
    // The NOCS head's case: 2048 rows, 2 threads, at most ~192 rows, whole 32-row groups: 12
    // blocks, each thread's six exactly half (fixed blocks of 192 gave 1088 against 960).
    let b = balanced_blocks(2048, 2, 192, 32);
    assert_eq!(b.len(), 12);
    let first: usize = b[..6].iter().map(|r| r.len()).sum();
    assert_eq!(first, 1024);
    for (m, threads, max_rows, granule) in [
        (2048, 2, 192, 32),
        (2048, 2, 192, 12),
        (2048, 1, 192, 12),
        (1000, 3, 100, 12),
        (7, 2, 192, 32),
        (1, 4, 192, 12),
        (0, 2, 192, 12),
        (4096, 8, 64, 6),
        (385, 2, 192, 1),
    ] {
        let b = balanced_blocks(m, threads, max_rows, granule);
        let what = format!("m={m} threads={threads} max={max_rows} granule={granule}: {b:?}");
        let mut next = 0;
        for r in &b {
            assert_eq!(r.start, next, "{what}");
            assert!(!r.is_empty(), "{what}");
            assert!(r.end == m || r.len() % granule == 0, "{what}");
            next = r.end;
        }
        assert_eq!(next, m, "{what}");
        if m >= threads * max_rows {
            let (lo, hi) = b.iter().fold((usize::MAX, 0), |(lo, hi), r| {
                (lo.min(r.len()), hi.max(r.len()))
            });
            assert!(hi - lo < 2 * granule, "{what}");
            assert!(b.len().is_multiple_of(threads), "{what}");
        }
    }
}
