//! Instruction-set selection and branch-free scalar math that LLVM vectorizes.
//!
//! Every kernel body is an `#[inline(always)]` generic loop over plain `f32` code without
//! branches (selects only). It is compiled three times: for AVX-512 (`avx512f`+`avx512vl`+`fma`),
//! for AVX2+FMA, and for the baseline target. The variant is chosen at run time with
//! `is_x86_feature_detected!`, so one binary runs on AVX2-only (and older) machines. All variants
//! run the same IEEE operations (`mul_add` is a fused multiply-add in each), so they return
//! bitwise-identical results; tests check that.
//!
//! Which variant runs is the network's choice ([`super::select::Kernels`], capped by the
//! configuration's `kernels.isa`); [`best_isa`] is the best this CPU runs.

use std::sync::OnceLock;

/// Instruction sets the kernels are compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// Portable code for the baseline target (no `target_feature`).
    Scalar,
    /// x86-64 AVX2 + FMA (x86-64-v3).
    Avx2,
    /// x86-64 AVX-512 F/VL/DQ/BW + FMA (x86-64-v4).
    Avx512,
}

/// `(AVX2 + FMA, AVX-512 F/VL/DQ/BW + AVX2)` on this CPU, detected once (every multiversioned
/// call asks).
#[cfg(target_arch = "x86_64")]
fn detected() -> (bool, bool) {
    static DETECTED: std::sync::OnceLock<(bool, bool)> = std::sync::OnceLock::new();
    *DETECTED.get_or_init(|| {
        let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
        let avx512 = avx2
            && is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512dq")
            && is_x86_feature_detected!("avx512bw");
        (avx2, avx512)
    })
}

impl Isa {
    /// Whether this CPU can run the variant.
    #[inline]
    pub fn supported(self) -> bool {
        match self {
            Isa::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => detected().0,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => detected().1,
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// Every variant this CPU can run, lowest first.
    pub fn all_supported() -> Vec<Isa> {
        [Isa::Scalar, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .filter(|isa| isa.supported())
            .collect()
    }
}

/// The best variant this CPU supports (what `isa: auto` resolves to, see [`super::select`]).
pub fn best_isa() -> Isa {
    static BEST: OnceLock<Isa> = OnceLock::new();
    *BEST.get_or_init(|| {
        [Isa::Avx512, Isa::Avx2, Isa::Scalar]
            .into_iter()
            .find(|isa| isa.supported())
            .unwrap_or(Isa::Scalar) // ok: Scalar is always supported, so find never fails
    })
}

/// Defines `$name(isa, args…)` that runs the `#[inline(always)]` function `$body` compiled for
/// the requested instruction set. `isa` must be supported (callers pass [`best_isa`] or a value
/// checked with [`Isa::supported`]); an unsupported one falls back to the scalar build.
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) => $body:ident) => {
        $(#[$meta])*
        $vis fn $name(isa: $crate::model::kernels::simd::Isa, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
                unsafe fn v4($($arg: $ty),*) {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($arg: $ty),*) {
                    $body($($arg),*)
                }
                match isa {
                    $crate::model::kernels::simd::Isa::Avx512
                        if $crate::model::kernels::simd::Isa::Avx512.supported() =>
                    {
                        // SAFETY: the CPU supports every feature `v4` is compiled for (checked
                        // just above); the body itself is safe code.
                        return unsafe { v4($($arg),*) };
                    }
                    $crate::model::kernels::simd::Isa::Avx2
                        if $crate::model::kernels::simd::Isa::Avx2.supported() =>
                    {
                        // SAFETY: as above, for AVX2 + FMA.
                        return unsafe { v3($($arg),*) };
                    }
                    _ => {}
                }
            }
            let _ = isa;
            $body($($arg),*)
        }
    };
}
pub(crate) use multiversion;

/// Lanes per unrolled chunk: one AVX-512 register of `f32`.
pub const LANES: usize = 16;

const MAGIC_ROUND: f32 = 12_582_912.0; // 1.5 · 2^23: adding it rounds to the nearest integer
const MAGIC_BITS: u32 = 0x4B40_0000; // bit pattern of MAGIC_ROUND
const EXP_HI: f32 = 88.0;
const EXP_LO: f32 = -87.336_55; // ln(2^-126): below this the result is flushed to 0

/// `2^n` for `t = n + MAGIC_ROUND` (`n` an integer in `[-126, 127]`, sitting in the low mantissa
/// bits of `t`): the exponent field built directly.
#[inline(always)]
fn pow2_of_rounded(t: f32) -> f32 {
    f32::from_bits(
        t.to_bits()
            .wrapping_sub(MAGIC_BITS)
            .wrapping_add(127)
            .wrapping_shl(23),
    )
}

/// `e^x` for `f32`, within 2 ulp for `x ∈ [-87.3, 88]`; `0` below, `x > 88` is clamped to 88
/// (the kernels only call it with `x ≤ 0`); NaN in gives NaN out. Branch-free.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    // Clamp with comparisons so that NaN passes through (f32::min/max would drop it).
    let xc = if x > EXP_HI { EXP_HI } else { x };
    let xc = if xc < EXP_LO { EXP_LO } else { xc };
    // x = n ln2 + r, |r| ≤ ln2/2 (Cody–Waite, two-part ln2).
    let t = xc.mul_add(std::f32::consts::LOG2_E, MAGIC_ROUND);
    let n = t - MAGIC_ROUND;
    let r = n.mul_add(-0.693_145_75, xc);
    let r = n.mul_add(-1.428_606_8e-6, r);
    // exp(r) by its Taylor polynomial to degree 7 (error < 2e-9 on |r| ≤ 0.347).
    let mut p = 1.984_127e-4_f32;
    p = p.mul_add(r, 1.388_888_9e-3);
    p = p.mul_add(r, 8.333_334e-3);
    p = p.mul_add(r, 4.166_666_8e-2);
    p = p.mul_add(r, 0.166_666_67);
    p = p.mul_add(r, 0.5);
    p = p.mul_add(r, 1.0);
    p = p.mul_add(r, 1.0);
    let y = p * pow2_of_rounded(t);
    if x < EXP_LO { 0.0 } else { y }
}

/// Above this `|x|/√2` GELU's `1 + erf` is taken as exactly 2 (x > 0) or 0 (x < 0): `erfc(3.93)`
/// is 2.7e-8, under half an ulp of 1 (3.0e-8), so `erf` rounds to ±1 in `f32` there (torch's GELU is also
/// exactly 0 there, and NaN at −∞).
const GELU_ERFC_CUT: f32 = 3.93;

/// `ln erfc(a)` on `[0, 3.93]` as a polynomial of degree 9 in `a` (lowest coefficient first),
/// fitted by iteratively reweighted least squares to minimise the absolute error of
/// `erfc(a) = e^(P(a))` (weight `erfc(a)`): 2.2e-9 with the fit's f64 coefficients, 1.5e-8 with
/// them rounded to these f32 values (both in exact arithmetic).
const LN_ERFC: [f32; 10] = [
    2.148_798_5e-9,
    -1.128_379_5,
    -0.636_615_3,
    -0.102_803_03,
    1.922_605_6e-2,
    4.698_210_3e-5,
    -1.567_618e-3,
    5.838_668e-4,
    -1.050_571_5e-4,
    7.949_516e-6,
];

/// `e^r − 1 − r` on `|r| ≤ ln2 / 2` as `r²·Q(r)`, Q of degree 4 (the coefficients of `r²` to `r⁶`
/// of a relative-error fit of `e^r` of degree 6: 1.7e-8 relative in exact arithmetic with these
/// f32 coefficients).
const EXP_Q: [f32; 5] = [
    0.499_999_9,
    0.166_664_2,
    4.166_822_5e-2,
    8.374_816e-3,
    1.383_683_6e-3,
];

/// Exact-form GELU `0.5·x·(1 + erf(x/√2))`, with `1 + erf(z)` computed as `erfc(−z)`: for
/// `a = |z|`, `erfc(a) = e^(P(a))` (`LN_ERFC`), and GELU is `(x/2)·erfc(a)` for `z < 0` and
/// `x − (x/2)·erfc(a)` otherwise, one fused step. One polynomial and one exponential per element,
/// branch-free (an accurate `erf` needs two pieces: a polynomial near 0 and `e^(−z²)·erfcx`),
/// both evaluated with short dependency chains (Estrin's scheme): a loop of GELUs is
/// latency-bound, since the out-of-order window holds only a few iterations of it.
///
/// Accuracy (tested against f64 on `[-12, 12]`): within `1.1e-7·|x|` of GELU (the measure of
/// torch's, whose `erf` is within 1.5e-7), within 2 ulp for `x > 0`, and for `−3 < x < 0` within
/// 2e-6 relative, where `1 + erf` rounded in `f32` (torch's form) loses up to 1e-5. Exactly 0 for
/// `x/√2 ≤ −3.93` and `x` for `x/√2 ≥ 3.93`; NaN in gives NaN out, GELU(∞) = ∞ and
/// GELU(−∞) = NaN (∞·0), as torch.
#[inline(always)]
pub fn gelu_erf_f32(x: f32) -> f32 {
    let z = x * std::f32::consts::FRAC_1_SQRT_2;
    let a = f32::from_bits(z.to_bits() & 0x7fff_ffff);
    // P(a) by Estrin's scheme.
    let c = &LN_ERFC;
    let a2 = a * a;
    let a4 = a2 * a2;
    let a8 = a4 * a4;
    let q01 = c[1].mul_add(a, c[0]);
    let q23 = c[3].mul_add(a, c[2]);
    let q45 = c[5].mul_add(a, c[4]);
    let q67 = c[7].mul_add(a, c[6]);
    let q89 = c[9].mul_add(a, c[8]);
    let q03 = q23.mul_add(a2, q01);
    let q47 = q67.mul_add(a2, q45);
    let p = q89.mul_add(a8, q47.mul_add(a4, q03));
    // e^p for p ∈ [−17.4, 2.2e-9]: p = n·ln2 + r with one-part ln2 (its error, n·1.4e-9, matters only
    // where erfc is tiny), then 2^n·(1 + (r + r²·Q(r))) with one final rounding.
    let t = p.mul_add(std::f32::consts::LOG2_E, MAGIC_ROUND);
    let n = t - MAGIC_ROUND;
    let r = n.mul_add(-std::f32::consts::LN_2, p);
    let r2 = r * r;
    let q = EXP_Q;
    let q01 = q[1].mul_add(r, q[0]);
    let q23 = q[3].mul_add(r, q[2]);
    let q24 = q[4].mul_add(r2, q23);
    let inner = q24.mul_add(r2, q01).mul_add(r2, r);
    let scale = pow2_of_rounded(t);
    let e = inner.mul_add(scale, scale);
    // GELU = h·(1 + erf(z)) with h = x/2 is h·erfc for z < 0 and x − h·erfc otherwise: one
    // fused step s·erfc + u. Past the cut (and for NaN) p may leave the exponential's range, so
    // both erfc and s are set to 0 there; u = x·0 for z < 0 keeps GELU(−∞) = NaN.
    let h = x * 0.5;
    let inside = a < GELU_ERFC_CUT;
    let erfc = if inside { e } else { 0.0 };
    let (s, u) = if z < 0.0 { (h, x * 0.0) } else { (-h, x) };
    let s = if inside { s } else { 0.0 };
    s.mul_add(erfc, u)
}
