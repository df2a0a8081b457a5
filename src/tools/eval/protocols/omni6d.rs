//! Omni6DPose protocol (`Omni6DPose/Omni6DPoseAPI` `cutoop.eval_utils.DetectMatch.metrics`; paper
//! Table "Omni6DPose").
//!
//! Ground-truth detection: every ground-truth object is paired with the prediction made for its
//! mask (same instance id). The prediction's rotation is first calibrated to the symmetric
//! equivalent closest to the ground truth (`calibrate_rotation`), then per object: the IoU, the
//! rotation error (degrees) and the translation error (cm). A ground truth without a usable
//! prediction counts as a failure (IoU 0, 180°, infinite shift). Per class, then averaged over
//! classes:
//! - AUC@IoU25/50/75: the mean over interval midpoints of `P(IoU > t)` for `t` on
//!   `arange(0.25, 1, 0.075)`, `arange(0.5, 1, 0.005)`, `arange(0.75, 1, 0.0025)`;
//! - VUS@n°m cm: the mean over the midpoint grid of `arange(0, n, n/100) × arange(0, m, m/100)` of
//!   `P(deg < x and cm < y)` (the official ranges: 5° step 0.05, 10° step 0.1, 2 cm step 0.02,
//!   5 cm step 0.05).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{
    Compat, EvalConfig, InputStats, TableRow, assemble, class_row, class_tables, mean_curve, num,
    pct, rows_with_mean,
};
use crate::geometry::Pose9D;
use crate::tools::eval::ap::{auc_midpoint, fraction, mean, vus_midpoint};
use crate::tools::eval::iou::{IouMode, iou};
use crate::tools::eval::plot::{PlotSpec, Series};
use crate::tools::eval::record::{GtRecord, PredictionRecord};
use crate::tools::eval::rotation::{Symmetry, rotation_error_deg, translation_error_m};

class_row! {
    /// The paper's Omni6DPose columns, as fractions, plus mean errors.
    pub struct Omni6dRow {
        metrics: {
            auc_iou25,
            auc_iou50,
            auc_iou75,
            vus_5deg_2cm,
            vus_5deg_5cm,
            vus_10deg_2cm,
            vus_10deg_5cm,
            iou_mean,
            deg_mean,
            cm_mean,
        },
        counts: {
            n_gt,
            n_missing,
        },
    }
}

impl TableRow for Omni6dRow {
    const COLUMNS: &'static [&'static str] = &[
        "AUC IoU25",
        "AUC IoU50",
        "AUC IoU75",
        "VUS 5°2 cm",
        "VUS 5°5 cm",
        "VUS 10°2 cm",
        "VUS 10°5 cm",
        "mean IoU",
        "mean °",
        "mean cm",
    ];

    fn cells(&self) -> Vec<String> {
        vec![
            pct(self.auc_iou25),
            pct(self.auc_iou50),
            pct(self.auc_iou75),
            pct(self.vus_5deg_2cm),
            pct(self.vus_5deg_5cm),
            pct(self.vus_10deg_2cm),
            pct(self.vus_10deg_5cm),
            num(self.iou_mean, 3),
            num(self.deg_mean, 2),
            num(self.cm_mean, 2),
        ]
    }
}

/// Per-object errors of one class.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectErrors {
    pub iou: Vec<f64>,
    pub deg: Vec<f64>,
    pub cm: Vec<f64>,
    pub missing: usize,
}

/// Accuracy curves for plotting.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AccCurves {
    pub iou_thresholds: Vec<f64>,
    pub acc_vs_iou: BTreeMap<String, Vec<f64>>,
    pub degrees: Vec<f64>,
    pub acc_vs_degrees: BTreeMap<String, Vec<f64>>,
    pub shifts_cm: Vec<f64>,
    pub acc_vs_cm: BTreeMap<String, Vec<f64>>,
}

impl AccCurves {
    /// Curves of `P(IoU > t)`, `P(deg < t)`, `P(cm < t)` per class and their class mean.
    pub fn from_errors(errs: &BTreeMap<String, ObjectErrors>, max_deg: f64, max_cm: f64) -> Self {
        let mut c = AccCurves {
            iou_thresholds: (0..=100).map(|i| f64::from(i) / 100.0).collect(),
            degrees: (0..=120).map(|i| f64::from(i) * max_deg / 120.0).collect(),
            shifts_cm: (0..=100).map(|i| f64::from(i) * max_cm / 100.0).collect(),
            ..Default::default()
        };
        for (k, e) in errs {
            c.acc_vs_iou.insert(
                k.clone(),
                c.iou_thresholds
                    .iter()
                    .map(|&t| fraction(&e.iou, |x| x > t))
                    .collect(),
            );
            c.acc_vs_degrees.insert(
                k.clone(),
                c.degrees
                    .iter()
                    .map(|&t| fraction(&e.deg, |x| x < t))
                    .collect(),
            );
            c.acc_vs_cm.insert(
                k.clone(),
                c.shifts_cm
                    .iter()
                    .map(|&t| fraction(&e.cm, |x| x < t))
                    .collect(),
            );
        }
        let (a, b, d) = (
            mean_curve(&c.acc_vs_iou),
            mean_curve(&c.acc_vs_degrees),
            mean_curve(&c.acc_vs_cm),
        );
        c.acc_vs_iou.insert("mean".into(), a);
        c.acc_vs_degrees.insert("mean".into(), b);
        c.acc_vs_cm.insert("mean".into(), d);
        c
    }

    fn series(m: &BTreeMap<String, Vec<f64>>, xs: &[f64], with_classes: bool) -> Vec<Series> {
        let mut out: Vec<Series> = Vec::new();
        if with_classes {
            out.extend(
                m.iter()
                    .filter(|(k, _)| k.as_str() != "mean")
                    .map(|(k, v)| Series {
                        name: k.clone(),
                        xs: xs.to_vec(),
                        ys: v.clone(),
                    }),
            );
        }
        if let Some(v) = m.get("mean") {
            out.push(Series {
                name: "mean".into(),
                xs: xs.to_vec(),
                ys: v.clone(),
            });
        }
        out
    }

    /// Accuracy plots (per-class curves only when there are at most 10 classes).
    pub fn plots(&self) -> Vec<PlotSpec> {
        let few = self.acc_vs_iou.len() <= 11;
        let last = |v: &[f64]| v.last().copied().unwrap_or(1.0);
        vec![
            PlotSpec {
                file: "acc_vs_iou.png".into(),
                title: "Fraction with IoU above threshold".into(),
                x_label: "IoU threshold".into(),
                y_label: "accuracy".into(),
                x_range: (0.0, 1.0),
                y_range: (0.0, 1.0),
                series: Self::series(&self.acc_vs_iou, &self.iou_thresholds, few),
            },
            PlotSpec {
                file: "acc_vs_degrees.png".into(),
                title: "Fraction with rotation error below threshold".into(),
                x_label: "rotation threshold (degrees)".into(),
                y_label: "accuracy".into(),
                x_range: (0.0, last(&self.degrees)),
                y_range: (0.0, 1.0),
                series: Self::series(&self.acc_vs_degrees, &self.degrees, few),
            },
            PlotSpec {
                file: "acc_vs_cm.png".into(),
                title: "Fraction with translation error below threshold".into(),
                x_label: "translation threshold (cm)".into(),
                y_label: "accuracy".into(),
                x_range: (0.0, last(&self.shifts_cm)),
                y_range: (0.0, 1.0),
                series: Self::series(&self.acc_vs_cm, &self.shifts_cm, few),
            },
        ]
    }
}

/// Report of the Omni6DPose protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Omni6dReport {
    pub dataset: String,
    pub method: String,
    pub iou_mode: IouMode,
    pub per_class: BTreeMap<String, Omni6dRow>,
    pub mean: Omni6dRow,
    pub curves: AccCurves,
    pub input: InputStats,
}

/// Per-object IoU, degrees and cm for every ground truth (GT-detection pairing, calibrated
/// rotations), grouped by class. Shared with the cross-domain protocol.
pub fn object_errors(
    cfg: &EvalConfig,
    gts: &[GtRecord],
    preds: &[PredictionRecord],
    with_iou: bool,
) -> (BTreeMap<String, ObjectErrors>, InputStats) {
    let (frames, input) = assemble(gts, preds);
    let mut out: BTreeMap<String, ObjectErrors> = BTreeMap::new();
    for f in &frames {
        for (g, p) in f.gts.iter().zip(f.pair_by_instance()) {
            let e = out.entry(g.class().to_string()).or_default();
            let Some(pb) = p.and_then(|p| p.oriented_box()) else {
                e.iou.push(0.0);
                e.deg.push(180.0);
                e.cm.push(f64::INFINITY);
                e.missing += 1;
                continue;
            };
            let sc = score_object(cfg, g, &pb, with_iou);
            e.iou.push(sc.iou);
            e.deg.push(sc.rotation_deg);
            e.cm.push(sc.translation_cm);
        }
    }
    (out, input)
}

/// The errors of one prediction against its ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectScore {
    /// Oriented-box IoU after symmetry calibration (NaN when not computed).
    pub iou: f64,
    /// Symmetry-aware rotation error, degrees.
    pub rotation_deg: f64,
    /// Box-centre distance, cm.
    pub translation_cm: f64,
}

/// Scores one predicted box against a ground truth: the rotation error under the ground truth's
/// symmetry, the centre distance, and (if `with_iou`) the IoU of the prediction rotated to the
/// closest symmetry-equivalent of the ground truth.
pub fn score_object(cfg: &EvalConfig, g: &GtRecord, pb: &Pose9D, with_iou: bool) -> ObjectScore {
    let gb = g.oriented_box();
    let (deg, r_eq) = match cfg.compat {
        Compat::Ours => g.symmetry.closest(&pb.rotation, &gb.rotation),
        // cutoop `calibrate_rotation`: continuous symmetries in 2π/100 = 3.6° steps, then the
        // plain angle to the calibrated prediction.
        Compat::Official => closest_sampled(&g.symmetry, &pb.rotation, &gb.rotation, 100),
    };
    // Calibrated prediction: R_p · S⁻¹ with R_g·S = r_eq the closest equivalent.
    let s = gb.rotation.transpose() * r_eq;
    let calibrated = pb.with_rotation(pb.rotation * s.transpose());
    ObjectScore {
        iou: if with_iou {
            iou(&calibrated, &gb, cfg.iou_mode)
        } else {
            f64::NAN
        },
        rotation_deg: deg,
        translation_cm: 100.0 * translation_error_m(pb.translation, gb.translation),
    }
}

/// The symmetry-equivalent ground-truth rotation closest to `r_pred` among
/// [`Symmetry::sampled_equivalents`] (`steps` per continuous axis; the first of equal angles
/// wins, as `np.argmin`), and its angle in degrees. A full symmetry gives 0 and `r_pred`.
pub fn closest_sampled(
    sym: &Symmetry,
    r_pred: &glam::DMat3,
    r_gt: &glam::DMat3,
    steps: usize,
) -> (f64, glam::DMat3) {
    if sym.is_full() {
        return (0.0, *r_pred);
    }
    let mut best = (f64::INFINITY, *r_gt);
    for c in sym.sampled_equivalents(r_gt, steps) {
        let e = rotation_error_deg(r_pred, &c);
        if e < best.0 {
            best = (e, c);
        }
    }
    best
}

fn row(e: &ObjectErrors) -> Omni6dRow {
    // A missing prediction is the only one with an infinite shift.
    let predicted = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .zip(&e.cm)
            .filter(|(_, c)| c.is_finite())
            .map(|(x, _)| *x)
            .collect()
    };
    let pose = |xr: (f64, f64, f64), yr: (f64, f64, f64)| {
        let n = e.deg.len().max(1) as f64;
        vus_midpoint(xr, yr, |tx, ty| {
            e.deg
                .iter()
                .zip(&e.cm)
                .filter(|(d, c)| **d < tx && **c < ty)
                .count() as f64
                / n
        })
    };
    let iou_auc = |r| auc_midpoint(r, |t| fraction(&e.iou, |x| x > t));
    Omni6dRow {
        auc_iou25: iou_auc((0.25, 1.0, 0.075)),
        auc_iou50: iou_auc((0.5, 1.0, 0.005)),
        auc_iou75: iou_auc((0.75, 1.0, 0.0025)),
        vus_5deg_2cm: pose((0.0, 5.0, 0.05), (0.0, 2.0, 0.02)),
        vus_5deg_5cm: pose((0.0, 5.0, 0.05), (0.0, 5.0, 0.05)),
        vus_10deg_2cm: pose((0.0, 10.0, 0.1), (0.0, 2.0, 0.02)),
        vus_10deg_5cm: pose((0.0, 10.0, 0.1), (0.0, 5.0, 0.05)),
        // Means over the objects with a prediction (missing ones: `n_missing`); AUC and VUS above
        // count a missing prediction as a failure.
        iou_mean: mean(predicted(&e.iou)),
        deg_mean: mean(predicted(&e.deg)),
        cm_mean: mean(predicted(&e.cm)),
        n_gt: e.iou.len(),
        n_missing: e.missing,
    }
}

/// Scores the Omni6DPose protocol.
pub fn evaluate(cfg: &EvalConfig, gts: &[GtRecord], preds: &[PredictionRecord]) -> Omni6dReport {
    let (errs, input) = object_errors(cfg, gts, preds, true);
    let (per_class, mean_row) = rows_with_mean(&errs, row);
    Omni6dReport {
        dataset: cfg.dataset.clone(),
        method: cfg.method.clone(),
        iou_mode: cfg.iou_mode,
        curves: AccCurves::from_errors(&errs, 60.0, 15.0),
        per_class,
        mean: mean_row,
        input,
    }
}

impl Omni6dReport {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Omni6DPose protocol{} (IoU: {:?})\n\nAUC / VUS (%) averaged over {} classes.\n\n",
            super::dataset_suffix(&self.dataset),
            self.iou_mode,
            self.per_class.len()
        );
        s.push_str(&class_tables(
            &self.method,
            &self.mean,
            &self.per_class,
            |k, r| format!("{k} ({} GT, {} missing)", r.n_gt, r.n_missing),
        ));
        s.push_str(&super::stats_markdown(&self.input));
        s
    }

    pub fn plots(&self) -> Vec<PlotSpec> {
        self.curves.plots()
    }
}
