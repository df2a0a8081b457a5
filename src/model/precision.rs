//! The arithmetic precision of the network's large matrix products (`docs/ARCHITECTURE.md`).
//!
//! `F32` is the reference precision and the default. `Bf16` rounds the operands of the large
//! matrix products to bfloat16 and accumulates in f32; everything else stays f32.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::Error;

/// Precision of the network's large matrix products.
///
/// ```
/// use unipose9d::model::Precision;
/// assert_eq!("bf16".parse::<Precision>()?, Precision::Bf16);
/// assert_eq!(Precision::default().to_string(), "f32");
/// # Ok::<(), unipose9d::Error>(())
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f32 operands and accumulation (the reference).
    #[default]
    F32,
    /// bf16 operands, f32 accumulation.
    Bf16,
}

impl Precision {
    /// The name used in configs, on the command line and in output JSON.
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Precision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "f32" => Ok(Precision::F32),
            "bf16" => Ok(Precision::Bf16),
            _ => Err(Error::Config {
                message: format!("unknown precision {s:?} (f32, bf16)"),
            }),
        }
    }
}
