//! Result and ground-truth records (schema in `docs/EVAL.md`).
//!
//! [`PredictionRecord`] is one JSON line of `results.jsonl` — one object in one frame: ids, the 9D
//! box (`camera_from_object` rotation, row-major 3×3; box-centre translation in metres; full
//! extents in metres, CONVENTIONS §1), a score, optional timings, or the error that prevented an
//! estimate. [`GtRecord`] is the evaluator's ground truth for one object (read from a BOP layout
//! or from a GT JSONL file with this schema).
//!
//! `scene_id` is kept as a string; numbers are accepted on input, and ids made only of digits are
//! compared without leading zeros (`"000048"` = `48`).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;

use glam::{DMat3, DVec3};
use serde::{Deserialize, Deserializer, Serialize};

use crate::geometry::{ConfidenceSignals, Symmetry};
use crate::geometry::{Pose9D, mat3_from_rows, mat3_rows};
use crate::{Error, Result};

/// Current `schema_version` of [`PredictionRecord`] and [`GtRecord`]. Version 2 added the
/// optional `hypotheses` of a prediction; version 1 files read unchanged.
pub const SCHEMA_VERSION: u32 = 2;

fn default_schema() -> u32 {
    SCHEMA_VERSION
}

/// Accepts a JSON string or integer and returns a string.
fn id_string<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<String, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Id {
        S(String),
        N(u64),
    }
    Ok(match Id::deserialize(d)? {
        Id::S(s) => s,
        Id::N(n) => n.to_string(),
    })
}

/// Canonical form of a scene id: digit-only ids lose their leading zeros.
pub fn canonical_scene_id(s: &str) -> String {
    if !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) {
        let t = s.trim_start_matches('0');
        if t.is_empty() { "0".into() } else { t.into() }
    } else {
        s.to_string()
    }
}

/// One estimated object (one line of `results.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictionRecord {
    /// [`SCHEMA_VERSION`].
    #[serde(default = "default_schema")]
    pub schema_version: u32,
    /// Dataset name (free text, e.g. `"real275"`, `"pace"`).
    #[serde(default)]
    pub dataset: String,
    /// Scene id (BOP scene folder number, or a name such as `"scene_1"`).
    #[serde(deserialize_with = "id_string")]
    pub scene_id: String,
    /// Image id within the scene.
    pub im_id: u64,
    /// BOP object (model) id, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obj_id: Option<u64>,
    /// Instance id within the frame: the BOP ground-truth index (`scene_gt[im_id][inst_id]`, the
    /// `_{inst_id:06}` of the mask file) or the NOCS mask instance id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inst_id: Option<u64>,
    /// Category name, if the prediction carries one (the engine is category-agnostic; the
    /// evaluator then takes the class of the ground truth the mask belongs to).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_name: Option<String>,
    /// `camera_from_object` rotation, row-major 3×3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<[[f64; 3]; 3]>,
    /// Box-centre translation, metres, camera frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation: Option<[f64; 3]>,
    /// Full box extents along the object axes, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<[f64; 3]>,
    /// Confidence used to rank detections for AP (missing → 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// Wall-clock timings in milliseconds (free keys, e.g. `"total"`, `"network"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timings_ms: Option<BTreeMap<String, f64>>,
    /// Why no estimate was produced; pose fields are then absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Ranked pose hypotheses (best first; the first is the pose above), when the estimator was
    /// asked for more than one (`--hypotheses M`, schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hypotheses: Option<Vec<HypothesisRecord>>,
    /// Calibrated probability that the pose is within 10° and 5 cm (weights with a confidence
    /// model, [`crate::geometry::confidence`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    /// The evidence the confidence is computed from (what `unipose9d calibrate` fits on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signals: Option<ConfidenceSignals>,
}

/// One ranked pose hypothesis of a [`PredictionRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HypothesisRecord {
    /// `camera_from_object` rotation, row-major 3×3.
    pub rotation: [[f64; 3]; 3],
    /// Box-centre translation, metres.
    pub translation: [f64; 3],
    /// Full box extents, metres.
    pub size: [f64; 3],
    /// Weight in the returned set (the weights sum to 1).
    pub weight: f64,
    /// Inlier pairs of the hypothesis.
    #[serde(default)]
    pub inliers: usize,
}

impl HypothesisRecord {
    /// The hypothesis' box, or `None` when a value is not finite.
    pub fn oriented_box(&self) -> Option<Pose9D> {
        let all = self.rotation.iter().flatten();
        if all
            .chain(self.translation.iter())
            .chain(self.size.iter())
            .any(|x| !x.is_finite())
        {
            return None;
        }
        Some(Pose9D::new(
            mat3_from_rows(self.rotation),
            DVec3::from_array(self.translation),
            DVec3::from_array(self.size),
        ))
    }
}

impl PredictionRecord {
    /// A successful estimate.
    pub fn new(
        dataset: &str,
        scene_id: &str,
        im_id: u64,
        rotation: &DMat3,
        translation: DVec3,
        size: DVec3,
    ) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            dataset: dataset.into(),
            scene_id: scene_id.into(),
            im_id,
            obj_id: None,
            inst_id: None,
            class_name: None,
            rotation: Some(mat3_rows(*rotation)),
            translation: Some(translation.to_array()),
            size: Some(size.to_array()),
            score: None,
            timings_ms: None,
            error: None,
            hypotheses: None,
            confidence: None,
            signals: None,
        }
    }

    /// A record for an object that could not be estimated.
    pub fn failed(dataset: &str, scene_id: &str, im_id: u64, error: impl Into<String>) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            dataset: dataset.into(),
            scene_id: scene_id.into(),
            im_id,
            obj_id: None,
            inst_id: None,
            class_name: None,
            rotation: None,
            translation: None,
            size: None,
            score: None,
            timings_ms: None,
            error: Some(error.into()),
            hypotheses: None,
            confidence: None,
            signals: None,
        }
    }

    /// Identity of the object the record is about: (canonical scene id, image id, instance id).
    /// Two records with the same key describe the same object (resume, shard merging).
    pub fn key(&self) -> (String, u64, Option<u64>) {
        (canonical_scene_id(&self.scene_id), self.im_id, self.inst_id)
    }

    /// The predicted box, or `None` for an error record or a record without a full pose.
    pub fn oriented_box(&self) -> Option<Pose9D> {
        if self.error.is_some() {
            return None;
        }
        let (r, t, s) = (self.rotation?, self.translation?, self.size?);
        let all = r.iter().flatten().chain(t.iter()).chain(s.iter());
        if all.into_iter().any(|x| !x.is_finite()) {
            return None;
        }
        Some(Pose9D::new(
            mat3_from_rows(r),
            DVec3::from_array(t),
            DVec3::from_array(s),
        ))
    }

    /// The ranked boxes to score best-of-k on: the record's hypotheses in order, or its one box
    /// when it has none (empty for an error record).
    pub fn hypothesis_boxes(&self) -> Vec<(Pose9D, f64)> {
        let Some(top) = self.oriented_box() else {
            return Vec::new();
        };
        match self.hypotheses.as_deref() {
            Some(h) if !h.is_empty() => h
                .iter()
                .filter_map(|h| h.oriented_box().map(|b| (b, h.weight)))
                .collect(),
            _ => vec![(top, 1.0)],
        }
    }

    /// Score, 1 when missing or not finite.
    pub fn score_or_one(&self) -> f64 {
        self.score.filter(|s| s.is_finite()).unwrap_or(1.0)
    }
}

/// Ground truth of one object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtRecord {
    #[serde(default = "default_schema")]
    pub schema_version: u32,
    #[serde(default)]
    pub dataset: String,
    #[serde(deserialize_with = "id_string")]
    pub scene_id: String,
    pub im_id: u64,
    /// Instance id within the frame (BOP ground-truth index, NOCS instance id).
    pub inst_id: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obj_id: Option<u64>,
    /// Category name (classes of the AP protocols).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_name: Option<String>,
    /// `camera_from_object` rotation, row-major 3×3.
    pub rotation: [[f64; 3]; 3],
    /// Box-centre translation, metres.
    pub translation: [f64; 3],
    /// Full box extents, metres.
    pub size: [f64; 3],
    /// Object symmetry (object frame).
    #[serde(default, skip_serializing_if = "Symmetry::is_none")]
    pub symmetry: Symmetry,
    /// NOCS mug handle visibility (missing → visible).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub handle_visible: Option<bool>,
    /// BOP visible fraction, if known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub visib_fract: Option<f64>,
}

impl GtRecord {
    /// The ground-truth box.
    pub fn oriented_box(&self) -> Pose9D {
        Pose9D::new(
            mat3_from_rows(self.rotation),
            DVec3::from_array(self.translation),
            DVec3::from_array(self.size),
        )
    }

    /// Class name, or `"object"` when the dataset has none.
    pub fn class(&self) -> &str {
        self.class_name.as_deref().unwrap_or("object")
    }
}

/// Reads a JSON-lines file of records; blank lines are skipped; an error names the file and line.
pub fn read_jsonl<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Vec<T>> {
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for (k, line) in BufReader::new(f).lines().enumerate() {
        let line = line.map_err(|e| Error::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let v = serde_json::from_str(&line)
            .map_err(|e| Error::bad_file(path, format!("line {}: {e}", k + 1)))?;
        out.push(v);
    }
    Ok(out)
}

/// Writes records as JSON lines (atomically, [`crate::io::write_atomic`]).
pub fn write_jsonl<T: Serialize>(path: &Path, records: &[T]) -> Result<()> {
    let mut s = String::new();
    for r in records {
        s.push_str(&serde_json::to_string(r).map_err(|e| Error::bad_file(path, e.to_string()))?);
        s.push('\n');
    }
    crate::io::write_atomic(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prediction_round_trip_and_numeric_ids() {
        let r = PredictionRecord::new(
            "synth",
            "3",
            7,
            &DMat3::from_rotation_z(0.5),
            DVec3::new(0.1, 0.2, 0.8),
            DVec3::new(0.1, 0.1, 0.2),
        );
        let s = serde_json::to_string(&r).unwrap();
        let back: PredictionRecord = serde_json::from_str(&s).unwrap();
        assert_eq!(back, r);
        let n: PredictionRecord = serde_json::from_str(
            r#"{"schema_version":1,"scene_id":48,"im_id":2,"error":"too few points"}"#,
        )
        .unwrap();
        assert_eq!(n.scene_id, "48");
        assert_eq!(n.key(), ("48".to_string(), 2, None));
        let f = PredictionRecord::failed("d", "000048", 2, "boom");
        assert!(f.oriented_box().is_none());
        assert_eq!(f.key().0, "48");
        assert!(n.oriented_box().is_none());
        assert_eq!(canonical_scene_id("000048"), "48");
        assert_eq!(canonical_scene_id("scene_1"), "scene_1");
    }
}
