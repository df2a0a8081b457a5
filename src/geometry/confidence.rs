//! A calibrated confidence per object: the predicted probability that the pose is within 10° and
//! 5 cm of the truth (symmetry-aware, as `eval --protocol accuracy` scores it; `docs/EVAL.md`,
//! "Confidence").
//!
//! Two parts:
//! 1. [`ConfidenceSignals`]: cheap evidence the solver already has ([`signals`]), computed from the
//!    calibrated pairs, the N-hop solution and its hops (CONVENTIONS §8) — the inlier ratio, how
//!    far each hop's own consensus pose lies from the final pose, the residual spread of the
//!    inlier correspondences, the spread of the per-pair scales γ and of the box-size head, the
//!    valid-point count and the first hypothesis' weight. They never change the pose.
//! 2. [`ConfidenceModel`]: a logistic regression over the standardized [`features`] of those
//!    signals, `p = σ(b + Σ_j w_j (f_j − μ_j) / s_j)`, fitted by Newton/IRLS with an L2 penalty
//!    ([`ConfidenceModel::fit`]) and stored as JSON in the weights' safetensors metadata under
//!    [`META_CONFIDENCE`] (`docs/WEIGHTS.md`). Weights without that key give no confidence.
//!
//! [`reliability`] and [`expected_calibration_error`] measure how well a confidence is
//! calibrated: 10 equal-width bins, `ECE = Σ_b (n_b / N) |mean confidence_b − observed share_b|`.

use std::path::Path;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::calibration::CalibratedPairs;
use super::hypotheses::PoseHypothesis;
use super::kabsch::{Rigid, kabsch};
use super::nhop::PoseSolution;
use super::pose::rotation_angle;
use super::ransac::{PairSoA, ScoringTransform, fit_hypothesis, inlier_mask, tau_squared};
use crate::{Error, Result};

/// Metadata key of the confidence model (JSON) in a weights file.
pub const META_CONFIDENCE: &str = "unipose9d.confidence";

/// Format version of the stored model.
pub const MODEL_VERSION: u32 = 1;

/// What the confidence predicts.
pub const TARGET: &str = "rotation < 10 deg and translation < 5 cm (symmetry-aware)";

/// Names of the model's features, in order ([`features`]).
pub const FEATURE_NAMES: [&str; NUM_FEATURES] = [
    "ln_inlier_ratio",
    "ln_hop_rotation_deg",
    "ln_hop_translation_m",
    "ln_residual_rel",
    "ln_scale_spread",
    "ln_size_spread",
    "ln_valid_points",
    "first_weight",
];

/// Number of features.
pub const NUM_FEATURES: usize = 8;

/// Per-object evidence for the confidence (module docs). All values are finite.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceSignals {
    /// Inlier pairs of the best set over the kept pairs.
    pub inlier_ratio: f64,
    /// Largest rotation angle (degrees) between a hop's consensus pose (a Kabsch over that hop's
    /// inlier pairs, else its winning minimal sample) and the final pose.
    pub hop_rotation_deg: f64,
    /// Largest distance (m) between a hop's consensus translation and the final one.
    pub hop_translation_m: f64,
    /// RMS residual of the inlier correspondences under the final pose, over the longest side of
    /// the predicted box (all kept pairs when there is no inlier set).
    pub residual_rel: f64,
    /// Standard deviation over mean of the inlier pairs' scales γ.
    pub scale_spread: f64,
    /// RMS deviation of the kept pairs' predicted box sizes from their mean, over the mean's norm.
    pub size_spread: f64,
    /// Valid depth points in the mask.
    pub valid_points: usize,
    /// Weight of the first pose hypothesis (1 with a single hypothesis).
    pub first_weight: f64,
}

/// Computes the signals of one solved object (module docs). `draws` are the hypothesis draws the
/// solution used (`[hop][h]`, kept-pair indices), `hypotheses` the ranked hypotheses.
pub fn signals(
    c: &CalibratedPairs,
    sol: &PoseSolution,
    draws: &[Vec<[usize; 2]>],
    hypotheses: &[PoseHypothesis],
    valid_points: usize,
) -> ConfidenceSignals {
    let pose = &sol.camera_from_object;
    let k = c.len();
    let kept_mask: Vec<bool> = c.kept.iter().map(|&i| sol.inlier_mask[i]).collect();
    let any_inlier = kept_mask.iter().any(|m| *m);
    let in_set = |i: usize| !any_inlier || kept_mask[i];

    // Residuals of both correspondences of every (inlier) pair under the final pose.
    let (mut r2, mut nr) = (0.0, 0usize);
    let (mut g_sum, mut g2_sum, mut ng) = (0.0, 0.0, 0usize);
    for i in (0..k).filter(|&i| in_set(i)) {
        for (x, p) in [
            (c.scaled_1[i], c.points_1[i]),
            (c.scaled_2[i], c.points_2[i]),
        ] {
            r2 += (pose.rotation * x + pose.translation - p).length_squared();
            nr += 1;
        }
        g_sum += c.gamma[i];
        g2_sum += c.gamma[i] * c.gamma[i];
        ng += 1;
    }
    let longest = pose.size.max_element();
    let residual_rel = ratio((r2 / nr.max(1) as f64).sqrt(), longest);
    let g_mean = g_sum / ng.max(1) as f64;
    let g_var = (g2_sum / ng.max(1) as f64 - g_mean * g_mean).max(0.0);
    let scale_spread = ratio(g_var.sqrt(), g_mean);

    let mean_size = c.sizes.iter().copied().sum::<DVec3>() / k.max(1) as f64;
    let size_var = c
        .sizes
        .iter()
        .map(|s| (*s - mean_size).length_squared())
        .sum::<f64>()
        / k.max(1) as f64;
    let size_spread = ratio(size_var.sqrt(), mean_size.length());

    // Every hop's own consensus pose against the final one.
    let soa = PairSoA::new(c);
    let (mut hop_deg, mut hop_m) = (0.0f64, 0.0f64);
    for (h, report) in sol.hops.iter().enumerate() {
        let Some(&pair) = draws.get(h).and_then(|d| d.get(report.best_hypothesis)) else {
            continue;
        };
        if pair[0] >= k || pair[1] >= k {
            continue;
        }
        let minimal = fit_hypothesis(c, pair);
        let rigid = refit(c, &soa, &minimal, report.tau).unwrap_or(minimal);
        hop_deg =
            hop_deg.max(rotation_angle(rigid.rotation.transpose() * pose.rotation).to_degrees());
        hop_m = hop_m.max((rigid.translation - pose.translation).length());
    }
    ConfidenceSignals {
        inlier_ratio: finite_or(sol.inlier_ratio, 0.0),
        hop_rotation_deg: finite_or(hop_deg, 180.0),
        hop_translation_m: finite_or(hop_m, 1.0),
        residual_rel,
        scale_spread,
        size_spread,
        valid_points,
        first_weight: finite_or(hypotheses.first().map_or(1.0, |h| h.weight), 1.0),
    }
}

/// Kabsch over the inlier pairs of `rigid` at threshold `tau` (None with fewer than 2).
fn refit(c: &CalibratedPairs, soa: &PairSoA, rigid: &Rigid, tau: f64) -> Option<Rigid> {
    let mask = inlier_mask(
        soa,
        &ScoringTransform::new(rigid, soa.origin),
        tau_squared(tau),
    );
    let idx: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
    if idx.len() < 2 {
        return None;
    }
    let src: Vec<DVec3> = idx
        .iter()
        .flat_map(|&i| [c.scaled_1[i], c.scaled_2[i]])
        .collect();
    let dst: Vec<DVec3> = idx
        .iter()
        .flat_map(|&i| [c.points_1[i], c.points_2[i]])
        .collect();
    kabsch(&src, &dst, None).ok()
}

/// `a / b`, 0 when not finite (a zero denominator).
fn ratio(a: f64, b: f64) -> f64 {
    finite_or(a / b, 0.0)
}

fn finite_or(x: f64, default: f64) -> f64 {
    if x.is_finite() { x } else { default }
}

/// The model's features of `s`, in [`FEATURE_NAMES`] order: logarithms of the (offset) signals,
/// the first hypothesis' weight as it is.
pub fn features(s: &ConfidenceSignals) -> [f64; NUM_FEATURES] {
    [
        (s.inlier_ratio.max(0.0) + 0.01).ln(),
        (1.0 + s.hop_rotation_deg.max(0.0)).ln(),
        (s.hop_translation_m.max(0.0) + 1e-3).ln(),
        (s.residual_rel.max(0.0) + 1e-4).ln(),
        (s.scale_spread.max(0.0) + 1e-4).ln(),
        (s.size_spread.max(0.0) + 1e-4).ln(),
        (1.0 + s.valid_points as f64).ln(),
        s.first_weight,
    ]
}

/// Summary of the fit stored with the model (informational).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FitSummary {
    /// Objects fitted on.
    pub n: usize,
    /// Of which within 10° and 5 cm.
    pub positives: usize,
    /// Expected calibration error on the fitting data (10 bins).
    pub ece: f64,
    /// Newton iterations.
    pub iterations: usize,
}

/// The stored confidence model (module docs; JSON under [`META_CONFIDENCE`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfidenceModel {
    /// [`MODEL_VERSION`].
    pub version: u32,
    /// What is predicted ([`TARGET`]).
    pub target: String,
    /// [`FEATURE_NAMES`], in order.
    pub features: Vec<String>,
    /// Per-feature mean `μ_j` of the fitting data.
    pub mean: Vec<f64>,
    /// Per-feature scale `s_j > 0` (the standard deviation, 1 for a constant feature).
    pub scale: Vec<f64>,
    /// Coefficients `w_j` of the standardized features.
    pub coef: Vec<f64>,
    /// Intercept `b`.
    pub intercept: f64,
    /// L2 penalty the coefficients were fitted with.
    pub l2: f64,
    /// How the fit went.
    #[serde(default)]
    pub fit: FitSummary,
}

impl ConfidenceModel {
    /// The probability that the pose is within 10° and 5 cm, in `[0, 1]`.
    pub fn predict(&self, s: &ConfidenceSignals) -> f64 {
        self.predict_features(&features(s))
    }

    /// As [`ConfidenceModel::predict`] from the features.
    pub fn predict_features(&self, f: &[f64; NUM_FEATURES]) -> f64 {
        let z = self.intercept
            + f.iter()
                .zip(&self.mean)
                .zip(&self.scale)
                .zip(&self.coef)
                .map(|(((x, m), s), w)| w * (x - m) / s)
                .sum::<f64>();
        sigmoid(z)
    }

    /// Checks the version, the feature names, the lengths and that every number is finite
    /// (scales positive); `path` names the weights file in the error.
    ///
    /// # Errors
    /// [`Error::BadWeights`] naming the file, the metadata key and the fault.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |m: String| {
            Err(Error::BadWeights {
                path: path.to_path_buf(),
                message: format!("metadata {META_CONFIDENCE}: {m}"),
            })
        };
        if self.version != MODEL_VERSION {
            return bad(format!(
                "version {} is not the supported {MODEL_VERSION}",
                self.version
            ));
        }
        if self.features != FEATURE_NAMES {
            return bad(format!(
                "features {:?} are not this build's {FEATURE_NAMES:?}",
                self.features
            ));
        }
        for (name, v) in [
            ("mean", &self.mean),
            ("scale", &self.scale),
            ("coef", &self.coef),
        ] {
            if v.len() != NUM_FEATURES {
                return bad(format!(
                    "{name} has {} values, expected {NUM_FEATURES}",
                    v.len()
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return bad(format!("{name}[{i}] = {} is not finite", v[i]));
            }
        }
        if let Some(i) = self.scale.iter().position(|s| *s <= 0.0) {
            return bad(format!("scale[{i}] = {} must be > 0", self.scale[i]));
        }
        if !self.intercept.is_finite() {
            return bad(format!("intercept {} is not finite", self.intercept));
        }
        if !(self.l2.is_finite() && self.l2 >= 0.0) {
            return bad(format!("l2 {} must be finite and ≥ 0", self.l2));
        }
        Ok(())
    }

    /// Parses and validates the metadata value.
    ///
    /// # Errors
    /// [`Error::BadWeights`] when it is not a model's JSON or fails [`ConfidenceModel::validate`].
    pub fn from_json(json: &str, path: &Path) -> Result<Self> {
        let m: ConfidenceModel = serde_json::from_str(json).map_err(|e| Error::BadWeights {
            path: path.to_path_buf(),
            message: format!("metadata {META_CONFIDENCE} is not a confidence model: {e}"),
        })?;
        m.validate(path)?;
        Ok(m)
    }

    /// The model stored in a weights header's metadata, if any (validated).
    ///
    /// # Errors
    /// As [`ConfidenceModel::from_json`].
    pub fn from_metadata(
        metadata: &std::collections::BTreeMap<String, String>,
        path: &Path,
    ) -> Result<Option<Self>> {
        metadata
            .get(META_CONFIDENCE)
            .map(|s| Self::from_json(s, path))
            .transpose()
    }

    /// The metadata value (compact JSON).
    ///
    /// # Errors
    /// [`Error::Config`] if serialization fails.
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string(self).map_err(|e| Error::Config {
            message: format!("cannot serialize the confidence model: {e}"),
        })
    }

    /// Fits the model to `signals` with outcomes `hit` (within 10° and 5 cm) by Newton/IRLS on
    /// the standardized features, with penalty `l2 · Σ w_j²/2` on the coefficients (and
    /// `1e-3 · l2` on the intercept, so a set with one outcome only still gives a finite model).
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for no data, unequal lengths, a negative or non-finite `l2`, or
    /// non-finite features; [`Error::Degenerate`] if Newton does not converge.
    pub fn fit(signals: &[ConfidenceSignals], hit: &[bool], l2: f64) -> Result<Self> {
        let x: Vec<[f64; NUM_FEATURES]> = signals.iter().map(features).collect();
        Self::fit_features(&x, hit, l2)
    }

    /// As [`ConfidenceModel::fit`] on feature rows (in [`FEATURE_NAMES`] order).
    ///
    /// # Errors
    /// As [`ConfidenceModel::fit`].
    pub fn fit_features(x: &[[f64; NUM_FEATURES]], hit: &[bool], l2: f64) -> Result<Self> {
        if x.is_empty() || x.len() != hit.len() {
            return Err(Error::invalid(
                "confidence fit",
                format!(
                    "{} feature rows but {} outcomes (need ≥ 1, equal)",
                    x.len(),
                    hit.len()
                ),
            ));
        }
        if !(l2.is_finite() && l2 >= 0.0) {
            return Err(Error::invalid(
                "confidence fit",
                format!("l2 must be finite and ≥ 0, got {l2}"),
            ));
        }
        if let Some(i) = x.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
            return Err(Error::invalid(
                "confidence fit",
                format!("row {i} has a non-finite feature: {:?}", x[i]),
            ));
        }
        let n = x.len() as f64;
        let mut mean = [0.0; NUM_FEATURES];
        let mut scale = [0.0; NUM_FEATURES];
        for j in 0..NUM_FEATURES {
            mean[j] = x.iter().map(|r| r[j]).sum::<f64>() / n;
            let var = x.iter().map(|r| (r[j] - mean[j]).powi(2)).sum::<f64>() / n;
            scale[j] = if var.sqrt() > 1e-9 { var.sqrt() } else { 1.0 };
        }
        // Design rows [1, z_1, …, z_d].
        const D: usize = NUM_FEATURES + 1;
        let z: Vec<[f64; D]> = x
            .iter()
            .map(|r| {
                let mut row = [1.0; D];
                for j in 0..NUM_FEATURES {
                    row[j + 1] = (r[j] - mean[j]) / scale[j];
                }
                row
            })
            .collect();
        let y: Vec<f64> = hit.iter().map(|&h| if h { 1.0 } else { 0.0 }).collect();
        let mut penalty = [l2; D];
        penalty[0] = 1e-3 * l2;
        let objective = |beta: &[f64; D]| -> f64 {
            let mut f = 0.0;
            for (row, &yi) in z.iter().zip(&y) {
                let eta = dot(row, beta);
                // −log-likelihood, stable: log(1 + e^η) − y η.
                f += softplus(eta) - yi * eta;
            }
            f + 0.5 * (0..D).map(|j| penalty[j] * beta[j] * beta[j]).sum::<f64>()
        };
        let mut beta = [0.0; D];
        let mut f_old = objective(&beta);
        let mut iterations = 0;
        let mut converged = false;
        for it in 1..=100 {
            iterations = it;
            let mut grad = [0.0; D];
            let mut hess = [[0.0; D]; D];
            for (row, &yi) in z.iter().zip(&y) {
                let p = sigmoid(dot(row, &beta));
                let w = (p * (1.0 - p)).max(1e-12);
                for a in 0..D {
                    grad[a] += (p - yi) * row[a];
                    for b in 0..D {
                        hess[a][b] += w * row[a] * row[b];
                    }
                }
            }
            for a in 0..D {
                grad[a] += penalty[a] * beta[a];
                hess[a][a] += penalty[a] + 1e-9;
            }
            let step = solve_spd(hess, grad).ok_or_else(|| Error::Degenerate {
                message: "confidence fit: the Hessian is singular".into(),
            })?;
            // Newton step with backtracking.
            let mut t = 1.0;
            let mut next = beta;
            let mut f_new = f_old;
            for _ in 0..40 {
                for a in 0..D {
                    next[a] = beta[a] - t * step[a];
                }
                f_new = objective(&next);
                if f_new <= f_old {
                    break;
                }
                t *= 0.5;
            }
            let change = (0..D)
                .map(|a| (next[a] - beta[a]).abs())
                .fold(0.0, f64::max);
            beta = next;
            let df = f_old - f_new;
            f_old = f_new;
            if change < 1e-10 || df.abs() < 1e-12 * (1.0 + f_old.abs()) {
                converged = true;
                break;
            }
        }
        if !converged || beta.iter().any(|b| !b.is_finite()) {
            return Err(Error::Degenerate {
                message: format!(
                    "confidence fit did not converge in {iterations} Newton iterations"
                ),
            });
        }
        let mut model = ConfidenceModel {
            version: MODEL_VERSION,
            target: TARGET.to_string(),
            features: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
            mean: mean.to_vec(),
            scale: scale.to_vec(),
            coef: beta[1..].to_vec(),
            intercept: beta[0],
            l2,
            fit: FitSummary::default(),
        };
        let p: Vec<f64> = x.iter().map(|r| model.predict_features(r)).collect();
        model.fit = FitSummary {
            n: x.len(),
            positives: hit.iter().filter(|h| **h).count(),
            ece: expected_calibration_error(&p, hit),
            iterations,
        };
        Ok(model)
    }
}

fn dot<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `1 / (1 + e^−z)`, stable for large |z|.
pub fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

fn softplus(z: f64) -> f64 {
    if z > 0.0 {
        z + (-z).exp().ln_1p()
    } else {
        z.exp().ln_1p()
    }
}

/// Solves `A s = g` for a symmetric positive definite `A` (Cholesky); None if it is not.
fn solve_spd<const D: usize>(a: [[f64; D]; D], g: [f64; D]) -> Option<[f64; D]> {
    let mut l = [[0.0; D]; D];
    for i in 0..D {
        for j in 0..=i {
            let s = a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0.0; D];
    for i in 0..D {
        y[i] = (g[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut s = [0.0; D];
    for i in (0..D).rev() {
        s[i] = (y[i] - (i + 1..D).map(|k| l[k][i] * s[k]).sum::<f64>()) / l[i][i];
    }
    Some(s)
}

/// Number of equal-width confidence bins of [`reliability`].
pub const RELIABILITY_BINS: usize = 10;

/// One bin of a reliability table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReliabilityBin {
    /// Confidence range `[lo, hi)` (the last bin includes 1).
    pub lo: f64,
    pub hi: f64,
    /// Objects in the bin.
    pub n: usize,
    /// Their mean confidence (NaN when empty).
    pub mean_confidence: f64,
    /// Share of them within 10° and 5 cm (NaN when empty).
    pub observed: f64,
}

/// The reliability table of `confidence` against `hit`: [`RELIABILITY_BINS`] bins of width 0.1
/// (confidences are clamped to `[0, 1]`; non-finite ones are skipped).
pub fn reliability(confidence: &[f64], hit: &[bool]) -> Vec<ReliabilityBin> {
    let nb = RELIABILITY_BINS;
    let mut sum = vec![0.0; nb];
    let mut pos = vec![0usize; nb];
    let mut cnt = vec![0usize; nb];
    for (&c, &h) in confidence.iter().zip(hit) {
        if !c.is_finite() {
            continue;
        }
        let c = c.clamp(0.0, 1.0);
        let b = ((c * nb as f64) as usize).min(nb - 1);
        sum[b] += c;
        cnt[b] += 1;
        pos[b] += h as usize;
    }
    (0..nb)
        .map(|b| {
            let n = cnt[b];
            let mean = |v: f64| if n == 0 { f64::NAN } else { v / n as f64 };
            ReliabilityBin {
                lo: b as f64 / nb as f64,
                hi: (b + 1) as f64 / nb as f64,
                n,
                mean_confidence: mean(sum[b]),
                observed: mean(pos[b] as f64),
            }
        })
        .collect()
}

/// Expected calibration error over the [`reliability`] bins: `Σ_b (n_b / N) |mean_b − observed_b|`
/// (NaN for no finite confidence).
pub fn expected_calibration_error(confidence: &[f64], hit: &[bool]) -> f64 {
    let bins = reliability(confidence, hit);
    let total: usize = bins.iter().map(|b| b.n).sum();
    if total == 0 {
        return f64::NAN;
    }
    bins.iter()
        .filter(|b| b.n > 0)
        .map(|b| b.n as f64 / total as f64 * (b.mean_confidence - b.observed).abs())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{ChaCha8Rng, Rng, SeedableRng};

    fn uniform(rng: &mut ChaCha8Rng) -> f64 {
        (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        // Box–Muller.
        let u1 = uniform(rng).max(1e-12);
        let u2 = uniform(rng);
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    #[test]
    fn fit_recovers_known_coefficients() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let truth_w = [1.5, -1.0, 0.5, 0.0, 0.0, 0.8, -0.4, 0.0];
        let truth_b = -0.7;
        let n = 20_000;
        let mut x = Vec::with_capacity(n);
        let mut y = Vec::with_capacity(n);
        for _ in 0..n {
            // Standard normal features: the standardization is nearly the identity.
            let r: [f64; NUM_FEATURES] = std::array::from_fn(|_| normal(&mut rng));
            let p = sigmoid(truth_b + dot(&r, &truth_w));
            x.push(r);
            y.push(uniform(&mut rng) < p);
        }
        let m = ConfidenceModel::fit_features(&x, &y, 1e-3).unwrap();
        // Back to raw-feature coefficients: w_raw = w / s, b_raw = b − Σ w μ / s.
        let b_raw = m.intercept
            - (0..NUM_FEATURES)
                .map(|j| m.coef[j] * m.mean[j] / m.scale[j])
                .sum::<f64>();
        for (j, truth) in truth_w.iter().enumerate() {
            let w = m.coef[j] / m.scale[j];
            assert!((w - truth).abs() < 0.08, "w{j} = {w}, truth {truth}");
        }
        assert!((b_raw - truth_b).abs() < 0.08, "b = {b_raw}");
        // A well-specified model is calibrated on its own data.
        assert!(m.fit.ece < 0.02, "ece {}", m.fit.ece);
        assert_eq!(m.fit.n, n);
        m.validate(Path::new("w.safetensors")).unwrap();
    }

    #[test]
    fn fit_with_one_outcome_is_finite_and_near_the_base_rate() {
        let x: Vec<[f64; NUM_FEATURES]> = (0..50)
            .map(|i| std::array::from_fn(|j| (i * (j + 1)) as f64 * 0.01))
            .collect();
        let y = vec![false; 50];
        let m = ConfidenceModel::fit_features(&x, &y, 1.0).unwrap();
        assert!(
            m.intercept.is_finite() && m.intercept < -5.0,
            "{}",
            m.intercept
        );
        assert!(x.iter().all(|r| m.predict_features(r) < 0.01));
        assert!(ConfidenceModel::fit_features(&x, &y[..3], 1.0).is_err());
        assert!(ConfidenceModel::fit_features(&[], &[], 1.0).is_err());
        assert!(ConfidenceModel::fit_features(&x, &y, f64::NAN).is_err());
    }

    #[test]
    fn ece_of_known_tables() {
        // Perfectly calibrated within each bin: 0.05 said, 1 of 20 right; 0.95 said, 19 of 20.
        let mut c = vec![0.05; 20];
        c.extend(vec![0.95; 20]);
        let mut h = vec![false; 20];
        h[0] = true;
        h.extend((0..20).map(|i| i != 0));
        assert!(expected_calibration_error(&c, &h).abs() < 1e-12);
        // Always 0.8 but right half the time: ECE 0.3.
        let c = vec![0.8; 10];
        let h: Vec<bool> = (0..10).map(|i| i % 2 == 0).collect();
        assert!((expected_calibration_error(&c, &h) - 0.3).abs() < 1e-12);
        let bins = reliability(&c, &h);
        assert_eq!(bins.len(), 10);
        assert_eq!(bins[8].n, 10);
        assert!((bins[8].observed - 0.5).abs() < 1e-12);
        assert!(bins[0].mean_confidence.is_nan());
        // 1.0 falls in the last bin; two bins weighted by count.
        let c = [1.0, 0.0, 0.0, 0.0];
        let h = [true, true, false, false];
        assert_eq!(reliability(&c, &h)[9].n, 1);
        // bin 0: conf 0, observed 1/3 → 3/4 · 1/3; bin 9: 0.
        assert!((expected_calibration_error(&c, &h) - 0.25).abs() < 1e-12);
        assert!(expected_calibration_error(&[], &[]).is_nan());
    }

    fn model() -> ConfidenceModel {
        ConfidenceModel {
            version: MODEL_VERSION,
            target: TARGET.into(),
            features: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
            mean: vec![0.0; NUM_FEATURES],
            scale: vec![1.0; NUM_FEATURES],
            coef: vec![0.5; NUM_FEATURES],
            intercept: -1.0,
            l2: 1.0,
            fit: FitSummary::default(),
        }
    }

    #[test]
    fn json_round_trip_and_validation_errors() {
        let p = Path::new("some.safetensors");
        let m = model();
        let back = ConfidenceModel::from_json(&m.to_json().unwrap(), p).unwrap();
        assert_eq!(back, m);
        let msg = |m: ConfidenceModel| match ConfidenceModel::from_json(&m.to_json().unwrap(), p) {
            Err(Error::BadWeights { path, message }) => {
                assert_eq!(path, p);
                message
            }
            other => panic!("expected BadWeights, got {other:?}"),
        };
        let mut bad = model();
        bad.coef[3] = f64::NAN; // serializes as null → not a number
        assert!(ConfidenceModel::from_json(&bad.to_json().unwrap(), p).is_err());
        let mut bad = model();
        bad.features[2] = "something_else".into();
        assert!(msg(bad).contains("features"));
        let mut bad = model();
        bad.mean.pop();
        assert!(msg(bad).contains("mean has 7 values"));
        let mut bad = model();
        bad.scale[1] = 0.0;
        assert!(msg(bad).contains("scale[1]"));
        let mut bad = model();
        bad.version = 9;
        assert!(msg(bad).contains("version 9"));
        assert!(matches!(
            ConfidenceModel::from_json("{\"version\": 1}", p),
            Err(Error::BadWeights { .. })
        ));
        let mut bad = model();
        bad.intercept = f64::INFINITY;
        assert!(
            bad.validate(p)
                .unwrap_err()
                .to_string()
                .contains("intercept")
        );
        // Metadata without the key: no model.
        let meta = std::collections::BTreeMap::new();
        assert_eq!(ConfidenceModel::from_metadata(&meta, p).unwrap(), None);
    }

    #[test]
    fn predict_is_a_probability_and_monotone_in_the_coefficients() {
        let m = model();
        let s = ConfidenceSignals {
            inlier_ratio: 0.3,
            valid_points: 500,
            first_weight: 1.0,
            ..ConfidenceSignals::default()
        };
        let p = m.predict(&s);
        assert!((0.0..=1.0).contains(&p));
        let better = ConfidenceSignals {
            inlier_ratio: 0.6,
            ..s
        };
        assert!(m.predict(&better) > p);
        assert!(features(&s).iter().all(|f| f.is_finite()));
    }
}
