//! NOCS REAL275 / HouseCat6D protocol (NOCS `compute_degree_cm_mAP`, as run by the SPD/NOCS
//! evaluation scripts; paper Tables "REAL275" and "HouseCat6D").
//!
//! Per class, over all frames: IoU AP on the grid 0:1 step 0.01 (greedy matching by IoU in score
//! order), pose AP on 0–60° × 0–10 cm (greedy matching by degrees + cm) among the pairs matched at
//! IoU 0.1 (`use_matches_for_pose=True`, so the pose AP's ground-truth count is the number of
//! objects detected at IoU 0.1). Bottle, bowl and can (and a mug whose handle is not visible) use
//! the y-axis rotation error and the best IoU over 20 rotations of the prediction about its y
//! axis. mAP = mean over the classes that have ground truth.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{
    EvalConfig, Frame, InputStats, TableRow, assemble, class_row, class_tables, mean_curve, pct,
    rows_with_mean,
};
use crate::geometry::Pose9D;
use crate::tools::eval::ap::{ApAccumulator, ApGrid, ClassAp, FrameClass};
use crate::tools::eval::iou::{IouMode, iou, iou_max_over_y_rotations};
use crate::tools::eval::plot::{PlotSpec, Series};
use crate::tools::eval::record::{GtRecord, PredictionRecord};
use crate::tools::eval::rotation::{rotation_error_deg, translation_error_m, y_axis_error_deg};

class_row! {
    /// The paper's NOCS columns for one class (or the mean), as fractions.
    pub struct NocsRow {
        metrics: {
            iou25,
            iou50,
            iou75,
            deg5_cm2,
            deg5_cm5,
            deg10_cm2,
            deg10_cm5,
            deg10_cm10,
        },
        counts: {
            n_gt,
            n_pred,
        },
    }
}

impl TableRow for NocsRow {
    const COLUMNS: &'static [&'static str] = &[
        "IoU25", "IoU50", "IoU75", "5°2 cm", "5°5 cm", "10°2 cm", "10°5 cm",
    ];

    fn cells(&self) -> Vec<String> {
        vec![
            pct(self.iou25),
            pct(self.iou50),
            pct(self.iou75),
            pct(self.deg5_cm2),
            pct(self.deg5_cm5),
            pct(self.deg10_cm2),
            pct(self.deg10_cm5),
        ]
    }
}

/// AP curves for plotting (per class and `mean`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ApCurves {
    pub iou_thresholds: Vec<f64>,
    pub ap_vs_iou: BTreeMap<String, Vec<f64>>,
    /// Degree thresholds (without the 360 sentinel); AP at the "any translation" column.
    pub degrees: Vec<f64>,
    pub ap_vs_degrees: BTreeMap<String, Vec<f64>>,
    /// cm thresholds (without the 100 sentinel); AP at the "any rotation" row.
    pub shifts_cm: Vec<f64>,
    pub ap_vs_shift: BTreeMap<String, Vec<f64>>,
}

impl ApCurves {
    /// Curves from per-class AP tables on `grid` (sentinels dropped); adds `mean`.
    pub fn from_tables(grid: &ApGrid, tables: &BTreeMap<String, ClassAp>) -> Self {
        let nd = grid.degrees.len();
        let ns = grid.shifts_cm.len();
        let mut c = ApCurves {
            iou_thresholds: grid.iou.clone(),
            degrees: grid.degrees[..nd.saturating_sub(1)].to_vec(),
            shifts_cm: grid.shifts_cm[..ns.saturating_sub(1)].to_vec(),
            ..Default::default()
        };
        for (k, t) in tables {
            c.ap_vs_iou.insert(k.clone(), t.iou_ap.clone());
            let dv = (0..nd.saturating_sub(1))
                .map(|d| t.pose_ap[d][ns - 1])
                .collect();
            c.ap_vs_degrees.insert(k.clone(), dv);
            let sv = (0..ns.saturating_sub(1))
                .map(|s| t.pose_ap[nd - 1][s])
                .collect();
            c.ap_vs_shift.insert(k.clone(), sv);
        }
        let (a, b, d) = (
            mean_curve(&c.ap_vs_iou),
            mean_curve(&c.ap_vs_degrees),
            mean_curve(&c.ap_vs_shift),
        );
        c.ap_vs_iou.insert("mean".into(), a);
        c.ap_vs_degrees.insert("mean".into(), b);
        c.ap_vs_shift.insert("mean".into(), d);
        c
    }

    fn series(m: &BTreeMap<String, Vec<f64>>, xs: &[f64]) -> Vec<Series> {
        let mut out: Vec<Series> = m
            .iter()
            .filter(|(k, _)| k.as_str() != "mean")
            .map(|(k, v)| Series {
                name: k.clone(),
                xs: xs.to_vec(),
                ys: v.clone(),
            })
            .collect();
        if let Some(v) = m.get("mean") {
            out.push(Series {
                name: "mean".into(),
                xs: xs.to_vec(),
                ys: v.clone(),
            });
        }
        out
    }

    /// The three standard plots: AP vs IoU, vs degrees, vs cm.
    pub fn plots(&self, prefix: &str) -> Vec<PlotSpec> {
        let last = |v: &[f64]| v.last().copied().unwrap_or(1.0);
        vec![
            PlotSpec {
                file: format!("{prefix}ap_vs_iou.png"),
                title: "3D IoU AP".into(),
                x_label: "IoU threshold".into(),
                y_label: "AP".into(),
                x_range: (0.0, 1.0),
                y_range: (0.0, 1.0),
                series: Self::series(&self.ap_vs_iou, &self.iou_thresholds),
            },
            PlotSpec {
                file: format!("{prefix}ap_vs_degrees.png"),
                title: "Rotation AP (any translation)".into(),
                x_label: "rotation threshold (degrees)".into(),
                y_label: "AP".into(),
                x_range: (0.0, last(&self.degrees)),
                y_range: (0.0, 1.0),
                series: Self::series(&self.ap_vs_degrees, &self.degrees),
            },
            PlotSpec {
                file: format!("{prefix}ap_vs_cm.png"),
                title: "Translation AP (any rotation)".into(),
                x_label: "translation threshold (cm)".into(),
                y_label: "AP".into(),
                x_range: (0.0, last(&self.shifts_cm)),
                y_range: (0.0, 1.0),
                series: Self::series(&self.ap_vs_shift, &self.shifts_cm),
            },
        ]
    }
}

/// Report of the NOCS protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NocsReport {
    pub dataset: String,
    pub method: String,
    pub iou_mode: IouMode,
    pub grid: ApGrid,
    pub per_class: BTreeMap<String, NocsRow>,
    pub mean: NocsRow,
    pub curves: ApCurves,
    pub input: InputStats,
}

/// Builds the per-frame, per-class matrices and accumulates them.
pub(crate) fn accumulate(
    cfg: &EvalConfig,
    frames: &[Frame<'_>],
    grid: ApGrid,
    pair: impl Fn(&str, &PredictionRecord, &Pose9D, &GtRecord) -> (f64, (f64, f64)),
) -> ApAccumulator {
    let mut acc = ApAccumulator::new(grid).with_ties(cfg.compat.ties());
    for f in frames {
        let mut classes: Vec<String> = f.gts.iter().map(|g| g.class().to_string()).collect();
        classes.extend(f.preds.iter().map(|p| f.pred_class(p, &cfg.class_map)));
        classes.sort();
        classes.dedup();
        for c in classes {
            let gts: Vec<&GtRecord> = f.gts.iter().copied().filter(|g| g.class() == c).collect();
            let preds: Vec<(&PredictionRecord, Pose9D)> = f
                .preds
                .iter()
                .filter(|p| f.pred_class(p, &cfg.class_map) == c)
                .filter_map(|p| p.oriented_box().map(|b| (*p, b)))
                .collect();
            let mut fc = FrameClass {
                n_gt: gts.len(),
                ..FrameClass::default()
            };
            for (p, b) in &preds {
                fc.scores.push(p.score_or_one());
                let (mut iou_row, mut pose_row) = (Vec::new(), Vec::new());
                for g in &gts {
                    let (v, e) = pair(&c, p, b, g);
                    iou_row.push(v);
                    pose_row.push(e);
                }
                fc.iou.push(iou_row);
                fc.pose.push(pose_row);
            }
            acc.add(&c, fc);
        }
    }
    acc
}

/// The per-class AP tables of an accumulator, restricted to the classes that have ground truth
/// (mAP averages over those).
pub(crate) fn gt_class_tables(acc: ApAccumulator, gts: &[GtRecord]) -> BTreeMap<String, ClassAp> {
    let classes = gt_classes(gts);
    acc.finish()
        .into_iter()
        .filter(|(k, _)| classes.contains(k))
        .collect()
}

/// Classes that have ground truth.
pub(crate) fn gt_classes(gts: &[GtRecord]) -> Vec<String> {
    let mut v: Vec<String> = gts.iter().map(|g| g.class().to_string()).collect();
    v.sort();
    v.dedup();
    v
}

fn row(grid: &ApGrid, t: &ClassAp) -> NocsRow {
    let iou_at = |v: f64| grid.iou_index(v).map_or(f64::NAN, |i| t.iou_ap[i]);
    let pose_at = |d: f64, s: f64| match (grid.degree_index(d), grid.shift_index(s)) {
        (Some(i), Some(j)) => t.pose_ap[i][j],
        _ => f64::NAN,
    };
    NocsRow {
        iou25: iou_at(0.25),
        iou50: iou_at(0.5),
        iou75: iou_at(0.75),
        deg5_cm2: pose_at(5.0, 2.0),
        deg5_cm5: pose_at(5.0, 5.0),
        deg10_cm2: pose_at(10.0, 2.0),
        deg10_cm5: pose_at(10.0, 5.0),
        deg10_cm10: pose_at(10.0, 10.0),
        n_gt: t.n_gt,
        n_pred: t.n_pred,
    }
}

/// Scores the NOCS protocol.
pub fn evaluate(cfg: &EvalConfig, gts: &[GtRecord], preds: &[PredictionRecord]) -> NocsReport {
    let (frames, input) = assemble(gts, preds);
    let grid = ApGrid::nocs();
    let is_sym = |class: &str, g: &GtRecord| {
        cfg.y_symmetric_classes.iter().any(|c| c == class)
            || (class == "mug" && g.handle_visible == Some(false))
    };
    let acc = accumulate(cfg, &frames, grid.clone(), |class, _p, pb, g| {
        let gb = g.oriented_box();
        let sym = is_sym(class, g);
        let v = if sym {
            iou_max_over_y_rotations(pb, &gb, cfg.iou_mode, cfg.y_symmetry_steps)
        } else {
            iou(pb, &gb, cfg.iou_mode)
        };
        let deg = if sym {
            y_axis_error_deg(&pb.rotation, &gb.rotation)
        } else {
            rotation_error_deg(&pb.rotation, &gb.rotation)
        };
        (
            v,
            (
                deg,
                100.0 * translation_error_m(pb.translation, gb.translation),
            ),
        )
    });
    let tables = gt_class_tables(acc, gts);
    let (per_class, mean_row) = rows_with_mean(&tables, |t| row(&grid, t));
    NocsReport {
        dataset: cfg.dataset.clone(),
        method: cfg.method.clone(),
        iou_mode: cfg.iou_mode,
        curves: ApCurves::from_tables(&grid, &tables),
        grid,
        per_class,
        mean: mean_row,
        input,
    }
}

impl NocsReport {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# NOCS protocol{} (IoU: {:?})\n\nmAP (%) over {} classes; {} ground-truth objects, {} predictions.\n\n",
            super::dataset_suffix(&self.dataset),
            self.iou_mode,
            self.per_class.len(),
            self.input.gt_objects,
            self.input.predictions
        );
        s.push_str(&class_tables(
            &self.method,
            &self.mean,
            &self.per_class,
            |k, r| format!("{k} ({} GT)", r.n_gt),
        ));
        s.push_str(&super::stats_markdown(&self.input));
        s
    }

    pub fn plots(&self) -> Vec<PlotSpec> {
        self.curves.plots("")
    }
}
