//! The four stages of every object of one call: preprocess, draws and encode; the GM-ODE
//! sampler over the object's pairs; calibration and N-hop RANSAC. Objects run in parallel
//! (module docs of [`crate::estimator`]).

use std::time::Instant;

use candle_core::Tensor;
use rayon::prelude::*;

use super::tensors::{NetHead, network_inputs, rows3};
use super::{Draws, Estimate, Estimator, Source, StageTimings, Trace};
use crate::geometry::PairInput;
use crate::preprocess::{self, Preprocessed};
use crate::rng::{ChaCha8Rng, SeedableRng};
use crate::sampler::{self, Trajectory};
use crate::{Error, Result};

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
    /// Every object runs all four stages on its own, objects in parallel over the pool (each
    /// object's products still split over idle threads). Running the sampler per object keeps
    /// its activations (`T × 512` per layer) in cache and the memory bounded by the objects in
    /// flight, where one sampler over all pairs streamed `16·T × 512` activations through memory
    /// per layer; the packed kernel's results do not depend on the rows per call, so this is the
    /// same arithmetic.
    pub(super) fn run_stages(
        &self,
        sources: Vec<Source<'_>>,
        draws: Vec<Option<Draws>>,
        seeds: &[(u64, u64)],
        record: bool,
    ) -> Vec<Result<(Estimate, Option<Trace>)>> {
        sources
            .into_par_iter()
            .zip(draws)
            .enumerate()
            .map(|(k, (src, d))| {
                let s = self.stage1(seeds[k], src, d)?;
                let t0 = Instant::now();
                let (nocs, steps) = self.sample_object(&s, record)?;
                let sampler_s = t0.elapsed().as_secs_f64();
                self.stage4(s, &nocs, steps, sampler_s, record)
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
            Source::Invalid(e) => return Err(e),
            Source::Frame(frame, mask) => match &replay {
                Some(d) => preprocess::preprocess_view_with_indices(
                    &frame,
                    &mask,
                    &cfg.preprocess,
                    &d.point_indices,
                )?,
                None => {
                    let p = preprocess::preprocess_view(&frame, &mask, &cfg.preprocess, &mut rng)?;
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

    /// The sampler over one object's pairs; returns the final NOCS and (when recording) the
    /// state after every network step.
    fn sample_object(&self, obj: &Stage1, record: bool) -> Result<(Vec<f32>, Vec<Vec<f32>>)> {
        let head = NetHead {
            net: &self.net,
            pair: self.net.nocs_head.pair_part(&obj.encoded_pairs)?,
            components: self.model_config.gm_components,
            channels: self.model_config.nocs_channels,
        };
        let out = sampler::sample(
            &head,
            &obj.draws.noise,
            head.channels,
            &self.config.sampler,
            record,
        )?;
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
        // Calibrated once: the kept-pair count sizes the hypothesis draws, then the same pairs
        // are solved.
        let calibrated = crate::geometry::calibrate_pairs(&input, ransac.min_nocs_distance)?;
        if !replay_hypotheses {
            // Exactly the draws `solve_pairs` would make, kept for the trace.
            draws.hypotheses = crate::geometry::draw_hypotheses(&mut rng, calibrated.len(), ransac);
        }
        let (solution, hypotheses) = crate::geometry::solve_calibrated_replay_hypotheses(
            &calibrated,
            ransac,
            &draws.hypotheses,
            &self.config.hypothesis,
            self.config.hypotheses,
            None,
        )?;
        let signals = crate::geometry::confidence::signals(
            &calibrated,
            &solution,
            &draws.hypotheses,
            &hypotheses,
            prep.num_valid,
        );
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
            hypotheses,
            timings,
            confidence: self.confidence.as_ref().map(|m| m.predict(&signals)),
            signals,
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

/// `count` ordered pairs of distinct indices in `0..n` (module docs; [`crate::rng::ordered_pairs`]
/// on 64-bit words). `n ≥ 2`.
pub fn draw_pairs(rng: &mut ChaCha8Rng, n: usize, count: usize) -> Vec<[usize; 2]> {
    crate::rng::ordered_pairs(rng, n, count, crate::rng::Word::U64)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
