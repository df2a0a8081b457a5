//! Ranked pose hypotheses: up to `M` distinct poses from the consensus sets of one N-hop RANSAC
//! run ([`super::nhop`]), for objects whose view supports several poses (a box whose front and
//! back differ only by texture, a mug with its handle hidden). `docs/ARCHITECTURE.md`
//! ("Pose hypotheses") describes the method and its measured coverage and cost.
//!
//! The first hypothesis is always the N-hop solution, unchanged. The others come from the
//! hypotheses the RANSAC hops already scored (no new draws, no new sampler run):
//! 1. **candidates**: in each hop, the hypotheses in decreasing inlier count (ties: lowest draw
//!    index), keeping those [`distinct`] from the solution and from the hop's earlier candidates,
//!    at most [`HypothesisConfig::candidates_per_hop`] per hop;
//! 2. **sequential consensus**: the solution's inlier pairs are *claimed*; then, while fewer than
//!    `M` hypotheses are accepted, the candidate with the most unclaimed inlier pairs at the
//!    winning hop's threshold τ (ties: earlier hop, then better rank) is refitted by Kabsch over
//!    those pairs' correspondences (size: their mean `ŝ`), its pairs are claimed, and it is
//!    accepted if it is [`distinct`] from every accepted hypothesis. The loop stops when the best
//!    candidate has fewer than `max(2, ⌈min_support · n₀⌉)` unclaimed inliers (`n₀`: the
//!    solution's inliers) or no candidate is left;
//!    The accepted hypotheses after the first therefore come in non-increasing claimed inliers;
//!    the first (the solution, scored only within its own hop) can have fewer than the second.
//! 3. **weights**: `w_i = n_i / Σ_j n_j` over the returned set, `n_i` the pairs hypothesis `i`
//!    claimed (for the first, the solution's inliers). The pairs are disjoint, so the weights
//!    are each hypothesis' share of the consensus evidence.
//!
//! Two poses are *distinct* when their rotations differ by more than
//! [`HypothesisConfig::rotation_deg`] — modulo the object's symmetry when it is known
//! ([`Symmetry::rotation_error_deg`]) — or their translations by more than
//! [`HypothesisConfig::translation_m`]. Everything is sequential and deterministic given the
//! scored hops, so the hypotheses, like the solution, do not depend on the thread count.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::calibration::CalibratedPairs;
use super::kabsch::{Rigid, kabsch};
use super::nhop::PoseSolution;
use super::pose::{Pose9D, rotation_angle};
use super::ransac::{PairSoA, ScoringTransform, inlier_mask, tau_squared};
use super::symmetry::Symmetry;
use crate::{Error, Result};

/// Largest number of hypotheses per object.
pub const MAX_HYPOTHESES: usize = 64;

/// How hypotheses are told apart and how many candidates are considered. `Default`: 30°,
/// 5 cm, 10% support, 16 candidates per hop. Missing JSON fields take their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HypothesisConfig {
    /// Two poses whose rotations differ by more than this (degrees, symmetry-aware when the
    /// symmetry is known) are distinct (30).
    pub rotation_deg: f64,
    /// Two poses whose translations differ by more than this (metres) are distinct (0.05).
    pub translation_m: f64,
    /// A further hypothesis needs at least this fraction of the solution's inlier pairs (0.1).
    pub min_support: f64,
    /// Distinct candidates taken from each hop's scored hypotheses (16).
    pub candidates_per_hop: usize,
}

impl Default for HypothesisConfig {
    fn default() -> Self {
        Self {
            rotation_deg: 30.0,
            translation_m: 0.05,
            min_support: 0.1,
            candidates_per_hop: 16,
        }
    }
}

impl HypothesisConfig {
    /// Checks ranges, with `count` the number of hypotheses asked for.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self, count: usize) -> Result<()> {
        let bad = |m: String| Err(Error::Config { message: m });
        if count == 0 || count > MAX_HYPOTHESES {
            return bad(format!(
                "hypotheses must be in 1..={MAX_HYPOTHESES}, got {count}"
            ));
        }
        if !(0.0..=180.0).contains(&self.rotation_deg) {
            return bad(format!(
                "hypothesis.rotation_deg must be in [0, 180], got {}",
                self.rotation_deg
            ));
        }
        if !(self.translation_m.is_finite() && self.translation_m >= 0.0) {
            return bad(format!(
                "hypothesis.translation_m must be finite and ≥ 0, got {}",
                self.translation_m
            ));
        }
        if !(0.0..=1.0).contains(&self.min_support) {
            return bad(format!(
                "hypothesis.min_support must be in [0, 1], got {}",
                self.min_support
            ));
        }
        if self.candidates_per_hop == 0 || self.candidates_per_hop > 4096 {
            return bad(format!(
                "hypothesis.candidates_per_hop must be in 1..=4096, got {}",
                self.candidates_per_hop
            ));
        }
        Ok(())
    }
}

/// One ranked pose hypothesis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseHypothesis {
    /// Rotation, translation (m) and box size (m), object → camera.
    pub camera_from_object: Pose9D,
    /// Inlier pairs this hypothesis claimed (disjoint from the others').
    pub inliers: usize,
    /// Its share of the returned set's inliers; the weights sum to 1.
    pub weight: f64,
}

/// Rotation distance in degrees, symmetry-aware when `sym` is given.
pub fn rotation_distance_deg(a: &DMat3, b: &DMat3, sym: Option<&Symmetry>) -> f64 {
    match sym {
        Some(s) => s.rotation_error_deg(a, b),
        None => rotation_angle(a.transpose() * *b).to_degrees(),
    }
}

/// Whether two poses are distinct under `cfg` (module docs).
pub fn distinct(
    a: (&DMat3, DVec3),
    b: (&DMat3, DVec3),
    cfg: &HypothesisConfig,
    sym: Option<&Symmetry>,
) -> bool {
    (a.1 - b.1).length() > cfg.translation_m
        || rotation_distance_deg(a.0, b.0, sym) > cfg.rotation_deg
}

/// Drops every hypothesis that is not [`distinct`] (under `sym`) from a higher-ranked one and
/// renormalises the weights over the rest: for a list ranked without the object's symmetry, once
/// the symmetry becomes known (e.g. from a dataset's model info). The first hypothesis always
/// stays.
pub fn merge_equivalent(
    hyps: &[PoseHypothesis],
    cfg: &HypothesisConfig,
    sym: &Symmetry,
) -> Vec<PoseHypothesis> {
    let mut out: Vec<PoseHypothesis> = Vec::with_capacity(hyps.len());
    for h in hyps {
        let p = &h.camera_from_object;
        if out.iter().all(|q| {
            let q = &q.camera_from_object;
            distinct(
                (&p.rotation, p.translation),
                (&q.rotation, q.translation),
                cfg,
                Some(sym),
            )
        }) {
            out.push(*h);
        }
    }
    let total: f64 = out.iter().map(|h| h.weight).sum();
    if total > 0.0 {
        for h in &mut out {
            h.weight /= total;
        }
    }
    out
}

/// What the N-hop run keeps for [`rank_hypotheses`]: the scoring lanes, every hop's
/// `(inliers, rigid)` in draw order, the winning hop's threshold and inlier mask (kept pairs).
#[derive(Debug, Clone)]
pub struct RansacTrail {
    /// The pairs in scoring form.
    pub soa: PairSoA,
    /// Per hop, every hypothesis' inlier count and rigid transform.
    pub hops: Vec<Vec<(u32, Rigid)>>,
    /// Threshold of the hop that produced the solution, metres.
    pub tau: f64,
    /// The solution's inlier mask over kept pairs.
    pub mask: Vec<bool>,
}

/// Up to `count` ranked hypotheses (module docs). Without a trail (one hypothesis asked for, or
/// no hop found an inlier) the result is the solution alone with weight 1.
pub fn rank_hypotheses(
    c: &CalibratedPairs,
    sol: &PoseSolution,
    trail: Option<&RansacTrail>,
    cfg: &HypothesisConfig,
    count: usize,
    sym: Option<&Symmetry>,
) -> Vec<PoseHypothesis> {
    let p0 = sol.camera_from_object;
    let mut out = vec![PoseHypothesis {
        camera_from_object: p0,
        inliers: sol.inliers,
        weight: 1.0,
    }];
    let Some(tr) = trail.filter(|_| count > 1) else {
        return out;
    };
    let first = (&p0.rotation, p0.translation);
    let mut cands: Vec<Rigid> = Vec::new();
    for hop in &tr.hops {
        let mut order: Vec<usize> = (0..hop.len()).filter(|&i| hop[i].0 >= 2).collect();
        order.sort_by(|&a, &b| hop[b].0.cmp(&hop[a].0).then(a.cmp(&b)));
        let start = cands.len();
        for i in order {
            if cands.len() - start >= cfg.candidates_per_hop {
                break;
            }
            let r = hop[i].1;
            let me = (&r.rotation, r.translation);
            if distinct(me, first, cfg, sym)
                && cands[start..]
                    .iter()
                    .all(|q| distinct(me, (&q.rotation, q.translation), cfg, sym))
            {
                cands.push(r);
            }
        }
    }
    let tau2 = tau_squared(tr.tau);
    let mut masks: Vec<Vec<bool>> = cands
        .iter()
        .map(|r| inlier_mask(&tr.soa, &ScoringTransform::new(r, tr.soa.origin), tau2))
        .collect();
    let mut claimed = tr.mask.clone();
    let min_inliers = ((cfg.min_support * sol.inliers as f64).ceil() as usize).max(2);
    while out.len() < count && !cands.is_empty() {
        let free = |m: &[bool]| m.iter().zip(&claimed).filter(|(m, c)| **m && !**c).count();
        let mut best = 0;
        let mut best_n = free(&masks[0]);
        for (i, m) in masks.iter().enumerate().skip(1) {
            let n = free(m);
            if n > best_n {
                best = i;
                best_n = n;
            }
        }
        if best_n < min_inliers {
            break;
        }
        let r = cands.remove(best);
        let m = masks.remove(best);
        let mut src = Vec::with_capacity(2 * best_n);
        let mut dst = Vec::with_capacity(2 * best_n);
        let mut size = DVec3::ZERO;
        for (i, cl) in claimed.iter_mut().enumerate() {
            if m[i] && !*cl {
                *cl = true;
                src.extend([c.scaled_1[i], c.scaled_2[i]]);
                dst.extend([c.points_1[i], c.points_2[i]]);
                size += c.sizes[i];
            }
        }
        let rigid = kabsch(&src, &dst, None).unwrap_or(r);
        let pose = Pose9D::new(rigid.rotation, rigid.translation, size / best_n as f64);
        let me = (&pose.rotation, pose.translation);
        if out.iter().all(|h| {
            let q = &h.camera_from_object;
            distinct(me, (&q.rotation, q.translation), cfg, sym)
        }) {
            out.push(PoseHypothesis {
                camera_from_object: pose,
                inliers: best_n,
                weight: 0.0,
            });
        }
    }
    let total: usize = out.iter().map(|h| h.inliers).sum();
    for h in &mut out {
        h.weight = h.inliers as f64 / total as f64;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis_angle(axis: DVec3, theta: f64) -> DMat3 {
        DMat3::from_axis_angle(axis, theta)
    }

    #[test]
    fn symmetry_distance() {
        let a = DMat3::IDENTITY;
        let flip = axis_angle(DVec3::Y, std::f64::consts::PI);
        assert!((rotation_distance_deg(&a, &flip, None) - 180.0).abs() < 1e-9);
        let sym = Symmetry::discrete(&[flip]);
        assert!(rotation_distance_deg(&a, &flip, Some(&sym)) < 1e-9);
        let spin = axis_angle(DVec3::Y, 1.0);
        let cont = Symmetry::y_continuous();
        assert!(cont.rotation_error_deg(&a, &spin) < 1e-9);
        let tilt = axis_angle(DVec3::X, 0.5);
        assert!((cont.rotation_error_deg(&a, &tilt) - 0.5f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn config_validation() {
        let c = HypothesisConfig::default();
        assert!(c.validate(1).is_ok() && c.validate(MAX_HYPOTHESES).is_ok());
        assert!(c.validate(0).is_err() && c.validate(MAX_HYPOTHESES + 1).is_err());
        let bad = HypothesisConfig {
            min_support: 2.0,
            ..c
        };
        assert!(matches!(bad.validate(2), Err(Error::Config { .. })));
        assert!(serde_json::from_str::<HypothesisConfig>(r#"{"rotation": 3}"#).is_err());
    }
}
