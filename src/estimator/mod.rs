//! The library API: one RGB-D frame, its intrinsics and instance masks in, one 9D pose per mask
//! out (paper §3, Fig. 2; CONVENTIONS §2, §6–§9).
//!
//! [`Estimator::load`] reads the weights once (memory-mapped safetensors, `docs/WEIGHTS.md`);
//! [`Estimator::estimate`] then runs, for every mask of a frame (objects in parallel over the
//! rayon pool, each object's stages in order):
//! 1. preprocessing ([`crate::preprocess`], CONVENTIONS §2): valid points, `N` sampled points, ROI crop;
//! 2. the network up to the pair features and box sizes ([`UniPose9DNet::encode`], once per
//!    object), with `T` random pairs;
//! 3. the GM-ODE sampler ([`crate::sampler`], CONVENTIONS §7) over the object's pairs: the NOCS head's
//!    pair columns are computed once per pair, φ(t) once per step
//!    ([`crate::model::heads::NocsHead::forward_split`]);
//! 4. scale calibration and N-hop RANSAC Kabsch–Umeyama per object ([`crate::geometry`], CONVENTIONS §8).
//!
//! An object that fails (empty mask, too few depth points, degenerate NOCS, …) gets its own
//! `Err`; the other objects still come out.
//!
//! # Randomness (CONVENTIONS §9)
//! Object `k` of a call uses its own generator, `ChaCha8Rng::seed_from_u64(s_k)` on stream 0,
//! with `s_k = object_seed(seed, "0", 0, Some(k))` ([`crate::rng::object_seed`], the one seed
//! rule that `batch` and the bindings share; `estimate_with_seeds` takes the `s_k` directly), so
//! an object's draws do not depend on the other masks or on the thread count. The replay entry
//! points (`estimate_replay`, `estimate_prepared`) keep the conformance cases' rule:
//! `seed_from_u64(seed)` with `set_stream(k)`. From that generator, in this order:
//! 1. point indices ([`crate::preprocess::sample_indices`]);
//! 2. `T` pairs: for each pair `i1 = below(N)`, `j = below(N − 1)`, `i2 = j + (j ≥ i1)`
//!    (uniform over ordered pairs with `i1 ≠ i2`; [`crate::rng::ordered_pairs`], 64-bit words);
//! 3. the initial noise, `T × 6` standard normals ([`crate::sampler::standard_normals`], row-major);
//! 4. after the sampler, the RANSAC hypotheses ([`crate::geometry::draw_hypotheses`] over the kept
//!    pairs).
//!
//! [`Estimator::estimate_replay`] and [`Estimator::estimate_prepared`] take all these draws as
//! inputs instead ("replay", for the golden cases).
//!
//! The module is split by job: `config` (the settings and presets: [`EstimatorConfig`]),
//! `output` (what comes out: [`Estimate`]), `run` (the four stages of each object of a call) and
//! `tensors` (the host ↔ tensor conversions and the NOCS head as the sampler sees it).

mod config;
mod output;
mod run;
mod tensors;

use std::path::Path;
use std::sync::Arc;

use crate::geometry::ConfidenceModel;
use crate::io::{Frame, FrameView, Mask, MaskView};
use crate::model::{ModelConfig, UniPose9DNet};
use crate::preprocess::Preprocessed;
use crate::{Error, Result};

pub use config::EstimatorConfig;
pub use output::{Draws, Estimate, ObjectRecord, StageTimings, Trace};
#[cfg(feature = "tools")]
pub use run::draw_pairs;
#[cfg(feature = "tools")]
pub use tensors::network_inputs;

/// A loaded model plus its configuration and its own thread pool. `Send + Sync`: one
/// estimator can serve many threads; clones share the weights and the pool.
///
/// ```
/// use unipose9d::prelude::*;
///
/// let config = EstimatorConfig { num_pairs: 256, threads: Some(1), ..EstimatorConfig::fast() };
/// let estimator = Estimator::load("weights/unipose9d.safetensors", config)?;
/// let frame = Frame::load(
///     "samples/synth/rgb.png",
///     "samples/synth/depth.png",
///     1.0, // millimetres per depth unit
///     "samples/synth/intrinsics.json",
///     None,
/// )?;
/// let masks = [unipose9d::io::load_mask("samples/synth/mask_0.png")?, Mask::from_bbox(320, 240, 0, 0, 0, 0)];
/// let results = estimator.estimate(&frame, &masks);
/// let Ok(first) = &results[0] else { panic!("no pose: {:?}", results[0]) };
/// let pose: &Pose9D = &first.camera_from_object;
/// assert!(pose.translation.z > 0.0 && pose.size.min_element() > 0.0);
/// assert!(matches!(results[1], Err(Error::InvalidInput { .. }))); // the empty mask
/// # Ok::<(), unipose9d::Error>(())
/// ```
#[derive(Clone)]
pub struct Estimator {
    net: Arc<UniPose9DNet>,
    model_config: ModelConfig,
    config: EstimatorConfig,
    pool: Arc<rayon::ThreadPool>,
    /// The calibrated confidence model stored with the weights, if any.
    confidence: Option<Arc<ConfidenceModel>>,
}

impl std::fmt::Debug for Estimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Estimator")
            .field("model_config", &self.model_config)
            .field("config", &self.config)
            .field("threads", &self.pool.current_num_threads())
            .finish_non_exhaustive()
    }
}

/// What feeds the pipeline for one object.
enum Source<'a> {
    Frame(FrameView<'a>, MaskView<'a>),
    /// Only the golden replay (`tools`) feeds preprocessed objects.
    #[cfg_attr(not(feature = "tools"), allow(dead_code))]
    Prepared(Preprocessed),
    /// The input was rejected before any work (a bad frame or mask buffer).
    Invalid(Error),
}

/// Views of owned inputs; an inconsistent `Frame` or `Mask` (public fields set by hand) becomes
/// that object's error.
fn owned_sources<'a>(frame: &'a Frame, masks: &'a [Mask]) -> Vec<Source<'a>> {
    masks
        .iter()
        .map(|m| match (frame.view(), m.view()) {
            (Ok(f), Ok(m)) => Source::Frame(f, m),
            (Err(e), _) | (_, Err(e)) => Source::Invalid(e),
        })
        .collect()
}

fn view_sources<'a>(frame: &FrameView<'a>, masks: &[MaskView<'a>]) -> Vec<Source<'a>> {
    masks
        .iter()
        .map(|m| Source::Frame(*frame, m.clone()))
        .collect()
}

/// The estimator's own pool: `threads` workers, or rayon's default count.
fn build_pool(threads: Option<usize>) -> Result<Arc<rayon::ThreadPool>> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .thread_name(|i| format!("unipose9d-{i}"))
        .build()
        .map(Arc::new)
        .map_err(|e| Error::Config {
            message: format!("cannot start the estimator's thread pool: {e}"),
        })
}

impl Estimator {
    /// Loads the weights (safetensors with the model config in its metadata, `docs/WEIGHTS.md`).
    pub fn load(weights: impl AsRef<Path>, config: EstimatorConfig) -> Result<Self> {
        let kernels = config.resolved_kernels();
        let path = weights.as_ref();
        let (net, model_config) = crate::model::loader::load_network_with(path, None, &kernels)?;
        let header = crate::model::loader::read_header(path)?;
        let confidence = ConfidenceModel::from_metadata(&header.metadata, path)?;
        Self::from_net(net, config)
            .inspect(|e| debug_assert_eq!(e.model_config, model_config))
            .map(|e| e.with_confidence_model(confidence))
    }

    /// As [`Estimator::load`] for a safetensors file that lives in memory for the whole run
    /// (e.g. `include_bytes!`); `name` stands for the file in errors.
    pub fn from_static_bytes(
        weights: &'static [u8],
        name: &str,
        config: EstimatorConfig,
    ) -> Result<Self> {
        let kernels = config.resolved_kernels();
        let path = Path::new(name);
        let (net, _) =
            crate::model::loader::load_network_from_static(weights, path, None, &kernels)?;
        let header = crate::model::loader::header_from_bytes(weights, path)?;
        let confidence = ConfidenceModel::from_metadata(&header.metadata, path)?;
        Self::from_net(net, config).map(|e| e.with_confidence_model(confidence))
    }

    /// Replaces the confidence model (`None`: estimates carry no `confidence`).
    pub fn with_confidence_model(mut self, model: Option<ConfidenceModel>) -> Self {
        self.confidence = model.map(Arc::new);
        self
    }

    /// The calibrated confidence model, if the weights carry one.
    pub fn confidence_model(&self) -> Option<&ConfidenceModel> {
        self.confidence.as_deref()
    }

    /// Runs this estimator on `pool` (shared with other work) instead of its own pool.
    pub fn with_thread_pool(mut self, pool: Arc<rayon::ThreadPool>) -> Self {
        self.pool = pool;
        self
    }

    /// Worker threads of the estimator's pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Wraps an already built network (e.g. golden weights from `model::golden_init`; `tools`
    /// feature). The network must have been built on the kernels the config resolves to
    /// ([`EstimatorConfig::resolved_kernels`], e.g. with
    /// `model::golden_init::golden_network_with`): one estimator per choice.
    #[cfg(feature = "tools")]
    pub fn from_network(net: UniPose9DNet, config: EstimatorConfig) -> Result<Self> {
        Self::from_net(net, config)
    }

    fn from_net(net: UniPose9DNet, mut config: EstimatorConfig) -> Result<Self> {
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
        let pool = build_pool(config.threads)?;
        Ok(Estimator {
            net: Arc::new(net),
            model_config,
            config,
            pool,
            confidence: None,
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

    /// The network it runs (for per-stage benchmarks, `unipose9d bench`).
    pub fn network(&self) -> &UniPose9DNet {
        &self.net
    }

    /// The network configuration from the weights.
    pub fn model_config(&self) -> &ModelConfig {
        &self.model_config
    }

    /// One pose per mask, drawing everything from the configured seed (module docs). Inputs
    /// are checked first: a frame or mask whose buffers do not match their sizes, or non-finite
    /// intrinsics, give every affected object a typed error (never a panic).
    pub fn estimate(&self, frame: &Frame, masks: &[Mask]) -> Vec<Result<Estimate>> {
        self.estimate_with_seed(frame, masks, self.config.seed)
    }

    /// One pose per mask of a borrowed frame (camera buffers used in place, `docs/EMBEDDING.md`),
    /// drawing from the configured seed.
    ///
    /// ```
    /// use unipose9d::prelude::*;
    /// # let estimator = Estimator::load("weights/unipose9d.safetensors",
    /// #     EstimatorConfig { num_pairs: 64, threads: Some(1), ..EstimatorConfig::fast() })?;
    /// let (w, h) = (64, 48);
    /// let rgb = vec![90u8; w * h * 3];
    /// let depth = vec![700u16; w * h]; // a flat wall at 0.7 m, millimetres
    /// let mut mask = vec![0u8; w * h];
    /// for v in 10..30 { for u in 20..40 { mask[v * w + u] = 255; } }
    /// let k = Intrinsics { fx: 60.0, fy: 60.0, cx: 32.0, cy: 24.0 };
    /// let frame = FrameView::new(
    ///     RgbView::new(&rgb, w, h, 3 * w)?,
    ///     DepthView::units(&depth, w, h, w, 1.0)?,
    ///     k,
    /// )?;
    /// let masks = [MaskView::from_bytes(&mask, w, h, w)?];
    /// let results = estimator.estimate_view(&frame, &masks);
    /// assert_eq!(results.len(), 1);
    /// // A mask of another size is that object's error, not a panic.
    /// let small = [MaskView::from_bytes(&mask[..w * 10], w, 10, w)?];
    /// assert!(matches!(estimator.estimate_view(&frame, &small)[0], Err(Error::ShapeMismatch { .. })));
    /// # Ok::<(), unipose9d::Error>(())
    /// ```
    pub fn estimate_view(
        &self,
        frame: &FrameView<'_>,
        masks: &[MaskView<'_>],
    ) -> Vec<Result<Estimate>> {
        self.estimate_view_with_seed(frame, masks, self.config.seed)
    }

    /// As [`Estimator::estimate_view`] with another seed.
    pub fn estimate_view_with_seed(
        &self,
        frame: &FrameView<'_>,
        masks: &[MaskView<'_>],
        seed: u64,
    ) -> Vec<Result<Estimate>> {
        let draws = vec![None; masks.len()];
        let sources = view_sources(frame, masks);
        strip(self.run(sources, draws, &frame_seeds(seed, masks.len()), false))
    }

    /// The four stages on the estimator's pool.
    fn run(
        &self,
        sources: Vec<Source<'_>>,
        draws: Vec<Option<Draws>>,
        seeds: &[(u64, u64)],
        record: bool,
    ) -> Vec<Result<(Estimate, Option<Trace>)>> {
        self.pool
            .install(|| self.run_stages(sources, draws, seeds, record))
    }

    /// As [`Estimator::estimate`] with another seed.
    pub fn estimate_with_seed(
        &self,
        frame: &Frame,
        masks: &[Mask],
        seed: u64,
    ) -> Vec<Result<Estimate>> {
        let sources = owned_sources(frame, masks);
        let draws = vec![None; masks.len()];
        strip(self.run(sources, draws, &frame_seeds(seed, masks.len()), false))
    }

    /// As [`Estimator::estimate`], object `k` drawing from `ChaCha8Rng::seed_from_u64(seeds[k])`
    /// on stream 0, i.e. exactly what `estimate_with_seed(frame, &[masks[k]], seeds[k])` gives
    /// for that object alone (bitwise), with the objects run in parallel in one call. The batch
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
        let sources = owned_sources(frame, masks);
        let draws = vec![None; masks.len()];
        let seeds: Vec<(u64, u64)> = seeds.iter().map(|&s| (s, 0)).collect();
        Ok(strip(self.run(sources, draws, &seeds, false)))
    }

    /// As [`Estimator::estimate`], also returning every draw and intermediate result (the draws
    /// replay to the same result through [`Estimator::estimate_replay`]).
    pub fn estimate_traced(&self, frame: &Frame, masks: &[Mask]) -> Vec<Result<(Estimate, Trace)>> {
        let n = masks.len();
        let sources = owned_sources(frame, masks);
        let draws = vec![None; masks.len()];
        traced(self.run(sources, draws, &frame_seeds(self.config.seed, n), true))
    }

    /// Replay (CONVENTIONS §9): one pose per mask from the given draws, with traces. Empty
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
        let sources = owned_sources(frame, masks);
        let draws = draws.iter().cloned().map(Some).collect();
        Ok(traced(self.run(
            sources,
            draws,
            &streams(self.config.seed, n),
            true,
        )))
    }

    /// Replay from already preprocessed objects (the golden cases carry the network inputs);
    /// `draws[k].point_indices` is ignored (`tools` feature).
    #[cfg(feature = "tools")]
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
/// The one seed rule for a plain frame ([`crate::rng::object_seed`]): the frame is scene `"0"`,
/// image 0, and mask `k` is instance `k`; each object draws from stream 0 of its own seed.
fn frame_seeds(seed: u64, n: usize) -> Vec<(u64, u64)> {
    (0..n as u64)
        .map(|k| (crate::rng::object_seed(seed, "0", 0, Some(k)), 0))
        .collect()
}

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
