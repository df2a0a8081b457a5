//! What the estimator returns per object: the pose, its support and timings, and (for
//! conformance) every draw and intermediate result.

use serde::{Deserialize, Serialize};

use crate::Result;
use crate::geometry::{ConfidenceSignals, HopReport, Pose9D, PoseHypothesis, PoseSolution};

/// Wall-clock seconds per stage for one object (objects of one call run in parallel, so their
/// times overlap).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    pub preprocess_s: f64,
    /// Network up to pair features and box sizes (this object).
    pub encode_s: f64,
    /// GM-ODE over this object's pairs.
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
    /// Too little support (see [`crate::geometry::RansacConfig::weak_ratio`]).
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
    /// Up to `config.hypotheses` distinct poses, best first, with weights summing to 1; the
    /// first is `camera_from_object` ([`crate::geometry::hypotheses`]).
    pub hypotheses: Vec<PoseHypothesis>,
    pub timings: StageTimings,
    /// The evidence the confidence is computed from ([`crate::geometry::confidence`]).
    #[serde(default)]
    pub signals: ConfidenceSignals,
    /// Calibrated probability that the pose is within 10° and 5 cm; `None` when the weights
    /// carry no confidence model ([`crate::geometry::confidence::META_CONFIDENCE`]).
    #[serde(default)]
    pub confidence: Option<f64>,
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

/// One object of the `unipose9d estimate` JSON (`objects[k]`, `docs/CLI.md`): written by the CLI
/// and returned by the Python binding's `Estimate.to_dict()`, so the two cannot drift apart.
/// `mask` names the mask (a path, `path#id`, `<buffer>`); the pose fields are absent when the
/// object failed, `error` when it did not.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObjectRecord {
    pub index: usize,
    pub mask: String,
    pub ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera_from_object: Option<Pose9D>,
    /// `camera_from_object` as a row-major 4×4 (size not applied).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub matrix4: Option<[[f64; 4]; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quaternion_wxyz: Option<[f64; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimate: Option<Estimate>,
}

impl ObjectRecord {
    /// The record of object `index` (mask named `mask`) from its result.
    pub fn new(index: usize, mask: &str, result: &Result<Estimate>) -> Self {
        match result {
            Ok(e) => {
                let p = e.camera_from_object;
                ObjectRecord {
                    index,
                    mask: mask.to_string(),
                    ok: true,
                    error: None,
                    camera_from_object: Some(p),
                    matrix4: Some(p.matrix4_rows()),
                    quaternion_wxyz: Some(p.quaternion_wxyz()),
                    estimate: Some(e.clone()),
                }
            }
            Err(e) => ObjectRecord {
                index,
                mask: mask.to_string(),
                ok: false,
                error: Some(e.to_string()),
                camera_from_object: None,
                matrix4: None,
                quaternion_wxyz: None,
                estimate: None,
            },
        }
    }
}
