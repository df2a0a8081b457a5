//! The kernel flags shared by `estimate`, `batch` and `golden`: `--precision f32|bf16`, `--isa`
//! (a cap on the instruction sets) and `--bf16 hardware|emulated` (`docs/CLI.md`). They fill the
//! configuration's `precision`, `kernels.isa` and `kernels.bf16`; the library reads no
//! environment variable.

use clap::Args;
use unipose9d::model::kernels::select::{Bf16Choice, IsaCap};
use unipose9d::model::{KernelConfig, Precision};

/// `--precision`, `--isa` and `--bf16`.
#[derive(Args, Clone, Debug, Default)]
pub struct KernelArgs {
    /// Precision of the large matrix products: f32 (default) or bf16 (AMX tiles or AVX512-BF16
    /// where the CPU has them, else f32; accumulation and everything else stay f32).
    #[arg(long, value_parser = parse_precision)]
    pub precision: Option<Precision>,
    /// Highest instruction set the kernels may use: auto (default), scalar, avx2, avx512,
    /// avx512-bf16, amx. Never enables one the CPU lacks.
    #[arg(long, value_parser = parse_isa)]
    pub isa: Option<IsaCap>,
    /// How --precision bf16 runs: hardware (default: AMX, else AVX512-BF16, else f32) or
    /// emulated (the bf16 rounding of weights and activations on the f32 kernels, on any CPU;
    /// for accuracy studies, slower than f32).
    #[arg(long, value_parser = parse_bf16)]
    pub bf16: Option<Bf16Choice>,
}

/// Parses `f32` / `bf16`.
pub fn parse_precision(s: &str) -> Result<Precision, String> {
    match s {
        "f32" => Ok(Precision::F32),
        "bf16" => Ok(Precision::Bf16),
        _ => Err(format!("unknown precision {s:?} (f32, bf16)")),
    }
}

fn parse_isa(s: &str) -> Result<IsaCap, String> {
    IsaCap::parse(s)
        .ok_or_else(|| format!("unknown isa {s:?} (auto, scalar, avx2, avx512, avx512-bf16, amx)"))
}

fn parse_bf16(s: &str) -> Result<Bf16Choice, String> {
    Bf16Choice::parse(s).ok_or_else(|| format!("unknown bf16 choice {s:?} (hardware, emulated)"))
}

impl KernelArgs {
    /// Overrides `precision`, `kernels.isa` and `kernels.bf16` where the flags are given, and
    /// warns on stderr when bf16 emulation is asked for at precision f32 (it would do nothing).
    pub fn apply(&self, precision: &mut Precision, kernels: &mut KernelConfig) {
        if let Some(p) = self.precision {
            *precision = p;
        }
        if let Some(isa) = self.isa {
            kernels.isa = isa;
        }
        if let Some(b) = self.bf16 {
            kernels.bf16 = b;
        }
        if kernels.bf16 == Bf16Choice::Emulated && *precision == Precision::F32 {
            eprintln!(
                "warning: bf16 emulation (--bf16 emulated / kernels.bf16) has no effect at \
                 precision f32; add --precision bf16 to run the bf16 tier"
            );
        }
    }
}
