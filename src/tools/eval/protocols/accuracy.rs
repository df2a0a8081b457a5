//! Per-object accuracy protocol (the acceptance table of our model on synthetic data; also useful
//! on any dataset scored with ground-truth masks): for every ground-truth object, paired with the
//! prediction made for its mask, the symmetry-aware rotation error (BOP `models_info.json`
//! symmetries, exact for continuous axes), the box-centre distance, the oriented-box IoU after
//! symmetry calibration and the size error. Reported per class and pooled over all objects:
//! median rotation error (°), median translation error (cm), IoU25 / IoU50 accuracy (fraction of
//! objects with IoU above the threshold) and 5°2 cm / 10°5 cm accuracy. These are accuracies, not
//! APs: every object has exactly one prediction (from its own mask), so there is nothing to rank.
//! A ground truth without a usable prediction counts as a failure (IoU 0, 180°, infinite distance).
//! When the predictions carry ranked hypotheses, the report adds their best-of-k (oracle) scores
//! and weight calibration ([`super::best_of`]); when they carry a `confidence`, its reliability
//! table, expected calibration error and reliability diagram ([`super::confidence`]).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::omni6d::object_errors;
use super::{EvalConfig, InputStats, TableRow, class_tables, num, pct};
use crate::tools::eval::ap::{fraction, median};
use crate::tools::eval::record::{GtRecord, PredictionRecord};

/// One row of the accuracy table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AccuracyRow {
    /// Median symmetry-aware rotation error, degrees.
    pub median_deg: f64,
    /// Median box-centre distance, cm.
    pub median_cm: f64,
    /// Fraction of objects with IoU > 0.25.
    pub iou25: f64,
    /// Fraction of objects with IoU > 0.50.
    pub iou50: f64,
    /// Fraction with rotation < 5° and translation < 2 cm.
    pub acc_5deg_2cm: f64,
    /// Fraction with rotation < 10° and translation < 5 cm.
    pub acc_10deg_5cm: f64,
    /// Median IoU.
    pub median_iou: f64,
    pub n_gt: usize,
    pub n_missing: usize,
}

impl TableRow for AccuracyRow {
    const COLUMNS: &'static [&'static str] = &[
        "Med°", "Med cm", "IoU25", "IoU50", "5°2cm", "10°5cm", "med IoU", "objects", "missing",
    ];

    fn cells(&self) -> Vec<String> {
        vec![
            num(self.median_deg, 2),
            num(self.median_cm, 2),
            pct(self.iou25),
            pct(self.iou50),
            pct(self.acc_5deg_2cm),
            pct(self.acc_10deg_5cm),
            num(self.median_iou, 3),
            self.n_gt.to_string(),
            self.n_missing.to_string(),
        ]
    }
}

/// Report of the accuracy protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccuracyReport {
    pub dataset: String,
    pub method: String,
    pub all: AccuracyRow,
    pub per_class: BTreeMap<String, AccuracyRow>,
    pub input: InputStats,
    /// Best-of-k and weight calibration, when the predictions carry several hypotheses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hypotheses: Option<super::best_of::BestOfReport>,
    /// Reliability table and ECE of the confidence, when the predictions carry one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<super::confidence::ConfidenceReport>,
}

fn row(iou: &[f64], deg: &[f64], cm: &[f64], missing: usize) -> AccuracyRow {
    let joint = |td: f64, tc: f64| {
        if deg.is_empty() {
            return f64::NAN;
        }
        deg.iter()
            .zip(cm)
            .filter(|(d, c)| **d < td && **c < tc)
            .count() as f64
            / deg.len() as f64
    };
    AccuracyRow {
        median_deg: median(deg),
        median_cm: median(cm),
        iou25: fraction(iou, |x| x > 0.25),
        iou50: fraction(iou, |x| x > 0.5),
        acc_5deg_2cm: joint(5.0, 2.0),
        acc_10deg_5cm: joint(10.0, 5.0),
        median_iou: median(iou),
        n_gt: deg.len(),
        n_missing: missing,
    }
}

/// Scores the accuracy protocol.
pub fn evaluate(cfg: &EvalConfig, gts: &[GtRecord], preds: &[PredictionRecord]) -> AccuracyReport {
    let (errs, input) = object_errors(cfg, gts, preds, true);
    let per_class: BTreeMap<String, AccuracyRow> = errs
        .iter()
        .map(|(k, e)| (k.clone(), row(&e.iou, &e.deg, &e.cm, e.missing)))
        .collect();
    let pool = |f: fn(&super::omni6d::ObjectErrors) -> &Vec<f64>| -> Vec<f64> {
        errs.values().flat_map(|e| f(e).iter().copied()).collect()
    };
    let iou = pool(|e| &e.iou);
    let deg = pool(|e| &e.deg);
    let cm = pool(|e| &e.cm);
    let missing = errs.values().map(|e| e.missing).sum();
    AccuracyReport {
        dataset: cfg.dataset.clone(),
        method: cfg.method.clone(),
        all: row(&iou, &deg, &cm, missing),
        per_class,
        input,
        hypotheses: super::best_of::evaluate(cfg, gts, preds),
        confidence: super::confidence::evaluate(cfg, gts, preds),
    }
}

impl AccuracyReport {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Per-object accuracy{}\n\nMedian rotation error (°, symmetry-aware), median translation error (cm), and the fraction (%) of objects with IoU > 25 % / 50 % and within 5° 2 cm / 10° 5 cm, over {} objects.\n\n",
            super::dataset_suffix(&self.dataset),
            self.all.n_gt
        );
        s.push_str(&class_tables(
            &self.method,
            &self.all,
            &self.per_class,
            |k, _| k.to_string(),
        ));
        if let Some(h) = &self.hypotheses {
            s.push_str(&h.markdown());
        }
        if let Some(c) = &self.confidence {
            s.push_str(&c.markdown());
        }
        s.push_str(&super::stats_markdown(&self.input));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_counts_thresholds_strictly() {
        let iou = [0.9, 0.3, 0.25, 0.0];
        let deg = [1.0, 6.0, 9.9, 180.0];
        let cm = [0.5, 1.0, 4.9, f64::INFINITY];
        let r = row(&iou, &deg, &cm, 1);
        assert_eq!(r.iou25, 0.5);
        assert_eq!(r.iou50, 0.25);
        assert_eq!(r.acc_5deg_2cm, 0.25);
        assert_eq!(r.acc_10deg_5cm, 0.75);
        assert_eq!(r.n_gt, 4);
        assert_eq!(r.n_missing, 1);
        assert!(r.median_deg > 6.0 && r.median_deg < 9.9);
    }
}
