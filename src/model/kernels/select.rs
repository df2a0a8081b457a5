//! Which kernels a network runs: chosen in the configuration ([`KernelConfig`] plus the
//! [`Precision`]) and resolved once against this CPU into a [`Kernels`] value that every layer
//! holds. There is no process-wide switch: two networks built with different choices run side by
//! side in one process (one `Estimator` per choice).
//!
//! - `ops`: our fast kernels (default) or candle's own ops (same math; cross-checks, benchmarks).
//! - `linear`: Linear weights packed once at load for our kernel (default) or kept as tensors for
//!   the `gemm` crate (side-by-side benchmarks).
//! - `isa`: a cap on the instruction sets, lowest first `scalar < avx2 < avx512 < avx512-bf16 <
//!   amx`; `auto` (default) is no cap. A cap never enables what the CPU lacks. The f32 kernels use
//!   at most AVX-512; with `precision: bf16` the large Linear layers use AMX tiles when the cap,
//!   the CPU and the OS allow, else AVX512-BF16 dot products, else they stay f32 (reported as
//!   [`MatmulPath::F32`], the "f32 fallback").
//! - `bf16`: `hardware` (default, the order above) or `emulated`: the bf16 tier's rounding on the
//!   f32 kernels on any CPU ([`MatmulPath::Emulated`]; accuracy studies and tests, slower than
//!   f32).
//!
//! Numerics of each path: `docs/ARCHITECTURE.md` ("Precision tiers").

use serde::{Deserialize, Serialize};

use super::simd::Isa;
use crate::model::Precision;

/// Our fast kernels or candle's own ops.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OpsChoice {
    /// Vectorized LayerNorm / GELU / softmax, fused attention, packed Linear (default).
    #[default]
    Fast,
    /// candle's ops (reference implementation, slower).
    Candle,
}

/// How Linear weights are held (with the fast ops).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinearChoice {
    /// Packed once at load for our microkernels (default).
    #[default]
    Packed,
    /// Kept as tensors and multiplied by the `gemm` crate (benchmarks).
    Gemm,
}

/// The highest instruction-set level the kernels may use (a cap; `Auto` = none).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IsaCap {
    /// Portable code only.
    Scalar,
    /// x86-64 AVX2 + FMA.
    Avx2,
    /// x86-64 AVX-512 (f32 kernels), no bf16 instructions.
    Avx512,
    /// AVX-512 plus AVX512-BF16 dot products (bf16 Linear layers), no AMX.
    #[serde(rename = "avx512-bf16")]
    Avx512Bf16,
    /// Everything up to AMX tiles.
    Amx,
    /// The best the CPU supports (default).
    #[default]
    Auto,
}

impl IsaCap {
    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            IsaCap::Scalar => "scalar",
            IsaCap::Avx2 => "avx2",
            IsaCap::Avx512 => "avx512",
            IsaCap::Avx512Bf16 => "avx512-bf16",
            IsaCap::Amx => "amx",
            IsaCap::Auto => "auto",
        }
    }

    /// Parses [`IsaCap::name`].
    pub fn parse(s: &str) -> Option<Self> {
        [
            IsaCap::Scalar,
            IsaCap::Avx2,
            IsaCap::Avx512,
            IsaCap::Avx512Bf16,
            IsaCap::Amx,
            IsaCap::Auto,
        ]
        .into_iter()
        .find(|c| c.name() == s)
    }
}

/// How the bf16 tier runs its large products.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Bf16Choice {
    /// AMX tiles, else AVX512-BF16 dot products, else the f32 fallback (default).
    #[default]
    Hardware,
    /// The tier's rounding (weights and activations to bf16, products and sums in f32) on the
    /// f32 kernels, on any CPU ([`MatmulPath::Emulated`]): the bf16 tier's numbers where the CPU
    /// has no bf16 instructions, for accuracy studies and tests. Slower than f32.
    Emulated,
}

impl Bf16Choice {
    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Bf16Choice::Hardware => "hardware",
            Bf16Choice::Emulated => "emulated",
        }
    }

    /// Parses [`Bf16Choice::name`].
    pub fn parse(s: &str) -> Option<Self> {
        [Bf16Choice::Hardware, Bf16Choice::Emulated]
            .into_iter()
            .find(|c| c.name() == s)
    }
}

/// The kernel choices of a configuration (`EstimatorConfig::kernels`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KernelConfig {
    pub ops: OpsChoice,
    pub linear: LinearChoice,
    pub isa: IsaCap,
    /// How `precision: bf16` runs (ignored in f32).
    pub bf16: Bf16Choice,
}

impl KernelConfig {
    /// The defaults with the bf16 tier emulated ([`Bf16Choice::Emulated`]): with
    /// `precision: bf16`, the tier's rounding on the f32 kernels on any CPU.
    ///
    /// ```
    /// use unipose9d::model::kernels::select::Bf16Choice;
    /// use unipose9d::model::{KernelConfig, Kernels, MatmulPath, Precision};
    /// let cfg = KernelConfig::bf16_emulated();
    /// assert_eq!(cfg.bf16, Bf16Choice::Emulated);
    /// assert_eq!(Kernels::new(&cfg, Precision::Bf16).matmul(), MatmulPath::Emulated);
    /// ```
    pub fn bf16_emulated() -> Self {
        KernelConfig {
            bf16: Bf16Choice::Emulated,
            ..KernelConfig::default()
        }
    }
}

/// What the large Linear layers run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MatmulPath {
    /// f32 FMA kernels (precision f32, or the bf16 tier's fallback).
    F32,
    /// bf16 inputs, f32 accumulation, AVX512-BF16 `vdpbf16ps`.
    #[serde(rename = "avx512-bf16")]
    Avx512Bf16,
    /// bf16 inputs, f32 accumulation, AMX tiles (`tdpbf16ps`).
    Amx,
    /// bf16-rounded inputs, products and sums in f32 on the f32 kernels (any CPU; only when the
    /// configuration asks for it, [`Bf16Choice::Emulated`]).
    #[serde(rename = "bf16-emulated")]
    Emulated,
}

impl MatmulPath {
    /// `"f32"`, `"avx512-bf16"` or `"amx"`.
    pub fn name(self) -> &'static str {
        match self {
            MatmulPath::F32 => "f32",
            MatmulPath::Avx512Bf16 => "avx512-bf16",
            MatmulPath::Amx => "amx",
            MatmulPath::Emulated => "bf16-emulated",
        }
    }

    /// Whether this CPU (and OS, for AMX) can run it.
    pub fn supported(self) -> bool {
        match self {
            MatmulPath::F32 => true,
            MatmulPath::Avx512Bf16 => avx512_bf16_supported(),
            MatmulPath::Amx => amx_supported(),
            MatmulPath::Emulated => true,
        }
    }
}

/// The resolved choice a network is built with and every layer carries (small, `Copy`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernels {
    fast: bool,
    packed: bool,
    isa: Isa,
    matmul: MatmulPath,
    precision: Precision,
}

impl Default for Kernels {
    /// Fast ops, packed Linear, the best ISA of this CPU, f32.
    fn default() -> Self {
        Kernels::new(&KernelConfig::default(), Precision::F32)
    }
}

impl Kernels {
    /// Resolves `cfg` and `precision` against this CPU.
    pub fn new(cfg: &KernelConfig, precision: Precision) -> Self {
        let cap = cfg.isa;
        let isa = [
            (Isa::Avx512, IsaCap::Avx512),
            (Isa::Avx2, IsaCap::Avx2),
            (Isa::Scalar, IsaCap::Scalar),
        ]
        .into_iter()
        .find(|(isa, need)| *need <= cap && isa.supported())
        .map_or(Isa::Scalar, |(isa, _)| isa);
        let fast = cfg.ops == OpsChoice::Fast;
        let packed = fast && cfg.linear == LinearChoice::Packed;
        let matmul = if precision == Precision::Bf16 && packed && cfg.bf16 == Bf16Choice::Emulated {
            MatmulPath::Emulated
        } else if precision == Precision::Bf16 && packed {
            [
                (MatmulPath::Amx, IsaCap::Amx),
                (MatmulPath::Avx512Bf16, IsaCap::Avx512Bf16),
            ]
            .into_iter()
            .find(|(p, need)| *need <= cap && p.supported())
            .map_or(MatmulPath::F32, |(p, _)| p)
        } else {
            MatmulPath::F32
        };
        Kernels {
            fast,
            packed,
            isa,
            matmul,
            precision,
        }
    }

    /// candle's ops everywhere (the reference the fast kernels are checked against).
    pub fn candle() -> Self {
        let cfg = KernelConfig {
            ops: OpsChoice::Candle,
            ..KernelConfig::default()
        };
        Kernels::new(&cfg, Precision::F32)
    }

    /// Whether our fast kernels run (else candle's ops).
    pub fn fast(&self) -> bool {
        self.fast
    }

    /// Whether Linear weights are packed for our kernel (else tensors for `gemm`).
    pub fn packed(&self) -> bool {
        self.packed
    }

    /// The instruction set of the f32 kernels.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// What the large Linear layers run on.
    pub fn matmul(&self) -> MatmulPath {
        self.matmul
    }

    /// The precision asked for (the path actually run is [`Kernels::matmul`]).
    pub fn precision(&self) -> Precision {
        self.precision
    }
}

/// What a network runs on, as written in output JSON and printed by `unipose9d info`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct KernelReport {
    /// The precision asked for.
    pub precision: Precision,
    /// What the large Linear layers ran on: `amx`, `avx512-bf16`, `bf16-emulated` (asked for in
    /// the configuration) or `f32` (the f32 kernels, or the bf16 tier's fallback on a CPU without
    /// bf16 instructions).
    pub matmul: MatmulPath,
    /// The f32 kernels' instruction set (`scalar`, `avx2`, `avx512`).
    pub isa: &'static str,
    /// `fast` or `candle` ops.
    pub ops: &'static str,
}

impl Kernels {
    /// The summary for output files.
    pub fn report(&self) -> KernelReport {
        KernelReport {
            precision: self.precision,
            matmul: self.matmul,
            isa: match self.isa {
                Isa::Scalar => "scalar",
                Isa::Avx2 => "avx2",
                Isa::Avx512 => "avx512",
            },
            ops: if self.fast { "fast" } else { "candle" },
        }
    }
}

/// Whether the CPU has AVX512-BF16 (with the AVX-512 the kernel also uses).
pub fn avx512_bf16_supported() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        Isa::Avx512.supported() && is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether AMX bf16 tiles can be used: the CPU has AMX-TILE and AMX-BF16 (plus AVX512-BF16 for
/// converting the activations) and, on Linux, the kernel granted this process the tile-data
/// state (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`, asked once per process; the
/// answer is a fact about the machine, cached like `is_x86_feature_detected!`).
pub fn amx_supported() -> bool {
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    {
        // Asked once: CPUID is a trap to the hypervisor in a virtual machine, and this is asked
        // on every bf16 product.
        static USABLE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *USABLE.get_or_init(|| {
            avx512_bf16_supported() && cpu_has_amx_bf16() && request_amx_permission()
        })
    }
    #[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
    {
        false
    }
}

/// CPUID leaf 7: AMX-TILE (EDX bit 24) and AMX-BF16 (EDX bit 22). (`is_x86_feature_detected!`
/// does not know AMX on stable Rust yet.)
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn cpu_has_amx_bf16() -> bool {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    // SAFETY: CPUID exists on every x86-64 CPU; leaf 7 is read only when leaf 0 reports it.
    #[allow(unused_unsafe)]
    let edx = unsafe {
        if __cpuid(0).eax < 7 {
            return false;
        }
        __cpuid_count(7, 0).edx
    };
    edx & (1 << 24) != 0 && edx & (1 << 22) != 0
}

/// Asks Linux for the AMX tile-data state; `true` when granted (then checked back).
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn request_amx_permission() -> bool {
    const ARCH_GET_XCOMP_PERM: libc::c_long = 0x1022;
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: arch_prctl with these codes only reads/writes the process's permission bits and
    // the u64 we pass; it has no other effect on memory.
    unsafe {
        if libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        ) != 0
        {
            return false;
        }
        let mut bits: u64 = 0;
        if libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_GET_XCOMP_PERM,
            &mut bits as *mut u64,
        ) != 0
        {
            return false;
        }
        bits & (1 << XFEATURE_XTILEDATA) != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caps_resolve_in_order_and_never_enable_missing_features() {
        let k = |isa, p| {
            Kernels::new(
                &KernelConfig {
                    isa,
                    ..Default::default()
                },
                p,
            )
        };
        assert_eq!(k(IsaCap::Scalar, Precision::F32).isa(), Isa::Scalar);
        assert_eq!(k(IsaCap::Scalar, Precision::Bf16).matmul(), MatmulPath::F32);
        assert_eq!(k(IsaCap::Avx512, Precision::Bf16).matmul(), MatmulPath::F32);
        assert_eq!(k(IsaCap::Auto, Precision::F32).matmul(), MatmulPath::F32);
        let want = |p: MatmulPath| if p.supported() { p } else { MatmulPath::F32 };
        assert_eq!(
            k(IsaCap::Avx512Bf16, Precision::Bf16).matmul(),
            want(MatmulPath::Avx512Bf16)
        );
        let best = [MatmulPath::Amx, MatmulPath::Avx512Bf16]
            .into_iter()
            .find(|p| p.supported())
            .unwrap_or(MatmulPath::F32);
        assert_eq!(k(IsaCap::Auto, Precision::Bf16).matmul(), best);
        assert_eq!(k(IsaCap::Amx, Precision::Bf16).matmul(), best);
        assert!(k(IsaCap::Auto, Precision::F32).isa().supported());
        let candle = Kernels::candle();
        assert!(!candle.fast() && !candle.packed());
        // Emulation is asked for, on any CPU and under any cap; never in f32 or without packing.
        let emulated = |isa, linear, p| {
            let cfg = KernelConfig {
                isa,
                linear,
                bf16: Bf16Choice::Emulated,
                ..Default::default()
            };
            Kernels::new(&cfg, p).matmul()
        };
        let packed = LinearChoice::Packed;
        assert_eq!(emulated(IsaCap::Scalar, packed, Precision::Bf16), MatmulPath::Emulated);
        assert_eq!(emulated(IsaCap::Auto, packed, Precision::Bf16), MatmulPath::Emulated);
        assert_eq!(emulated(IsaCap::Auto, packed, Precision::F32), MatmulPath::F32);
        assert_eq!(emulated(IsaCap::Auto, LinearChoice::Gemm, Precision::Bf16), MatmulPath::F32);
    }

    #[test]
    fn config_names_round_trip() {
        let cfg: KernelConfig =
            serde_json::from_str(r#"{"ops":"candle","linear":"gemm","isa":"avx512-bf16"}"#)
                .unwrap();
        assert_eq!(cfg.isa, IsaCap::Avx512Bf16);
        assert_eq!(cfg.linear, LinearChoice::Gemm);
        assert_eq!(cfg.ops, OpsChoice::Candle);
        for c in ["scalar", "avx2", "avx512", "avx512-bf16", "amx", "auto"] {
            assert_eq!(IsaCap::parse(c).unwrap().name(), c);
        }
        assert_eq!(cfg.bf16, Bf16Choice::Hardware);
        let cfg: KernelConfig = serde_json::from_str(r#"{"bf16":"emulated"}"#).unwrap();
        assert_eq!(cfg.bf16, Bf16Choice::Emulated);
        for c in ["hardware", "emulated"] {
            assert_eq!(Bf16Choice::parse(c).unwrap().name(), c);
        }
        assert!(serde_json::from_str::<KernelConfig>(r#"{"bf16":"fast"}"#).is_err());
        assert_eq!(
            serde_json::to_string(&MatmulPath::Emulated).unwrap(),
            format!("\"{}\"", MatmulPath::Emulated.name())
        );
        assert!(serde_json::from_str::<KernelConfig>(r#"{"isa":"sse"}"#).is_err());
    }

    /// This CPU's report in the test log; where /proc/cpuinfo says the CPU has AMX, the OS must
    /// grant it here (Linux ≥ 5.16), so the AMX path is really exercised on such machines.
    #[test]
    fn amx_is_granted_where_the_cpu_has_it() {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let has = |f: &str| cpuinfo.split_whitespace().any(|w| w == f);
        eprintln!(
            "cpu: amx_bf16 {} avx512_bf16 {}; paths: amx {} avx512-bf16 {}",
            has("amx_bf16"),
            has("avx512_bf16"),
            MatmulPath::Amx.supported(),
            MatmulPath::Avx512Bf16.supported()
        );
        if std::env::var_os("UNIPOSE9D_EMULATED_CPU").is_some() {
            assert!(!MatmulPath::Amx.supported());
            return;
        }
        if has("amx_bf16") && has("amx_tile") && has("avx512_bf16") {
            assert!(MatmulPath::Amx.supported());
        }
        if has("avx512_bf16") {
            assert!(MatmulPath::Avx512Bf16.supported());
        }
    }
}
