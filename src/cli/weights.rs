//! Which weights a subcommand loads: `--weights FILE`, else the `UNIPOSE9D_WEIGHTS` environment
//! variable (both through clap), else the default model compiled into the binary (feature
//! `embedded-weights`, on by default; `unipose9d::model::embedded`). Documented in docs/CLI.md.

use std::path::{Path, PathBuf};

use anyhow::Context;
use unipose9d::estimator::{Estimator, EstimatorConfig};

/// How the loaded weights are named in outputs (the file, or the compiled-in model).
pub fn describe(weights: Option<&Path>) -> String {
    match weights {
        Some(p) => p.display().to_string(),
        None => embedded_name().to_string(),
    }
}

#[cfg(feature = "embedded-weights")]
fn embedded_name() -> &'static str {
    unipose9d::model::embedded::NAME
}

#[cfg(not(feature = "embedded-weights"))]
fn embedded_name() -> &'static str {
    "<none>"
}

/// Loads `weights` (a safetensors file) or, when `None`, the compiled-in default model.
pub fn load_estimator(
    weights: Option<&PathBuf>,
    cfg: EstimatorConfig,
) -> anyhow::Result<Estimator> {
    match weights {
        Some(p) => {
            Estimator::load(p, cfg).with_context(|| format!("loading weights {}", p.display()))
        }
        None => load_embedded(cfg),
    }
}

#[cfg(feature = "embedded-weights")]
fn load_embedded(cfg: EstimatorConfig) -> anyhow::Result<Estimator> {
    use unipose9d::model::embedded::{DEFAULT_WEIGHTS, NAME};
    Ok(Estimator::from_static_bytes(DEFAULT_WEIGHTS, NAME, cfg)?)
}

#[cfg(not(feature = "embedded-weights"))]
fn load_embedded(_: EstimatorConfig) -> anyhow::Result<Estimator> {
    anyhow::bail!(
        "no weights: give --weights FILE or set UNIPOSE9D_WEIGHTS (this binary was built without \
         the embedded-weights feature)"
    )
}

/// The header of the compiled-in default model.
#[cfg(feature = "embedded-weights")]
pub fn embedded_header() -> anyhow::Result<unipose9d::model::loader::Header> {
    Ok(unipose9d::model::loader::header_from_bytes(
        unipose9d::model::embedded::DEFAULT_WEIGHTS,
        Path::new(unipose9d::model::embedded::NAME),
    )?)
}

/// Without the compiled-in model there is no header to read.
#[cfg(not(feature = "embedded-weights"))]
pub fn embedded_header() -> anyhow::Result<unipose9d::model::loader::Header> {
    anyhow::bail!("no weights: give --weights FILE or set UNIPOSE9D_WEIGHTS")
}
