//! The library API: one RGB-D frame, its intrinsics and instance masks in, one 9D pose per mask
//! out (paper §3, Fig. 2; SPEC §2, §6–§9).
//!
//! [`Estimator::load`] reads the weights once (memory-mapped safetensors, `docs/WEIGHTS.md`);
//! [`Estimator::estimate`] then runs, for every mask of a frame:
//! 1. preprocessing ([`crate::preprocess`], SPEC §2): valid points, `N` sampled points, ROI crop;
//! 2. the network up to the pair features and box sizes ([`UniPose9DNet::encode`], once per
//!    object), with `T` random pairs;
//! 3. the GM-ODE sampler ([`crate::sampler`], SPEC §7) over **all pairs of all objects at once**:
//!    the NOCS head's pair columns are computed once per pair, φ(t) once per step
//!    ([`crate::model::heads::NocsHead::forward_split`]);
//! 4. scale calibration and N-hop RANSAC Kabsch–Umeyama per object ([`crate::geometry`], SPEC §8).
//!
//! An object that fails (empty mask, too few depth points, degenerate NOCS, …) gets its own
//! `Err`; the other objects still come out.
//!
//! # Randomness (SPEC §9)
//! Object `k` of a call uses its own generator: `ChaCha8Rng::seed_from_u64(seed)` with
//! `set_stream(k)`, so an object's draws do not depend on the other masks or on the thread
//! count. From that generator, in this order:
//! 1. point indices ([`crate::preprocess::sample_indices`]);
//! 2. `T` pairs: for each pair `i1 = below(N)`, `j = below(N − 1)`, `i2 = j + (j ≥ i1)`
//!    (uniform over ordered pairs with `i1 ≠ i2`; `below` = [`crate::preprocess::below`]);
//! 3. the initial noise, `T × 6` standard normals ([`crate::sampler::standard_normals`], row-major);
//! 4. after the sampler, the RANSAC hypotheses ([`crate::geometry::draw_hypotheses`] over the kept
//!    pairs).
//!
//! [`Estimator::estimate_replay`] and [`Estimator::estimate_prepared`] take all these draws as
//! inputs instead ("replay", for the golden cases).
//!
//! The module is split by job: [`config`] (the settings and presets), [`output`] (what comes
//! out), `run` (the four stages over all objects of a call) and `tensors` (the host ↔ tensor
//! conversions and the NOCS head as the sampler sees it).

mod config;
mod output;
mod run;
mod tensors;

use std::path::Path;

use crate::io::{Frame, Mask};
use crate::model::{ModelConfig, UniPose9DNet};
use crate::preprocess::Preprocessed;
use crate::{Error, Result};

pub use config::EstimatorConfig;
pub use output::{Draws, Estimate, StageTimings, Trace};
pub use run::draw_pairs;
pub use tensors::network_inputs;

/// A loaded model plus its configuration. `Send + Sync`: one estimator can serve many threads.
#[derive(Clone, Debug)]
pub struct Estimator {
    net: UniPose9DNet,
    model_config: ModelConfig,
    config: EstimatorConfig,
}

/// What feeds the pipeline for one object.
enum Source<'a> {
    Frame(&'a Frame, &'a Mask),
    Prepared(Preprocessed),
}

impl Estimator {
    /// Loads the weights (safetensors with the model config in its metadata, `docs/WEIGHTS.md`).
    pub fn load(weights: impl AsRef<Path>, config: EstimatorConfig) -> Result<Self> {
        let kernels = config.resolved_kernels();
        let (net, model_config) =
            crate::model::loader::load_network_with(weights.as_ref(), None, &kernels)?;
        Self::from_network(net, config).inspect(|e| debug_assert_eq!(e.model_config, model_config))
    }

    /// Wraps an already built network (e.g. golden weights from [`crate::model::golden_init`]).
    /// The network must have been built on the kernels the config resolves to
    /// ([`EstimatorConfig::resolved_kernels`], e.g. with
    /// [`crate::model::golden_init::golden_network_with`]): one estimator per choice.
    pub fn from_network(net: UniPose9DNet, mut config: EstimatorConfig) -> Result<Self> {
        let model_config = net.cfg.clone();
        config.preprocess.image_size = model_config.image_size;
        config.validate()?;
        let want = config.resolved_kernels();
        if *net.kernels() != want {
            return Err(Error::Config {
                message: format!(
                    "the network was built on {:?} but the config asks for {want:?}; build it \
                     with the config's resolved_kernels()",
                    net.kernels()
                ),
            });
        }
        Ok(Estimator {
            net,
            model_config,
            config,
        })
    }

    /// The kernels the network runs on (precision, bf16 path, ISA).
    pub fn kernels(&self) -> &crate::model::Kernels {
        self.net.kernels()
    }

    /// The estimator settings (with the model's image size).
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// The network configuration from the weights.
    pub fn model_config(&self) -> &ModelConfig {
        &self.model_config
    }

    /// One pose per mask, drawing everything from the configured seed (module docs).
    pub fn estimate(&self, frame: &Frame, masks: &[Mask]) -> Vec<Result<Estimate>> {
        self.estimate_with_seed(frame, masks, self.config.seed)
    }

    /// As [`Estimator::estimate`] with another seed.
    pub fn estimate_with_seed(
        &self,
        frame: &Frame,
        masks: &[Mask],
        seed: u64,
    ) -> Vec<Result<Estimate>> {
        let sources = masks.iter().map(|m| Source::Frame(frame, m)).collect();
        let draws = vec![None; masks.len()];
        strip(self.run(sources, draws, &streams(seed, masks.len()), false))
    }

    /// As [`Estimator::estimate`], object `k` drawing from `ChaCha8Rng::seed_from_u64(seeds[k])`
    /// on stream 0, i.e. exactly what `estimate_with_seed(frame, &[masks[k]], seeds[k])` gives
    /// for that object alone — but with all objects batched through the sampler. The batch
    /// runner uses it to keep per-object determinism (`tools::batch::object_seed`).
    pub fn estimate_with_seeds(
        &self,
        frame: &Frame,
        masks: &[Mask],
        seeds: &[u64],
    ) -> Result<Vec<Result<Estimate>>> {
        if seeds.len() != masks.len() {
            return Err(Error::ShapeMismatch {
                message: format!("{} masks but {} seeds", masks.len(), seeds.len()),
            });
        }
        let sources = masks.iter().map(|m| Source::Frame(frame, m)).collect();
        let draws = vec![None; masks.len()];
        let seeds: Vec<(u64, u64)> = seeds.iter().map(|&s| (s, 0)).collect();
        Ok(strip(self.run(sources, draws, &seeds, false)))
    }

    /// As [`Estimator::estimate`], also returning every draw and intermediate result (the draws
    /// replay to the same result through [`Estimator::estimate_replay`]).
    pub fn estimate_traced(&self, frame: &Frame, masks: &[Mask]) -> Vec<Result<(Estimate, Trace)>> {
        let n = masks.len();
        let sources = masks.iter().map(|m| Source::Frame(frame, m)).collect();
        let draws = vec![None; masks.len()];
        traced(self.run(sources, draws, &streams(self.config.seed, n), true))
    }

    /// Replay (SPEC §9): one pose per mask from the given draws, with traces. Empty
    /// `hypotheses` are drawn from the object's generator as usual.
    pub fn estimate_replay(
        &self,
        frame: &Frame,
        masks: &[Mask],
        draws: &[Draws],
    ) -> Result<Vec<Result<(Estimate, Trace)>>> {
        if draws.len() != masks.len() {
            return Err(Error::ShapeMismatch {
                message: format!("{} masks but {} draw sets", masks.len(), draws.len()),
            });
        }
        let n = masks.len();
        let sources = masks.iter().map(|m| Source::Frame(frame, m)).collect();
        let draws = draws.iter().cloned().map(Some).collect();
        Ok(traced(self.run(
            sources,
            draws,
            &streams(self.config.seed, n),
            true,
        )))
    }

    /// Replay from already preprocessed objects (the golden cases carry the network inputs);
    /// `draws[k].point_indices` is ignored.
    pub fn estimate_prepared(
        &self,
        prepared: Vec<Preprocessed>,
        draws: &[Draws],
    ) -> Result<Vec<Result<(Estimate, Trace)>>> {
        if draws.len() != prepared.len() {
            return Err(Error::ShapeMismatch {
                message: format!("{} objects but {} draw sets", prepared.len(), draws.len()),
            });
        }
        let n = prepared.len();
        let sources = prepared.into_iter().map(Source::Prepared).collect();
        let draws = draws.iter().cloned().map(Some).collect();
        Ok(traced(self.run(
            sources,
            draws,
            &streams(self.config.seed, n),
            true,
        )))
    }
}

fn strip(v: Vec<Result<(Estimate, Option<Trace>)>>) -> Vec<Result<Estimate>> {
    v.into_iter().map(|r| r.map(|(e, _)| e)).collect()
}

fn traced(v: Vec<Result<(Estimate, Option<Trace>)>>) -> Vec<Result<(Estimate, Trace)>> {
    v.into_iter()
        .map(|r| {
            r.and_then(|(e, t)| {
                t.map(|t| (e, t))
                    .ok_or_else(|| Error::invalid("trace", "not recorded"))
            })
        })
        .collect()
}

/// `(seed, k)` for objects `k = 0..n`: one seed, one stream per object (module docs).
fn streams(seed: u64, n: usize) -> Vec<(u64, u64)> {
    (0..n as u64).map(|k| (seed, k)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimator_is_send_and_sync() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<Estimator>();
    }
}
