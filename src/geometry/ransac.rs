//! One RANSAC-Umeyama hop over calibrated pairs (paper §3.4, Algorithm 1 line 4; CONVENTIONS §8, §9):
//! `H` hypotheses, each a rigid Kabsch fit ([`kabsch_fast`]) to the 4 correspondences of 2
//! distinct pairs; a pair is an inlier iff both residuals `‖R x^s + t − p‖` are under τ; score =
//! inlier pairs; ties go to the lowest hypothesis index.
//!
//! Layout and determinism: the pairs are stored as structure-of-arrays f32 lanes ([`PairSoA`],
//! observed points centred on their mean so f32 keeps µm precision), the residual loop is a
//! branch-free count the compiler vectorizes, and rayon splits the hypotheses into fixed batches.
//! Every hypothesis' score is a pure function of its draw, and the arg-max runs sequentially
//! afterwards, so the result is identical for any thread count.
//!
//! Hypothesis draws ([`draw_pair_indices`]) come from the caller's RNG sequentially, before any
//! parallel work: for each hypothesis `a = below(K)`, `b = below(K − 1)`, `b += (b ≥ a)`, where
//! `below(n)` is [`crate::rng::below`] on 32-bit words (Lemire's unbiased multiply-shift).

use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::calibration::CalibratedPairs;
use super::kabsch::{Rigid, kabsch_fast};
use crate::rng::{Rng, Word, ordered_pairs};
use crate::{Error, Result};

/// Configuration of the N-hop RANSAC-Kabsch solver. `Default` is the paper / CONVENTIONS §8 setting.
/// Missing JSON fields take their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RansacConfig {
    /// Hypotheses per hop, `H` (512).
    pub hypotheses: usize,
    /// Number of hops (3).
    pub hops: usize,
    /// `τ0 = tau0_factor · median_T ‖ŝ_T‖∞` (0.1).
    pub tau0_factor: f64,
    /// Absolute initial threshold in metres; overrides `tau0_factor` when set (None).
    pub tau0: Option<f64>,
    /// After a hop with enough support, `τ = tighten_factor · mean_{T∈I} ‖ŝ_T‖∞` (0.05).
    pub tighten_factor: f64,
    /// After a hop without enough support, `τ = relax_factor · τ` (1.5).
    pub relax_factor: f64,
    /// "Enough support": inlier pairs ≥ `min_inlier_ratio` × kept pairs (0.1).
    pub min_inlier_ratio: f64,
    /// The result is flagged `weak` when its inlier ratio is under this (0.1).
    pub weak_ratio: f64,
    /// Pairs with `‖x̂_i2 − x̂_i1‖` under this are dropped before RANSAC (1e-3).
    pub min_nocs_distance: f64,
}

/// Largest number of RANSAC hypotheses over all hops (each is a Kabsch–Umeyama solve).
pub const MAX_HYPOTHESES: usize = 1 << 16;
/// Largest number of hops.
pub const MAX_HOPS: usize = 16;

impl Default for RansacConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl RansacConfig {
    /// The paper / CONVENTIONS §8 setting: 512 hypotheses, 3 hops, τ0 = 0.1·median‖ŝ‖∞, tighten 0.05,
    /// relax 1.5, 10% support, 10% weak ratio, drop `‖Δx̂‖ < 1e-3`.
    pub fn paper() -> Self {
        Self {
            hypotheses: 512,
            hops: 3,
            tau0_factor: 0.1,
            tau0: None,
            tighten_factor: 0.05,
            relax_factor: 1.5,
            min_inlier_ratio: 0.1,
            weak_ratio: 0.1,
            min_nocs_distance: 1e-3,
        }
    }

    /// A cheaper preset (128 hypotheses per hop) for previews; otherwise the paper setting.
    pub fn fast() -> Self {
        Self {
            hypotheses: 128,
            ..Self::paper()
        }
    }

    /// Checks ranges.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config { message: m });
        if self.hypotheses == 0 || self.hypotheses > MAX_HYPOTHESES {
            return bad(format!(
                "ransac.hypotheses must be in 1..={MAX_HYPOTHESES}, got {}",
                self.hypotheses
            ));
        }
        if self.hops == 0 || self.hops > MAX_HOPS {
            return bad(format!(
                "ransac.hops must be in 1..={MAX_HOPS}, got {}",
                self.hops
            ));
        }
        if self.hypotheses * self.hops > MAX_HYPOTHESES {
            return bad(format!(
                "ransac.hypotheses × ransac.hops = {} × {} exceeds {MAX_HYPOTHESES}",
                self.hypotheses, self.hops
            ));
        }
        let positive = [
            ("tau0_factor", self.tau0_factor),
            ("tighten_factor", self.tighten_factor),
            ("relax_factor", self.relax_factor),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("ransac.{name} must be finite and > 0, got {v}"));
            }
        }
        if let Some(t) = self.tau0
            && !(t.is_finite() && t > 0.0)
        {
            return bad(format!("ransac.tau0 must be finite and > 0 m, got {t}"));
        }
        for (name, v) in [
            ("min_inlier_ratio", self.min_inlier_ratio),
            ("weak_ratio", self.weak_ratio),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("ransac.{name} must be in [0, 1], got {v}"));
            }
        }
        if !(self.min_nocs_distance.is_finite() && self.min_nocs_distance >= 0.0) {
            return bad(format!(
                "ransac.min_nocs_distance must be finite and ≥ 0, got {}",
                self.min_nocs_distance
            ));
        }
        Ok(())
    }
}

/// Draws `count` hypotheses, each 2 distinct indices in `0..k` (`k ≥ 2`), sequentially
/// ([`crate::rng::ordered_pairs`] on 32-bit words).
pub fn draw_pair_indices<R: Rng + ?Sized>(rng: &mut R, k: usize, count: usize) -> Vec<[usize; 2]> {
    ordered_pairs(rng, k, count, Word::U32)
}

/// Calibrated pairs as f32 structure-of-arrays for the scoring loop. Observed points are
/// stored relative to `origin` (their f64 mean), scaled NOCS as they are.
#[derive(Debug, Clone)]
pub struct PairSoA {
    /// Mean of all observed points (f64), subtracted from the `p*` lanes.
    pub origin: DVec3,
    /// `x^s_i1` lanes x, y, z.
    pub x1: [Vec<f32>; 3],
    /// `p_i1 − origin` lanes.
    pub p1: [Vec<f32>; 3],
    /// `x^s_i2` lanes.
    pub x2: [Vec<f32>; 3],
    /// `p_i2 − origin` lanes.
    pub p2: [Vec<f32>; 3],
}

impl PairSoA {
    /// Builds the lanes from calibrated pairs.
    pub fn new(c: &CalibratedPairs) -> Self {
        let k = c.len();
        let origin = if k == 0 {
            DVec3::ZERO
        } else {
            (c.points_1.iter().copied().sum::<DVec3>() + c.points_2.iter().copied().sum::<DVec3>())
                / (2 * k) as f64
        };
        let lanes = |v: &[DVec3], shift: DVec3| -> [Vec<f32>; 3] {
            std::array::from_fn(|d| v.iter().map(|p| (p[d] - shift[d]) as f32).collect())
        };
        Self {
            origin,
            x1: lanes(&c.scaled_1, DVec3::ZERO),
            p1: lanes(&c.points_1, origin),
            x2: lanes(&c.scaled_2, DVec3::ZERO),
            p2: lanes(&c.points_2, origin),
        }
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.x1[0].len()
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A hypothesis in scoring form: f32 rotation (row-major) and translation relative to the
/// SoA origin.
#[derive(Debug, Clone, Copy)]
pub struct ScoringTransform {
    r: [[f32; 3]; 3],
    t: [f32; 3],
}

impl ScoringTransform {
    /// From a rigid transform in the original camera frame.
    pub fn new(rigid: &Rigid, origin: DVec3) -> Self {
        let t = rigid.translation - origin;
        let m = rigid.rotation;
        Self {
            r: std::array::from_fn(|i| std::array::from_fn(|j| m.col(j)[i] as f32)),
            t: [t.x as f32, t.y as f32, t.z as f32],
        }
    }
}

/// Squared residuals of both correspondences of pair `i` under `h` (the scoring arithmetic,
/// shared by [`count_inliers`] and [`inlier_mask`] so the two always agree).
#[inline(always)]
fn residuals2(h: &ScoringTransform, x: [f32; 3], p: [f32; 3]) -> f32 {
    let r = &h.r;
    let dx = r[0][0] * x[0] + r[0][1] * x[1] + r[0][2] * x[2] + h.t[0] - p[0];
    let dy = r[1][0] * x[0] + r[1][1] * x[1] + r[1][2] * x[2] + h.t[1] - p[1];
    let dz = r[2][0] * x[0] + r[2][1] * x[1] + r[2][2] * x[2] + h.t[2] - p[2];
    dx * dx + dy * dy + dz * dz
}

/// Number of pairs whose two residuals are both `< τ` (compared as squares in f32). This is
/// the vectorized hot loop: branch-free, fixed-length slices, integer count. On x86-64 it runs
/// the same code compiled for AVX2 when the CPU has it (chosen at run time); Rust
/// never contracts `a * b + c` into an FMA, so every width gives bit-identical residuals.
#[inline(never)]
pub fn count_inliers(soa: &PairSoA, h: &ScoringTransform, tau2: f32) -> u32 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { count_inliers_avx2(soa, h, tau2) };
        }
    }
    count_inliers_portable(soa, h, tau2)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn count_inliers_avx2(soa: &PairSoA, h: &ScoringTransform, tau2: f32) -> u32 {
    count_inliers_body(soa, h, tau2)
}

/// The scoring loop compiled for the baseline target (SSE2 on x86-64).
pub fn count_inliers_portable(soa: &PairSoA, h: &ScoringTransform, tau2: f32) -> u32 {
    count_inliers_body(soa, h, tau2)
}

#[inline(always)]
fn count_inliers_body(soa: &PairSoA, h: &ScoringTransform, tau2: f32) -> u32 {
    let n = soa.len();
    let (x1x, x1y, x1z) = (&soa.x1[0][..n], &soa.x1[1][..n], &soa.x1[2][..n]);
    let (p1x, p1y, p1z) = (&soa.p1[0][..n], &soa.p1[1][..n], &soa.p1[2][..n]);
    let (x2x, x2y, x2z) = (&soa.x2[0][..n], &soa.x2[1][..n], &soa.x2[2][..n]);
    let (p2x, p2y, p2z) = (&soa.p2[0][..n], &soa.p2[1][..n], &soa.p2[2][..n]);
    let mut count = 0u32;
    for i in 0..n {
        let d1 = residuals2(h, [x1x[i], x1y[i], x1z[i]], [p1x[i], p1y[i], p1z[i]]);
        let d2 = residuals2(h, [x2x[i], x2y[i], x2z[i]], [p2x[i], p2y[i], p2z[i]]);
        count += ((d1 < tau2) & (d2 < tau2)) as u32;
    }
    count
}

/// Inlier mask over the SoA pairs with exactly the arithmetic of [`count_inliers`].
pub fn inlier_mask(soa: &PairSoA, h: &ScoringTransform, tau2: f32) -> Vec<bool> {
    (0..soa.len())
        .map(|i| {
            let d1 = residuals2(
                h,
                [soa.x1[0][i], soa.x1[1][i], soa.x1[2][i]],
                [soa.p1[0][i], soa.p1[1][i], soa.p1[2][i]],
            );
            let d2 = residuals2(
                h,
                [soa.x2[0][i], soa.x2[1][i], soa.x2[2][i]],
                [soa.p2[0][i], soa.p2[1][i], soa.p2[2][i]],
            );
            (d1 < tau2) & (d2 < tau2)
        })
        .collect()
}

/// Minimal-sample fit of hypothesis `[a, b]` (kept-pair indices): rigid Kabsch (Horn fast
/// path, f64) on `(x^s_a1, p_a1), (x^s_a2, p_a2), (x^s_b1, p_b1), (x^s_b2, p_b2)`.
pub fn fit_hypothesis(c: &CalibratedPairs, pair: [usize; 2]) -> Rigid {
    let [a, b] = pair;
    let src = [c.scaled_1[a], c.scaled_2[a], c.scaled_1[b], c.scaled_2[b]];
    let dst = [c.points_1[a], c.points_2[a], c.points_1[b], c.points_2[b]];
    kabsch_fast(&src, &dst)
}

/// The squared threshold in the scoring precision.
pub fn tau_squared(tau: f64) -> f32 {
    (tau * tau) as f32
}

/// Outcome of one hop.
#[derive(Debug, Clone)]
pub struct HopOutcome {
    /// Index of the winning hypothesis within this hop's draws (lowest on ties).
    pub best_hypothesis: usize,
    /// Its inlier-pair count.
    pub inliers: usize,
    /// Its rigid transform.
    pub rigid: Rigid,
    /// Inlier mask over kept pairs.
    pub mask: Vec<bool>,
}

/// Hypotheses per rayon task. Fixed, so the work split never depends on the thread count (the
/// result would not anyway: scores are per hypothesis and the arg-max is sequential).
pub const BATCH: usize = 16;

/// Runs one RANSAC hop with threshold `tau` over the given draws (kept-pair indices, each
/// `< c.len()` and distinct — checked by the caller).
pub fn run_hop(c: &CalibratedPairs, soa: &PairSoA, draws: &[[usize; 2]], tau: f64) -> HopOutcome {
    run_hop_scored(c, soa, draws, tau).0
}

/// As [`run_hop`], also returning every hypothesis' `(inlier count, rigid)` in draw order (the
/// candidates of [`super::hypotheses`]).
pub fn run_hop_scored(
    c: &CalibratedPairs,
    soa: &PairSoA,
    draws: &[[usize; 2]],
    tau: f64,
) -> (HopOutcome, Vec<(u32, Rigid)>) {
    let tau2 = tau_squared(tau);
    let scores: Vec<(u32, Rigid)> = draws
        .par_chunks(BATCH)
        .flat_map_iter(|chunk| {
            chunk.iter().map(|&d| {
                let rigid = fit_hypothesis(c, d);
                let h = ScoringTransform::new(&rigid, soa.origin);
                (count_inliers(soa, &h, tau2), rigid)
            })
        })
        .collect();
    let mut best = 0usize;
    for (i, s) in scores.iter().enumerate() {
        if s.0 > scores[best].0 {
            best = i;
        }
    }
    let (count, rigid) = scores.get(best).copied().unwrap_or((
        0,
        Rigid {
            rotation: glam::DMat3::IDENTITY,
            translation: DVec3::ZERO,
        },
    ));
    let mask = inlier_mask(soa, &ScoringTransform::new(&rigid, soa.origin), tau2);
    let out = HopOutcome {
        best_hypothesis: best,
        inliers: count as usize,
        rigid,
        mask,
    };
    (out, scores)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    #[test]
    fn hypotheses_are_distinct_pairs() {
        let mut rng = seeded(1);
        let d = draw_pair_indices(&mut rng, 2, 100);
        assert!(d.iter().all(|p| p[0] != p[1] && p[0] < 2 && p[1] < 2));
    }

    #[test]
    fn config_validation() {
        assert!(RansacConfig::default().validate().is_ok());
        let c = RansacConfig {
            hops: 0,
            ..Default::default()
        };
        assert!(matches!(c.validate(), Err(Error::Config { .. })));
        let c: RansacConfig = serde_json::from_str(r#"{"hypotheses": 64, "tau0": 0.01}"#).unwrap();
        assert_eq!(c.hypotheses, 64);
        assert_eq!(c.hops, 3);
        assert_eq!(c.tau0, Some(0.01));
        assert!(serde_json::from_str::<RansacConfig>(r#"{"hypothesis": 64}"#).is_err());
    }
}
