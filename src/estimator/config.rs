//! The estimator's settings: preprocessing, pairs, sampler, RANSAC, seed and precision, with
//! the `paper` and `fast` presets (`docs/ARCHITECTURE.md`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::geometry::{HypothesisConfig, RansacConfig};
use crate::model::{KernelConfig, Kernels, Precision};
use crate::preprocess::PreprocessConfig;
use crate::sampler::SamplerConfig;
use crate::{Error, Result};

/// Everything the estimator does besides the network weights. `Default` = the paper / `docs/CONVENTIONS.md`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// CONVENTIONS §2. `image_size` is replaced by the weights' model config at load time.
    pub preprocess: PreprocessConfig,
    /// Pairs per object `T` (2048, CONVENTIONS §6).
    pub num_pairs: usize,
    /// CONVENTIONS §7.
    pub sampler: SamplerConfig,
    /// CONVENTIONS §8.
    pub ransac: RansacConfig,
    /// Seed of the per-object generators ([`crate::estimator`] module docs).
    pub seed: u64,
    /// Precision of the network's large matrix products (`f32`, the default, or `bf16`: AMX
    /// tiles or AVX512-BF16 where the CPU has them, else f32; see [`Kernels`]).
    pub precision: Precision,
    /// Which kernels and instruction sets run (fast/candle ops, packed/gemm Linear, ISA cap).
    pub kernels: KernelConfig,
    /// Worker threads of the estimator's own thread pool; `None` = one per core (rayon's
    /// default, `RAYON_NUM_THREADS` if set). The estimator never runs on rayon's global pool.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
    /// Up to this many distinct ranked pose hypotheses per object (1; `Estimate::hypotheses`,
    /// [`crate::geometry::hypotheses`]). 1 gives exactly the single-pose result.
    pub hypotheses: usize,
    /// How hypotheses are told apart (`docs/ARCHITECTURE.md`, "Pose hypotheses").
    pub hypothesis: HypothesisConfig,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            preprocess: PreprocessConfig::default(),
            num_pairs: 2048,
            sampler: SamplerConfig::default(),
            ransac: RansacConfig::default(),
            seed: 0,
            hypotheses: 1,
            hypothesis: HypothesisConfig::default(),
            precision: Precision::F32,
            kernels: KernelConfig::default(),
            threads: None,
        }
    }
}

/// Largest number of pairs per object (each pair goes through the pair encoder and the sampler).
pub const MAX_PAIRS: usize = 1 << 16;

impl EstimatorConfig {
    /// The paper's setting (same as `Default`).
    pub fn paper() -> Self {
        Self::default()
    }
    /// A preview setting: 1024 pairs, 8 × 2 sampler steps, 128 hypotheses per hop.
    pub fn fast() -> Self {
        EstimatorConfig {
            num_pairs: 1024,
            sampler: SamplerConfig::fast(),
            ransac: RansacConfig::fast(),
            ..Self::default()
        }
    }
    /// The preset called `name` (`paper` or `fast`).
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" | "default" => Ok(Self::paper()),
            "fast" => Ok(Self::fast()),
            _ => Err(Error::Config {
                message: format!("unknown estimator preset {name:?} (paper, fast)"),
            }),
        }
    }
    /// Reads a JSON config file (fields left out take the defaults); errors name the file.
    pub fn from_json_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let cfg: Self = serde_json::from_str(&text)
            .map_err(|e| Error::bad_file(path, format!("not a valid estimator config: {e}")))?;
        cfg.validate()
            .map_err(|e| Error::bad_file(path, e.to_string()))?;
        Ok(cfg)
    }
    /// The kernels `precision` and `kernels` resolve to on this CPU.
    pub fn resolved_kernels(&self) -> Kernels {
        Kernels::new(&self.kernels, self.precision)
    }
    /// Parses a JSON config (fields left out take the defaults) and validates it.
    pub fn from_json_str(text: &str) -> Result<Self> {
        let cfg: Self = serde_json::from_str(text).map_err(|e| Error::Config {
            message: format!("not a valid estimator config: {e}"),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }
    /// Checks every part.
    pub fn validate(&self) -> Result<()> {
        if self.threads == Some(0) {
            return Err(Error::Config {
                message: "threads must be at least 1 (leave it out for one per core)".into(),
            });
        }
        self.preprocess.validate()?;
        self.sampler.validate()?;
        self.ransac.validate()?;
        self.hypothesis.validate(self.hypotheses)?;
        if !(2..=MAX_PAIRS).contains(&self.num_pairs) {
            return Err(Error::Config {
                message: format!(
                    "num_pairs must be in 2..={MAX_PAIRS}, got {}",
                    self.num_pairs
                ),
            });
        }
        if self.preprocess.num_points < 2 {
            return Err(Error::Config {
                message: "preprocess.num_points must be ≥ 2 to form pairs".into(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_roundtrip_and_presets() {
        let c = EstimatorConfig::fast();
        let s = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<EstimatorConfig>(&s).unwrap(), c);
        assert_eq!(
            serde_json::from_str::<EstimatorConfig>("{}").unwrap(),
            EstimatorConfig::default()
        );
        assert!(EstimatorConfig::preset("nope").is_err());
        let bad = EstimatorConfig {
            num_pairs: 1,
            ..EstimatorConfig::default()
        };
        assert!(bad.validate().is_err());
    }
}
