//! Seeded synthetic pair correspondences with a known pose, for property tests, benchmarks and
//! the shipped `samples/pairs.json` (not part of the paper; it exercises CONVENTIONS §8).
//!
//! Model ([`SyntheticSpec`]): rotation uniform on SO(3) (normalized Gaussian quaternion),
//! translation uniform in a ball of radius `max_translation` (3 m), longest box side
//! log-uniform in `[min_size, max_size]` (2 cm – 2 m) and the two other sides that times a
//! uniform factor in `[min_aspect, 1]` (0.2, so aspect ratios up to 5:1), the longest axis chosen
//! at random (`min_aspect = 0` instead draws each side log-uniform on its own, aspect up to
//! 100:1); `points` points uniform on the box surface;
//! `pairs` pairs of distinct points; NOCS `x = p_obj / max(s)` (CONVENTIONS §1); observed points
//! `R p_obj + t` plus i.i.d. Gaussian noise of standard deviation `noise · max(s)` per axis;
//! exactly `round(outlier_ratio · pairs)` pairs (chosen at random) get both NOCS replaced by
//! uniform draws in `[-0.5, 0.5]³`; the per-pair predicted size is the true size.

use glam::{DMat3, DQuat, DVec3};

use super::calibration::PairInput;
use super::pose::Pose9D;
use crate::rng::{Rng, Word, below, ordered_pairs};

/// Parameters of [`generate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticSpec {
    /// Number of pairs `T`.
    pub pairs: usize,
    /// Number of surface points the pairs are drawn from.
    pub points: usize,
    /// Fraction of outlier pairs (random NOCS), `[0, 1]`.
    pub outlier_ratio: f64,
    /// Point noise standard deviation per axis, as a fraction of the longest box side.
    pub noise: f64,
    /// Largest translation norm, metres.
    pub max_translation: f64,
    /// Smallest box extent, metres.
    pub min_size: f64,
    /// Largest box extent, metres.
    pub max_size: f64,
    /// Smallest ratio of a box side to the longest side; 0 draws the sides independently.
    pub min_aspect: f64,
}

impl Default for SyntheticSpec {
    /// 2048 pairs from 1024 points, 30% outliers, 2% noise, |t| ≤ 3 m, longest side 2 cm – 2 m,
    /// aspect ratios up to 5:1.
    fn default() -> Self {
        Self {
            pairs: 2048,
            points: 1024,
            outlier_ratio: 0.3,
            noise: 0.02,
            max_translation: 3.0,
            min_size: 0.02,
            max_size: 2.0,
            min_aspect: 0.2,
        }
    }
}

/// Generated correspondences and their ground truth.
#[derive(Debug, Clone)]
pub struct SyntheticPairs {
    /// Observed `p_i1`.
    pub points_1: Vec<[f64; 3]>,
    /// Observed `p_i2`.
    pub points_2: Vec<[f64; 3]>,
    /// NOCS `x̂_i1`.
    pub nocs_1: Vec<[f64; 3]>,
    /// NOCS `x̂_i2`.
    pub nocs_2: Vec<[f64; 3]>,
    /// Predicted sizes (the true size).
    pub sizes: Vec<[f64; 3]>,
    /// Which pairs are outliers.
    pub outlier: Vec<bool>,
    /// The true `camera_from_object`.
    pub truth: Pose9D,
}

impl SyntheticPairs {
    /// Borrowed solver input.
    pub fn input(&self) -> PairInput<'_, [f64; 3]> {
        PairInput {
            points_1: &self.points_1,
            points_2: &self.points_2,
            nocs_1: &self.nocs_1,
            nocs_2: &self.nocs_2,
            sizes: &self.sizes,
        }
    }
}

/// Uniform f64 in `[0, 1)` (53 random bits).
pub fn uniform<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Standard normal (Box–Muller, one value per call).
pub fn gaussian<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1 = 1.0 - uniform(rng); // (0, 1]
    let u2 = uniform(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Rotation uniform on SO(3).
pub fn random_rotation<R: Rng + ?Sized>(rng: &mut R) -> DMat3 {
    loop {
        let q = DQuat::from_xyzw(gaussian(rng), gaussian(rng), gaussian(rng), gaussian(rng));
        let n = q.length();
        if n > 1e-6 {
            return DMat3::from_quat(q / n);
        }
    }
}

fn gaussian3<R: Rng + ?Sized>(rng: &mut R) -> DVec3 {
    DVec3::new(gaussian(rng), gaussian(rng), gaussian(rng))
}

fn uniform_box<R: Rng + ?Sized>(rng: &mut R) -> DVec3 {
    DVec3::new(uniform(rng), uniform(rng), uniform(rng)) - 0.5
}

/// Generates one problem (see the module doc for the model).
pub fn generate<R: Rng + ?Sized>(rng: &mut R, spec: &SyntheticSpec) -> SyntheticPairs {
    let rotation = random_rotation(rng);
    let dir = loop {
        let d = gaussian3(rng);
        if d.length() > 1e-9 {
            break d.normalize();
        }
    };
    let translation = dir * spec.max_translation * uniform(rng).cbrt();
    let (lo, hi) = (spec.min_size.ln(), spec.max_size.ln());
    let size = if spec.min_aspect > 0.0 {
        let longest = (lo + (hi - lo) * uniform(rng)).exp();
        let a = spec.min_aspect.min(1.0);
        let mut s = DVec3::splat(longest);
        let axis = below(rng, 3, Word::U32);
        for d in 0..3 {
            if d != axis {
                s[d] = longest * (a + (1.0 - a) * uniform(rng));
            }
        }
        s
    } else {
        DVec3::new(
            (lo + (hi - lo) * uniform(rng)).exp(),
            (lo + (hi - lo) * uniform(rng)).exp(),
            (lo + (hi - lo) * uniform(rng)).exp(),
        )
    };
    let gamma = size.max_element();
    let truth = Pose9D::new(rotation, translation, size);

    // Points uniform on the box surface: pick a face pair by area, then a side.
    let areas = [size.y * size.z, size.x * size.z, size.x * size.y];
    let total: f64 = areas.iter().sum();
    let npts = spec.points.max(2);
    let mut obj = Vec::with_capacity(npts);
    let mut obs = Vec::with_capacity(npts);
    for _ in 0..npts {
        let u = uniform(rng) * total;
        let axis = if u < areas[0] {
            0
        } else if u < areas[0] + areas[1] {
            1
        } else {
            2
        };
        let mut p = uniform_box(rng) * size;
        p[axis] = if uniform(rng) < 0.5 { -0.5 } else { 0.5 } * size[axis];
        obj.push(p);
        obs.push(rotation * p + translation + gaussian3(rng) * (spec.noise * gamma));
    }

    let t = spec.pairs;
    let mut out = SyntheticPairs {
        points_1: Vec::with_capacity(t),
        points_2: Vec::with_capacity(t),
        nocs_1: Vec::with_capacity(t),
        nocs_2: Vec::with_capacity(t),
        sizes: vec![size.to_array(); t],
        outlier: vec![false; t],
        truth,
    };
    for [a, b] in ordered_pairs(rng, npts, t, Word::U32) {
        out.points_1.push(obs[a].to_array());
        out.points_2.push(obs[b].to_array());
        out.nocs_1.push((obj[a] / gamma).to_array());
        out.nocs_2.push((obj[b] / gamma).to_array());
    }
    // Exactly round(ratio · T) outlier pairs: partial Fisher–Yates over pair indices.
    let n_out = ((spec.outlier_ratio.clamp(0.0, 1.0) * t as f64).round() as usize).min(t);
    let mut idx: Vec<usize> = (0..t).collect();
    for i in 0..n_out {
        let j = i + below(rng, t - i, Word::U32);
        idx.swap(i, j);
        let k = idx[i];
        out.outlier[k] = true;
        out.nocs_1[k] = uniform_box(rng).to_array();
        out.nocs_2[k] = uniform_box(rng).to_array();
    }
    out
}

/// Errors of one seeded accuracy trial ([`accuracy_trial`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialErrors {
    /// Geodesic rotation error, degrees.
    pub rotation_deg: f64,
    /// Translation error as a fraction of the longest true box side.
    pub translation_frac: f64,
    /// The solver flagged the result weak (or failed: then both errors are infinite).
    pub weak: bool,
}

impl TrialErrors {
    /// The accuracy criterion of the geometry property tests: rotation < 2°, translation < 2%
    /// of the size.
    pub fn ok(&self) -> bool {
        self.rotation_deg < 2.0 && self.translation_frac < 0.02
    }
}

/// One accuracy trial: generates a problem from `seeded(seed)` and solves it with the same
/// generator continuing (CONVENTIONS §9: one generator per estimate).
pub fn accuracy_trial(
    seed: u64,
    spec: &SyntheticSpec,
    config: &super::RansacConfig,
) -> TrialErrors {
    let mut rng = crate::rng::seeded(seed);
    let s = generate(&mut rng, spec);
    match super::solve_pairs(&s.input(), config, &mut rng) {
        Ok(sol) => TrialErrors {
            rotation_deg: sol.camera_from_object.rotation_error(&s.truth).to_degrees(),
            translation_frac: sol.camera_from_object.translation_error(&s.truth)
                / s.truth.size.max_element(),
            weak: sol.weak,
        },
        Err(_) => TrialErrors {
            rotation_deg: f64::INFINITY,
            translation_frac: f64::INFINITY,
            weak: true,
        },
    }
}

/// Median / p99 / failures over a setting's trials (for the accuracy table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccuracySummary {
    /// Outlier ratio of the setting.
    pub outlier_ratio: f64,
    /// Number of trials.
    pub trials: usize,
    /// Median rotation error, degrees.
    pub rot_median_deg: f64,
    /// 99th-percentile rotation error, degrees.
    pub rot_p99_deg: f64,
    /// Median translation error / longest side.
    pub trans_median_frac: f64,
    /// 99th-percentile translation error / longest side.
    pub trans_p99_frac: f64,
    /// Trials failing [`TrialErrors::ok`].
    pub failures: usize,
    /// Trials flagged weak.
    pub weak: usize,
}

/// Runs `trials` seeded trials (seeds `seed0..seed0 + trials`) and summarizes them
/// (percentiles: sorted element `⌈q·n⌉ − 1`).
pub fn accuracy_summary(
    seed0: u64,
    trials: usize,
    spec: &SyntheticSpec,
    config: &super::RansacConfig,
) -> AccuracySummary {
    let errs: Vec<TrialErrors> = (0..trials as u64)
        .map(|i| accuracy_trial(seed0 + i, spec, config))
        .collect();
    let pct = |mut v: Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len().max(1)) - 1;
        v.get(i).copied().unwrap_or(f64::NAN)
    };
    let rot: Vec<f64> = errs.iter().map(|e| e.rotation_deg).collect();
    let tr: Vec<f64> = errs.iter().map(|e| e.translation_frac).collect();
    AccuracySummary {
        outlier_ratio: spec.outlier_ratio,
        trials,
        rot_median_deg: pct(rot.clone(), 0.5),
        rot_p99_deg: pct(rot, 0.99),
        trans_median_frac: pct(tr.clone(), 0.5),
        trans_p99_frac: pct(tr, 0.99),
        failures: errs.iter().filter(|e| !e.ok()).count(),
        weak: errs.iter().filter(|e| e.weak).count(),
    }
}
