//! N-hop Kabsch–Umeyama with the adaptive threshold (supplement Algorithm 1; paper §3.4;
//! CONVENTIONS §8): calibrate pairs, then for `hops` rounds run RANSAC-Umeyama(τ) ([`super::ransac`]),
//! keep the largest inlier set seen (strictly larger replaces, so earlier hops win ties), and
//! set the next τ to `0.05 · mean_{T∈I} ‖ŝ_T‖∞` after a hop with ≥ 10% inlier pairs, else
//! `1.5 τ`. The pose is a faer Kabsch over all correspondences of the best inlier set and the
//! size the mean `ŝ_T` over it.
//!
//! Pinned details (also in `docs/ARCHITECTURE.md`):
//! * all ratios (support test, `inlier_ratio`, weak flag) are over the *kept* pairs `K` (the
//!   set `C` of Algorithm 1 after calibration drops), not the input pairs;
//! * `τ0 = tau0_factor · median_k ‖ŝ_k‖∞` over kept pairs, the *lower* median (element
//!   `(K − 1) / 2` of the sorted values, as `torch.median`);
//! * hypothesis draws, replay included, index the kept pairs (`0..K`, in input order; see
//!   [`CalibratedPairs::kept`]);
//! * if no hop finds a single inlier, the pose is a Kabsch over all kept pairs and the result
//!   is flagged `weak`.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::Point3;
use super::calibration::{CalibratedPairs, PairInput, calibrate_pairs};
use super::hypotheses::{HypothesisConfig, PoseHypothesis, RansacTrail, rank_hypotheses};
use super::kabsch::Rigid;
use super::kabsch::{kabsch, polar_rotation};
use super::pose::Pose9D;
use super::ransac::{PairSoA, RansacConfig, draw_pair_indices, run_hop_scored};
use super::symmetry::Symmetry;
use crate::rng::Rng;
use crate::{Error, Result};

/// What one hop did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HopReport {
    /// Threshold used in this hop, metres.
    pub tau: f64,
    /// Inlier pairs of the hop's best hypothesis.
    pub inliers: usize,
    /// Index of that hypothesis within the hop's `H` draws (lowest on ties).
    pub best_hypothesis: usize,
}

/// Result of [`solve_pairs`] / [`solve_pairs_replay`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseSolution {
    /// The 9D pose, object → camera.
    pub camera_from_object: Pose9D,
    /// Inlier mask over the *input* pairs (dropped pairs are `false`).
    pub inlier_mask: Vec<bool>,
    /// Number of inlier pairs (the best set).
    pub inliers: usize,
    /// `inliers / kept_pairs`.
    pub inlier_ratio: f64,
    /// `inlier_ratio < weak_ratio`, or no hop found any inlier.
    pub weak: bool,
    /// Per-hop threshold, inlier count and winning hypothesis.
    pub hops: Vec<HopReport>,
    /// Hop that produced the best inlier set (None when no hop found an inlier).
    pub best_hop: Option<usize>,
    /// Initial threshold τ0, metres.
    pub tau0: f64,
    /// Pairs kept by calibration.
    pub kept_pairs: usize,
    /// Pairs dropped by calibration (`‖Δx̂‖` too small or non-finite γ).
    pub dropped_pairs: usize,
}

/// Solves the 9D pose from per-pair correspondences with hypotheses drawn from `rng`
/// ([`draw_hypotheses`], all hops drawn before any scoring).
///
/// # Errors
/// [`Error::Config`] for a bad config; [`Error::ShapeMismatch`] for unequal array lengths;
/// [`Error::NonFinite`] for NaN/inf in any input; [`Error::TooFew`] for fewer than 2 (usable)
/// pairs; [`Error::Degenerate`] when every pair is dropped, the kept scaled NOCS are collinear,
/// or τ0 is 0 (all predicted sizes zero and no `tau0` override).
pub fn solve_pairs<P: Point3, R: Rng + ?Sized>(
    input: &PairInput<'_, P>,
    config: &RansacConfig,
    rng: &mut R,
) -> Result<PoseSolution> {
    config.validate()?;
    let c = calibrate_pairs(input, config.min_nocs_distance)?;
    check_usable(&c)?;
    let draws = draw_hypotheses(rng, c.len(), config);
    run(&c, config, &draws, false).map(|r| r.0)
}

/// Solves with explicit hypothesis draws (conformance "replay", CONVENTIONS §9): `draws[hop][h] =
/// [a, b]`, indices into the **kept** pairs (`0..K` after calibration, input order), `a ≠ b`;
/// `draws.len()` must equal `config.hops` and every hop must have `config.hypotheses` draws.
///
/// # Errors
/// As [`solve_pairs`], plus [`Error::ShapeMismatch`] for a wrongly shaped `draws` and
/// [`Error::InvalidInput`] for an out-of-range or repeated index.
pub fn solve_pairs_replay<P: Point3>(
    input: &PairInput<'_, P>,
    config: &RansacConfig,
    draws: &[Vec<[usize; 2]>],
) -> Result<PoseSolution> {
    config.validate()?;
    let c = calibrate_pairs(input, config.min_nocs_distance)?;
    check_usable(&c)?;
    check_draws(&c, config, draws)?;
    run(&c, config, draws, false).map(|r| r.0)
}

/// As [`solve_pairs`], also returning up to `count` ranked, distinct pose hypotheses
/// ([`super::hypotheses`]; `sym`: the object's symmetry, if known); the first is always the [`PoseSolution`]'s pose, which is exactly what
/// [`solve_pairs`] returns for the same generator state.
///
/// # Errors
/// As [`solve_pairs`], plus [`Error::Config`] for a bad `hyp` or `count`.
pub fn solve_pairs_hypotheses<P: Point3, R: Rng + ?Sized>(
    input: &PairInput<'_, P>,
    config: &RansacConfig,
    hyp: &HypothesisConfig,
    count: usize,
    sym: Option<&Symmetry>,
    rng: &mut R,
) -> Result<(PoseSolution, Vec<PoseHypothesis>)> {
    config.validate()?;
    let c = calibrate_pairs(input, config.min_nocs_distance)?;
    check_usable(&c)?;
    let draws = draw_hypotheses(rng, c.len(), config);
    hypotheses_of(&c, config, &draws, hyp, count, sym)
}

/// As [`solve_pairs_replay`], also returning up to `count` ranked, distinct pose hypotheses
/// ([`super::hypotheses`]); the first is the solution's pose.
///
/// # Errors
/// As [`solve_pairs_replay`], plus [`Error::Config`] for a bad `hyp` or `count`.
pub fn solve_pairs_replay_hypotheses<P: Point3>(
    input: &PairInput<'_, P>,
    config: &RansacConfig,
    draws: &[Vec<[usize; 2]>],
    hyp: &HypothesisConfig,
    count: usize,
    sym: Option<&Symmetry>,
) -> Result<(PoseSolution, Vec<PoseHypothesis>)> {
    config.validate()?;
    let c = calibrate_pairs(input, config.min_nocs_distance)?;
    solve_calibrated_replay_hypotheses(&c, config, draws, hyp, count, sym)
}

/// As [`solve_pairs_replay`] on pairs already calibrated with `config.min_nocs_distance`
/// ([`calibrate_pairs`]), so a caller that needs the kept-pair count to draw the hypotheses
/// calibrates once.
pub fn solve_calibrated_replay(
    c: &CalibratedPairs,
    config: &RansacConfig,
    draws: &[Vec<[usize; 2]>],
) -> Result<PoseSolution> {
    config.validate()?;
    check_usable(c)?;
    check_draws(c, config, draws)?;
    run(c, config, draws, false).map(|r| r.0)
}

/// As [`solve_pairs_replay_hypotheses`] on pairs already calibrated (see
/// [`solve_calibrated_replay`]).
pub fn solve_calibrated_replay_hypotheses(
    c: &CalibratedPairs,
    config: &RansacConfig,
    draws: &[Vec<[usize; 2]>],
    hyp: &HypothesisConfig,
    count: usize,
    sym: Option<&Symmetry>,
) -> Result<(PoseSolution, Vec<PoseHypothesis>)> {
    config.validate()?;
    check_usable(c)?;
    check_draws(c, config, draws)?;
    hypotheses_of(c, config, draws, hyp, count, sym)
}

fn hypotheses_of(
    c: &CalibratedPairs,
    config: &RansacConfig,
    draws: &[Vec<[usize; 2]>],
    hyp: &HypothesisConfig,
    count: usize,
    sym: Option<&Symmetry>,
) -> Result<(PoseSolution, Vec<PoseHypothesis>)> {
    hyp.validate(count)?;
    let (sol, trail) = run(c, config, draws, count > 1)?;
    let list = rank_hypotheses(c, &sol, trail.as_ref(), hyp, count, sym);
    Ok((sol, list))
}

/// Replay draws must match the config's shape and index distinct kept pairs.
fn check_draws(
    c: &CalibratedPairs,
    config: &RansacConfig,
    draws: &[Vec<[usize; 2]>],
) -> Result<()> {
    if draws.len() != config.hops {
        return Err(Error::ShapeMismatch {
            message: format!(
                "replay draws have {} hops, config has {}",
                draws.len(),
                config.hops
            ),
        });
    }
    for (h, hop) in draws.iter().enumerate() {
        if hop.len() != config.hypotheses {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "replay hop {h} has {} hypotheses, config has {}",
                    hop.len(),
                    config.hypotheses
                ),
            });
        }
        for (i, &[a, b]) in hop.iter().enumerate() {
            if a >= c.len() || b >= c.len() || a == b {
                return Err(Error::invalid(
                    "replay draws",
                    format!(
                        "hop {h} hypothesis {i} = [{a}, {b}]: need two distinct kept-pair indices < {}",
                        c.len()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Draws `config.hops × config.hypotheses` hypotheses (pairs of distinct kept-pair indices in
/// `0..kept`) sequentially from `rng`, hop by hop: exactly the draws [`solve_pairs`] uses.
pub fn draw_hypotheses<R: Rng + ?Sized>(
    rng: &mut R,
    kept: usize,
    config: &RansacConfig,
) -> Vec<Vec<[usize; 2]>> {
    (0..config.hops)
        .map(|_| draw_pair_indices(rng, kept, config.hypotheses))
        .collect()
}

fn check_usable(c: &CalibratedPairs) -> Result<()> {
    if c.input_len < 2 {
        return Err(Error::TooFew {
            what: "pairs",
            found: c.input_len,
            needed: 2,
        });
    }
    if c.is_empty() {
        return Err(Error::Degenerate {
            message: format!(
                "all {} pairs were dropped: every NOCS difference ‖x̂_i2 − x̂_i1‖ is below the minimum",
                c.input_len
            ),
        });
    }
    if c.len() < 2 {
        return Err(Error::TooFew {
            what: "usable pairs (after dropping zero-length NOCS differences)",
            found: c.len(),
            needed: 2,
        });
    }
    // Collinear scaled NOCS leave the rotation about their line undetermined.
    let k = c.len() as f64;
    let mu = (c.scaled_1.iter().copied().sum::<DVec3>()
        + c.scaled_2.iter().copied().sum::<DVec3>())
        / (2.0 * k);
    let mut scatter = glam::DMat3::ZERO;
    for x in c.scaled_1.iter().chain(c.scaled_2.iter()) {
        let d = *x - mu;
        scatter.x_axis += d.x * d;
        scatter.y_axis += d.y * d;
        scatter.z_axis += d.z * d;
    }
    let (_, s) = polar_rotation(scatter)?;
    if s[0].is_nan() || s[0] <= 0.0 || s[1] <= 1e-12 * s[0] {
        return Err(Error::Degenerate {
            message: format!(
                "the {} kept pairs' scaled NOCS points are coincident or collinear, so the rotation is undetermined",
                c.len()
            ),
        });
    }
    Ok(())
}

/// Lower median (`torch.median` convention) of `‖ŝ_k‖∞` over kept pairs.
fn lower_median_size(c: &CalibratedPairs) -> f64 {
    let mut v: Vec<f64> = (0..c.len()).map(|k| c.size_inf(k)).collect();
    v.sort_by(f64::total_cmp);
    v.get((v.len().saturating_sub(1)) / 2)
        .copied()
        .unwrap_or(0.0)
}

/// Algorithm 1 over calibrated pairs; with `keep`, also every hop's scored hypotheses.
fn run(
    c: &CalibratedPairs,
    config: &RansacConfig,
    draws: &[Vec<[usize; 2]>],
    keep: bool,
) -> Result<(PoseSolution, Option<RansacTrail>)> {
    let k = c.len();
    let tau0 = config
        .tau0
        .unwrap_or(config.tau0_factor * lower_median_size(c));
    if !(tau0 > 0.0 && tau0.is_finite()) {
        return Err(Error::Degenerate {
            message: format!(
                "initial threshold τ0 = {tau0}: the predicted sizes are all zero; set ransac tau0"
            ),
        });
    }
    let soa = PairSoA::new(c);
    let mut tau = tau0;
    let mut hops = Vec::with_capacity(draws.len());
    let mut best: Option<(usize, super::ransac::HopOutcome)> = None;
    let mut scored: Vec<Vec<(u32, Rigid)>> = Vec::new();
    for (h, hop_draws) in draws.iter().enumerate() {
        let (out, scores) = run_hop_scored(c, &soa, hop_draws, tau);
        if keep {
            scored.push(scores);
        }
        hops.push(HopReport {
            tau,
            inliers: out.inliers,
            best_hypothesis: out.best_hypothesis,
        });
        let supported = out.inliers > 0 && out.inliers as f64 >= config.min_inlier_ratio * k as f64;
        let next_tau = if supported {
            let sum: f64 = out
                .mask
                .iter()
                .enumerate()
                .filter(|(_, m)| **m)
                .map(|(i, _)| c.size_inf(i))
                .sum();
            config.tighten_factor * sum / out.inliers as f64
        } else {
            config.relax_factor * tau
        };
        if out.inliers > best.as_ref().map_or(0, |b| b.1.inliers) {
            best = Some((h, out));
        }
        tau = next_tau;
    }

    let (mask, best_hop, fallback) = match &best {
        Some((h, out)) => (out.mask.clone(), Some(*h), Some(out.rigid)),
        None => (vec![true; k], None, None),
    };
    let mut src = Vec::with_capacity(2 * k);
    let mut dst = Vec::with_capacity(2 * k);
    let mut size_sum = DVec3::ZERO;
    let mut n_in = 0usize;
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        src.push(c.scaled_1[i]);
        src.push(c.scaled_2[i]);
        dst.push(c.points_1[i]);
        dst.push(c.points_2[i]);
        size_sum += c.sizes[i];
        n_in += 1;
    }
    let rigid = match (kabsch(&src, &dst, None), fallback) {
        (Ok(r), _) => r,
        // A best set of one pair (or collinear pairs) cannot fix the rotation: keep the hop's
        // minimal-sample hypothesis.
        (Err(Error::Degenerate { .. }), Some(r)) => r,
        (Err(e), _) => return Err(e),
    };
    let size = size_sum / n_in.max(1) as f64;
    let inliers = if best.is_some() { n_in } else { 0 };
    let inlier_ratio = inliers as f64 / k as f64;
    let mut inlier_mask = vec![false; c.input_len];
    if best.is_some() {
        for (i, m) in mask.iter().enumerate() {
            inlier_mask[c.kept[i]] = *m;
        }
    }
    let trail = match (&best, keep) {
        (Some((h, out)), true) => Some(RansacTrail {
            soa,
            hops: scored,
            tau: hops[*h].tau,
            mask: out.mask.clone(),
        }),
        _ => None,
    };
    let sol = PoseSolution {
        camera_from_object: Pose9D::new(rigid.rotation, rigid.translation, size),
        inlier_mask,
        inliers,
        inlier_ratio,
        weak: best.is_none() || inlier_ratio < config.weak_ratio,
        hops,
        best_hop,
        tau0,
        kept_pairs: k,
        dropped_pairs: c.dropped(),
    };
    Ok((sol, trail))
}
