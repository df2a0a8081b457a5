//! The kernel flags shared by `estimate`, `batch` and `golden`: `--precision f32|bf16` and
//! `--isa` (a cap on the instruction sets, `docs/CLI.md`). They fill the configuration's
//! `precision` and `kernels.isa`; the library reads no environment variable.

use clap::Args;
use unipose9d::model::kernels::select::IsaCap;
use unipose9d::model::{KernelConfig, Precision};

/// `--precision` and `--isa`.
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

impl KernelArgs {
    /// Overrides `precision` and `kernels.isa` where the flags are given.
    pub fn apply(&self, precision: &mut Precision, kernels: &mut KernelConfig) {
        if let Some(p) = self.precision {
            *precision = p;
        }
        if let Some(isa) = self.isa {
            kernels.isa = isa;
        }
    }
}
