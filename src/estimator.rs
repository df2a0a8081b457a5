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

use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::{HopReport, PairInput, Pose9D, PoseSolution, RansacConfig};
use crate::io::{Frame, Mask};
use crate::model::heads::NocsPairPart;
use crate::model::visual::CropWindow;
use crate::model::{ModelConfig, NetworkInputs, UniPose9DNet};
use crate::preprocess::{self, PreprocessConfig, Preprocessed};
use crate::rng::{ChaCha8Rng, SeedableRng};
use crate::sampler::{self, GmHead, GmOutput, SamplerConfig, Trajectory};
use crate::{Error, Result};

/// Everything the estimator does besides the network weights. `Default` = the paper / SPEC.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// SPEC §2. `image_size` is replaced by the weights' model config at load time.
    pub preprocess: PreprocessConfig,
    /// Pairs per object `T` (2048, SPEC §6).
    pub num_pairs: usize,
    /// SPEC §7.
    pub sampler: SamplerConfig,
    /// SPEC §8.
    pub ransac: RansacConfig,
    /// Seed of the per-object generators (module docs).
    pub seed: u64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            preprocess: PreprocessConfig::default(),
            num_pairs: 2048,
            sampler: SamplerConfig::default(),
            ransac: RansacConfig::default(),
            seed: 0,
        }
    }
}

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
        cfg.validate()?;
        Ok(cfg)
    }
    /// Checks every part.
    pub fn validate(&self) -> Result<()> {
        self.preprocess.validate()?;
        self.sampler.validate()?;
        self.ransac.validate()?;
        if self.num_pairs < 2 {
            return Err(Error::Config {
                message: format!("num_pairs must be ≥ 2, got {}", self.num_pairs),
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

/// Wall-clock seconds per stage for one object. `sampler_s` is the time of the batched sampler,
/// shared by all objects of the call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    pub preprocess_s: f64,
    /// Network up to pair features and box sizes (this object).
    pub encode_s: f64,
    /// GM-ODE over all pairs of all objects of the call.
    pub sampler_s: f64,
    /// Calibration and N-hop RANSAC (this object).
    pub pose_s: f64,
}

/// One object's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Rotation, translation (m) and box size (m), object → camera.
    pub camera_from_object: Pose9D,
    /// Inlier pairs of the best set over the kept pairs.
    pub inlier_ratio: f64,
    /// Too little support (see [`RansacConfig::weak_ratio`]).
    pub weak: bool,
    /// Per-hop threshold, inliers and winning hypothesis.
    pub hops: Vec<HopReport>,
    /// Hop that produced the best set.
    pub best_hop: Option<usize>,
    /// Pairs kept by calibration / dropped.
    pub kept_pairs: usize,
    pub dropped_pairs: usize,
    /// Valid depth points in the mask (before sampling).
    pub valid_points: usize,
    pub timings: StageTimings,
}

/// Every draw of one object (module docs), for replay.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Draws {
    /// Indices into the row-major list of valid points (length N).
    pub point_indices: Vec<usize>,
    /// Pairs of sampled-point indices (length T), `i1 ≠ i2`.
    pub pairs: Vec<[usize; 2]>,
    /// Initial noise, `T × 6` row-major.
    pub noise: Vec<f32>,
    /// RANSAC hypotheses `[hops][H]` over the kept pairs.
    pub hypotheses: Vec<Vec<[usize; 2]>>,
}

/// Intermediate results of one object, for conformance.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    /// The draws used (generated or replayed).
    pub draws: Draws,
    /// Per-pair box sizes `[T][3]` (m).
    pub box_size: Vec<[f32; 3]>,
    /// Final NOCS `[T][6]` (`[x̂_i1 ⊕ x̂_i2]`).
    pub nocs: Vec<[f32; 6]>,
    /// This object's sampler states after every network step (`num_steps + 1` of `T × 6`).
    pub sampler_steps: Vec<Vec<f32>>,
    /// The geometry solver's full result.
    pub solution: PoseSolution,
}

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

struct Stage1 {
    prep: Preprocessed,
    draws: Draws,
    rng: ChaCha8Rng,
    replay_hypotheses: bool,
    encoded_pairs: Tensor,
    box_size: Vec<[f32; 3]>,
    pair_index: Vec<[usize; 2]>,
    timings: StageTimings,
}

impl Estimator {
    /// Loads the weights (safetensors with the model config in its metadata, `docs/WEIGHTS.md`).
    pub fn load(weights: impl AsRef<Path>, config: EstimatorConfig) -> Result<Self> {
        let (net, model_config) = crate::model::loader::load_network(weights.as_ref(), None)?;
        Self::from_network(net, config).inspect(|e| debug_assert_eq!(e.model_config, model_config))
    }

    /// Wraps an already built network (e.g. golden weights from [`crate::model::golden_init`]).
    pub fn from_network(net: UniPose9DNet, mut config: EstimatorConfig) -> Result<Self> {
        let model_config = net.cfg.clone();
        config.preprocess.image_size = model_config.image_size;
        config.validate()?;
        Ok(Estimator {
            net,
            model_config,
            config,
        })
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
    /// runner uses it to keep per-object determinism ([`crate::batch::object_seed`]).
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

    fn run(
        &self,
        sources: Vec<Source<'_>>,
        draws: Vec<Option<Draws>>,
        seeds: &[(u64, u64)],
        record: bool,
    ) -> Vec<Result<(Estimate, Option<Trace>)>> {
        // Stages 1–2 per object: preprocess, draws, encode.
        let stage1: Vec<Result<Stage1>> = sources
            .into_iter()
            .zip(draws)
            .enumerate()
            .map(|(k, (src, d))| self.stage1(seeds[k], src, d))
            .collect();
        // Stage 3: the sampler over every pair of every object that got this far.
        let ok: Vec<&Stage1> = stage1.iter().filter_map(|s| s.as_ref().ok()).collect();
        let t0 = Instant::now();
        let sampled = self.sample_all(&ok, record);
        let sampler_s = t0.elapsed().as_secs_f64();
        let (nocs_all, steps) = match sampled {
            Ok(v) => v,
            Err(e) => {
                let msg = e.to_string();
                return stage1
                    .into_iter()
                    .map(|s| {
                        s.and_then(|_| {
                            Err(Error::invalid(
                                "sampler",
                                format!("batched sampler failed: {msg}"),
                            ))
                        })
                    })
                    .collect();
            }
        };
        // Stage 4 per object, in parallel.
        let mut offsets = Vec::with_capacity(stage1.len());
        let mut off = 0;
        for s in &stage1 {
            offsets.push(off);
            if let Ok(s) = s {
                off += s.pair_index.len();
            }
        }
        stage1
            .into_par_iter()
            .zip(offsets)
            .map(|(s, off)| {
                let s = s?;
                let t = s.pair_index.len();
                let nocs = &nocs_all[off * 6..(off + t) * 6];
                let obj_steps = steps
                    .iter()
                    .map(|st| st[off * 6..(off + t) * 6].to_vec())
                    .collect();
                self.stage4(s, nocs, obj_steps, sampler_s, record)
            })
            .collect()
    }

    fn stage1(
        &self,
        (seed, stream): (u64, u64),
        src: Source<'_>,
        replay: Option<Draws>,
    ) -> Result<Stage1> {
        let cfg = &self.config;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let t0 = Instant::now();
        let mut draws = replay.clone().unwrap_or_default();
        let prep = match src {
            Source::Prepared(p) => p,
            Source::Frame(frame, mask) => match &replay {
                Some(d) => preprocess::preprocess_with_indices(
                    frame,
                    mask,
                    &cfg.preprocess,
                    &d.point_indices,
                )?,
                None => {
                    let p = preprocess::preprocess(frame, mask, &cfg.preprocess, &mut rng)?;
                    draws.point_indices = p.point_indices.clone();
                    p
                }
            },
        };
        let n = prep.points.len();
        if n < 2 {
            return Err(Error::TooFew {
                what: "sampled points",
                found: n,
                needed: 2,
            });
        }
        let replay_hypotheses = replay.as_ref().is_some_and(|d| !d.hypotheses.is_empty());
        if let Some(d) = &replay {
            if d.pairs.is_empty() || d.noise.len() != d.pairs.len() * 6 {
                return Err(Error::ShapeMismatch {
                    message: format!(
                        "replay: {} pairs need {} noise values, got {}",
                        d.pairs.len(),
                        d.pairs.len() * 6,
                        d.noise.len()
                    ),
                });
            }
            if let Some(p) = d
                .pairs
                .iter()
                .find(|p| p[0] >= n || p[1] >= n || p[0] == p[1])
            {
                return Err(Error::invalid(
                    "replay pairs",
                    format!("pair {p:?}: need two distinct indices < {n}"),
                ));
            }
        } else {
            draws.pairs = draw_pairs(&mut rng, n, cfg.num_pairs);
            draws.noise = sampler::standard_normals(&mut rng, cfg.num_pairs * 6);
        }
        let preprocess_s = t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        let inputs = network_inputs(&prep, &draws.pairs)?;
        let enc = self.net.encode(&inputs)?;
        let box_size = rows3(&enc.box_size)?;
        let encode_s = t1.elapsed().as_secs_f64();
        Ok(Stage1 {
            pair_index: draws.pairs.clone(),
            prep,
            draws,
            rng,
            replay_hypotheses,
            encoded_pairs: enc.pair_feat,
            box_size,
            timings: StageTimings {
                preprocess_s,
                encode_s,
                ..StageTimings::default()
            },
        })
    }

    /// The sampler over the concatenated pairs; returns the final NOCS and (when recording) the
    /// state after every network step.
    fn sample_all(&self, objs: &[&Stage1], record: bool) -> Result<(Vec<f32>, Vec<Vec<f32>>)> {
        if objs.is_empty() {
            return Ok((Vec::new(), Vec::new()));
        }
        let feats: Vec<&Tensor> = objs.iter().map(|s| &s.encoded_pairs).collect();
        let pair_feat = Tensor::cat(&feats, 0)?;
        let noise: Vec<f32> = objs
            .iter()
            .flat_map(|s| s.draws.noise.iter().copied())
            .collect();
        let head = NetHead {
            net: &self.net,
            pair: self.net.nocs_head.pair_part(&pair_feat)?,
            components: self.model_config.gm_components,
            channels: self.model_config.nocs_channels,
        };
        let out = sampler::sample(&head, &noise, head.channels, &self.config.sampler, record)?;
        let steps = match out.trajectory {
            Some(Trajectory { states, .. }) => states
                .into_iter()
                .step_by(self.config.sampler.num_substeps)
                .collect(),
            None => Vec::new(),
        };
        Ok((out.x, steps))
    }

    fn stage4(
        &self,
        s: Stage1,
        nocs: &[f32],
        sampler_steps: Vec<Vec<f32>>,
        sampler_s: f64,
        record: bool,
    ) -> Result<(Estimate, Option<Trace>)> {
        let t0 = Instant::now();
        let Stage1 {
            prep,
            mut draws,
            mut rng,
            replay_hypotheses,
            box_size,
            pair_index,
            mut timings,
            ..
        } = s;
        let p1: Vec<[f32; 3]> = pair_index.iter().map(|p| prep.points[p[0]]).collect();
        let p2: Vec<[f32; 3]> = pair_index.iter().map(|p| prep.points[p[1]]).collect();
        let n1: Vec<[f32; 3]> = nocs.chunks_exact(6).map(|c| [c[0], c[1], c[2]]).collect();
        let n2: Vec<[f32; 3]> = nocs.chunks_exact(6).map(|c| [c[3], c[4], c[5]]).collect();
        let input = PairInput {
            points_1: &p1,
            points_2: &p2,
            nocs_1: &n1,
            nocs_2: &n2,
            sizes: &box_size,
        };
        let ransac = &self.config.ransac;
        if !replay_hypotheses {
            // Exactly the draws `solve_pairs` would make, kept for the trace.
            let kept = crate::geometry::calibrate_pairs(&input, ransac.min_nocs_distance)?.len();
            draws.hypotheses = crate::geometry::draw_hypotheses(&mut rng, kept, ransac);
        }
        let solution = crate::geometry::solve_pairs_replay(&input, ransac, &draws.hypotheses)?;
        timings.sampler_s = sampler_s;
        timings.pose_s = t0.elapsed().as_secs_f64();
        let est = Estimate {
            camera_from_object: solution.camera_from_object,
            inlier_ratio: solution.inlier_ratio,
            weak: solution.weak,
            hops: solution.hops.clone(),
            best_hop: solution.best_hop,
            kept_pairs: solution.kept_pairs,
            dropped_pairs: solution.dropped_pairs,
            valid_points: prep.num_valid,
            timings,
        };
        let trace = record.then(|| Trace {
            draws,
            box_size,
            nocs: nocs
                .chunks_exact(6)
                .map(|c| [c[0], c[1], c[2], c[3], c[4], c[5]])
                .collect(),
            sampler_steps,
            solution,
        });
        Ok((est, trace))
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

/// `count` ordered pairs of distinct indices in `0..n` (module docs). `n ≥ 2`.
pub fn draw_pairs(rng: &mut ChaCha8Rng, n: usize, count: usize) -> Vec<[usize; 2]> {
    (0..count)
        .map(|_| {
            let i1 = preprocess::below(rng, n);
            let j = preprocess::below(rng, n - 1);
            [i1, j + usize::from(j >= i1)]
        })
        .collect()
}

/// The network inputs of one preprocessed object with the given pairs.
pub fn network_inputs(prep: &Preprocessed, pairs: &[[usize; 2]]) -> Result<NetworkInputs> {
    let dev = Device::Cpu;
    let s = prep.image_size;
    let n = prep.points.len();
    let crop = Tensor::from_slice(&prep.crop, (1, 3, s, s), &dev)?;
    let pts: Vec<f32> = prep.points.iter().flatten().copied().collect();
    let uv: Vec<f32> = prep.uv.iter().flatten().copied().collect();
    let pr: Vec<u32> = pairs.iter().flatten().map(|&i| i as u32).collect();
    Ok(NetworkInputs {
        crop,
        points: Tensor::from_vec(pts, (n, 3), &dev)?,
        uv: Tensor::from_vec(uv, (n, 2), &dev)?,
        window: CropWindow::square(prep.x0 as f64, prep.y0 as f64, prep.side as f64),
        pairs: Tensor::from_vec(pr, (pairs.len(), 2), &dev)?,
    })
}

fn rows3(t: &Tensor) -> Result<Vec<[f32; 3]>> {
    let v: Vec<f32> = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// The NOCS head as a [`GmHead`] over precomputed pair columns (SPEC §6 linear split).
struct NetHead<'a> {
    net: &'a UniPose9DNet,
    pair: NocsPairPart,
    components: usize,
    channels: usize,
}

impl GmHead for NetHead<'_> {
    fn eval(&self, x_t: &[f32], t: f64) -> Result<GmOutput> {
        let b = x_t.len() / self.channels;
        let dev = Device::Cpu;
        let x = Tensor::from_slice(x_t, (b, self.channels), &dev)?;
        let head = &self.net.nocs_head;
        let time = head.time_part(&[t as f32], &dev)?;
        let out = head.forward_split(&self.pair, &time, &x)?;
        let raw: Vec<f32> = out.raw.flatten_all()?.to_vec1()?;
        let logstd: Vec<f32> = out.logstd.flatten_all()?.to_vec1()?;
        GmOutput::from_raw(&raw, &logstd, b, self.components, self.channels)
    }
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

    #[test]
    fn pairs_are_distinct_and_cover_the_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = draw_pairs(&mut rng, 5, 4000);
        assert!(p.iter().all(|[a, b]| a != b && *a < 5 && *b < 5));
        let mut seen = [[0usize; 5]; 5];
        for [a, b] in p {
            seen[a][b] += 1;
        }
        for (a, row) in seen.iter().enumerate() {
            for (b, &c) in row.iter().enumerate() {
                // 20 ordered pairs, 200 expected each.
                assert!(
                    a == b || (120..280).contains(&c),
                    "({a},{b}) drawn {c} times"
                );
            }
        }
    }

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
