//! Calibration of the per-object `confidence` (records written with weights that carry a
//! confidence model, `docs/EVAL.md` "Confidence"): every ground-truth object whose prediction has
//! a pose is labelled *within* when its symmetry-aware rotation error is under 10° and its centre
//! distance under 5 cm (exactly the accuracy protocol's 10°5 cm), and the confidences are binned
//! into a reliability table (10 bins of width 0.1: mean confidence, observed share within, count)
//! with the expected calibration error ([`crate::geometry::confidence`]). The same labelling
//! feeds the fit (`unipose9d calibrate`, [`labelled`]).

use serde::{Deserialize, Serialize};

use super::omni6d::score_object;
use super::{EvalConfig, assemble, num, pct};
use crate::geometry::ConfidenceSignals;
use crate::geometry::confidence::{ReliabilityBin, expected_calibration_error, reliability};
use crate::tools::eval::plot::{PlotSpec, Series};
use crate::tools::eval::record::{GtRecord, PredictionRecord};

/// Rotation bound of the target, degrees (strict).
pub const TARGET_DEG: f64 = 10.0;
/// Translation bound of the target, cm (strict).
pub const TARGET_CM: f64 = 5.0;

/// One ground truth's prediction, labelled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labelled {
    /// The prediction's confidence, if it has one.
    pub confidence: Option<f64>,
    /// The prediction's signals, if it has them.
    pub signals: Option<ConfidenceSignals>,
    /// Within 10° and 5 cm of the ground truth.
    pub hit: bool,
}

/// Every ground truth paired with a prediction that has a pose, labelled with whether that pose
/// is within 10° and 5 cm (ground-truth order; objects without a usable prediction are left out).
pub fn labelled(cfg: &EvalConfig, gts: &[GtRecord], preds: &[PredictionRecord]) -> Vec<Labelled> {
    let (frames, _) = assemble(gts, preds);
    let mut out = Vec::new();
    for f in &frames {
        for (g, p) in f.gts.iter().zip(f.pair_by_instance()) {
            let Some((p, b)) = p.and_then(|p| p.oriented_box().map(|b| (p, b))) else {
                continue;
            };
            let s = score_object(cfg, g, &b, false);
            out.push(Labelled {
                confidence: p.confidence,
                signals: p.signals,
                hit: s.rotation_deg < TARGET_DEG && s.translation_cm < TARGET_CM,
            });
        }
    }
    out
}

/// The reliability table and ECE of the records' confidences.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceReport {
    /// Objects with a confidence.
    pub n: usize,
    /// Objects with a pose but no confidence (left out).
    pub n_without: usize,
    /// Mean confidence.
    pub mean_confidence: f64,
    /// Share within 10° and 5 cm.
    pub observed: f64,
    /// Expected calibration error (10 bins).
    pub ece: f64,
    /// The reliability table.
    pub bins: Vec<ReliabilityBin>,
}

/// Scores the confidences (module docs); `None` when no record carries one.
pub fn evaluate(
    cfg: &EvalConfig,
    gts: &[GtRecord],
    preds: &[PredictionRecord],
) -> Option<ConfidenceReport> {
    if preds.iter().all(|p| p.confidence.is_none()) {
        return None;
    }
    let pairs = labelled(cfg, gts, preds);
    let (c, h): (Vec<f64>, Vec<bool>) = pairs
        .iter()
        .filter_map(|l| l.confidence.filter(|c| c.is_finite()).map(|c| (c, l.hit)))
        .unzip();
    let n = c.len();
    let mean = |v: f64| if n == 0 { f64::NAN } else { v / n as f64 };
    Some(ConfidenceReport {
        n,
        n_without: pairs.len() - n,
        mean_confidence: mean(c.iter().sum()),
        observed: mean(h.iter().filter(|x| **x).count() as f64),
        ece: expected_calibration_error(&c, &h),
        bins: reliability(&c, &h),
    })
}

impl ConfidenceReport {
    /// The reliability table as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "\n## Confidence calibration\n\nThe predicted probability of being within 10° 5 cm against the observed share, in 10 bins, over {} objects ({} with a pose but no confidence left out). Mean confidence {}, observed {} %, **expected calibration error {}**.\n\n| Confidence | Mean confidence | Observed 10°5cm (%) | Objects |\n|---|---|---|---|\n",
            self.n,
            self.n_without,
            num(self.mean_confidence, 3),
            pct(self.observed),
            num(self.ece, 3),
        );
        for b in &self.bins {
            s.push_str(&format!(
                "| {:.1}–{:.1} | {} | {} | {} |\n",
                b.lo,
                b.hi,
                num(b.mean_confidence, 3),
                pct(b.observed),
                b.n
            ));
        }
        s
    }

    /// The reliability diagram: observed share against mean confidence per non-empty bin, with
    /// the diagonal of perfect calibration.
    pub fn plot(&self) -> PlotSpec {
        let used: Vec<&ReliabilityBin> = self.bins.iter().filter(|b| b.n > 0).collect();
        PlotSpec {
            file: "reliability.png".into(),
            title: format!("reliability of the confidence (ECE {})", num(self.ece, 3)),
            x_label: "predicted confidence (bin mean)".into(),
            y_label: "observed share within 10° 5 cm".into(),
            x_range: (0.0, 1.0),
            y_range: (0.0, 1.0),
            series: vec![
                Series {
                    name: "perfect calibration".into(),
                    xs: vec![0.0, 1.0],
                    ys: vec![0.0, 1.0],
                },
                Series {
                    name: format!("observed ({} objects)", self.n),
                    xs: used.iter().map(|b| b.mean_confidence).collect(),
                    ys: used.iter().map(|b| b.observed).collect(),
                },
            ],
        }
    }
}
