//! PACE category-level protocol (`qq456cvb/PACE` `eval/category/compute_ap.py`; paper Table
//! "PACE").
//!
//! NOCS-style AP with the PACE grids: degrees `linspace(0,1,61)·60`, cm `linspace(0,1,61)·15`,
//! IoU `linspace(0,1,101)`, pose matching among the IoU-0.1 matches. Symmetries are per object
//! (BOP `models_info.json`): the IoU is the maximum over the ground truth's symmetric poses
//! `R_g·S` (continuous axes sampled), the rotation error the minimum (exact for continuous axes);
//! an object with more than 2000 discrete symmetries is a sphere (error 0, IoU with the
//! prediction's rotation). Reported (mean over classes with ground truth):
//! - IoU25, IoU50: IoU AP at 0.25, 0.50;
//! - AP@0:20° (0:60°): mean AP over 0°, 1°, …, 20° (60°), any translation;
//! - AP@0:5 cm (0:15 cm): mean AP over 0, 0.25, …, 5 cm (15 cm), any rotation;
//! - AP@0:20°,0:5 cm (0:60°,0:15 cm): mean over k = 0…20 (60) of AP at (k°, k/4 cm).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::nocs::{ApCurves, accumulate, gt_class_tables};
use super::{
    Compat, EvalConfig, InputStats, TableRow, assemble, class_row, class_tables, pct,
    rows_with_mean,
};
use crate::tools::eval::ap::{ApGrid, ClassAp, mean};
use crate::tools::eval::iou::{IouMode, iou};
use crate::tools::eval::plot::PlotSpec;
use crate::tools::eval::record::{GtRecord, PredictionRecord};
use crate::tools::eval::rotation::translation_error_m;

class_row! {
    /// The paper's PACE columns, as fractions.
    pub struct PaceRow {
        metrics: {
            iou25,
            iou50,
            ap_0_20deg,
            ap_0_60deg,
            ap_0_5cm,
            ap_0_15cm,
            ap_0_20deg_0_5cm,
            ap_0_60deg_0_15cm,
        },
        counts: {
            n_gt,
            n_pred,
        },
    }
}

impl TableRow for PaceRow {
    const COLUMNS: &'static [&'static str] = &[
        "IoU25",
        "IoU50",
        "0:20°",
        "0:60°",
        "0:5 cm",
        "0:15 cm",
        "0:20°, 0:5 cm",
        "0:60°, 0:15 cm",
    ];

    fn cells(&self) -> Vec<String> {
        vec![
            pct(self.iou25),
            pct(self.iou50),
            pct(self.ap_0_20deg),
            pct(self.ap_0_60deg),
            pct(self.ap_0_5cm),
            pct(self.ap_0_15cm),
            pct(self.ap_0_20deg_0_5cm),
            pct(self.ap_0_60deg_0_15cm),
        ]
    }
}

/// Report of the PACE protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaceReport {
    pub dataset: String,
    pub method: String,
    pub iou_mode: IouMode,
    pub per_class: BTreeMap<String, PaceRow>,
    pub mean: PaceRow,
    pub curves: ApCurves,
    pub input: InputStats,
}

/// The PACE grid with only the cells the report uses (the any-translation column, the
/// any-rotation row and the diagonal).
pub fn pace_grid() -> ApGrid {
    let mut g = ApGrid::pace();
    let nd = g.degrees.len();
    let ns = g.shifts_cm.len();
    let mut cells: Vec<(usize, usize)> = (0..nd).map(|d| (d, ns - 1)).collect();
    cells.extend((0..ns).map(|s| (nd - 1, s)));
    cells.extend((0..nd.min(ns) - 1).map(|k| (k, k)));
    cells.sort_unstable();
    cells.dedup();
    g.pose_cells = Some(cells);
    g
}

fn row(g: &ApGrid, t: &ClassAp) -> PaceRow {
    let nd = g.degrees.len();
    let ns = g.shifts_cm.len();
    let any_t = |d: usize| t.pose_ap[d][ns - 1];
    let any_r = |s: usize| t.pose_ap[nd - 1][s];
    PaceRow {
        iou25: t.iou_ap[25],
        iou50: t.iou_ap[50],
        ap_0_20deg: mean((0..=20).map(any_t)),
        ap_0_60deg: mean((0..=60).map(any_t)),
        ap_0_5cm: mean((0..=20).map(any_r)),
        ap_0_15cm: mean((0..=60).map(any_r)),
        ap_0_20deg_0_5cm: mean((0..=20).map(|k| t.pose_ap[k][k])),
        ap_0_60deg_0_15cm: mean((0..=60).map(|k| t.pose_ap[k][k])),
        n_gt: t.n_gt,
        n_pred: t.n_pred,
    }
}

/// Scores the PACE protocol.
pub fn evaluate(cfg: &EvalConfig, gts: &[GtRecord], preds: &[PredictionRecord]) -> PaceReport {
    let (frames, input) = assemble(gts, preds);
    let grid = pace_grid();
    let acc = accumulate(cfg, &frames, grid.clone(), |_c, _p, pb, g| {
        let gb = g.oriented_box();
        let sym = &g.symmetry;
        let v = if sym.is_full() {
            iou(pb, &gb.with_rotation(pb.rotation), cfg.iou_mode)
        } else if sym.is_none() {
            iou(pb, &gb, cfg.iou_mode)
        } else {
            sym.sampled_equivalents(&gb.rotation, cfg.continuous_iou_steps)
                .iter()
                .map(|r| iou(pb, &gb.with_rotation(*r), cfg.iou_mode))
                .fold(0.0, f64::max)
        };
        let deg = match cfg.compat {
            Compat::Ours => sym.rotation_error_deg(&pb.rotation, &gb.rotation),
            // PACE's models_info lists continuous symmetries as 10° steps (36 rotations).
            Compat::Official => {
                super::omni6d::closest_sampled(sym, &pb.rotation, &gb.rotation, 36).0
            }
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
    PaceReport {
        dataset: cfg.dataset.clone(),
        method: cfg.method.clone(),
        iou_mode: cfg.iou_mode,
        curves: ApCurves::from_tables(&grid, &tables),
        per_class,
        mean: mean_row,
        input,
    }
}

impl PaceReport {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# PACE protocol{} (IoU: {:?})\n\nAP (%) averaged over {} classes.\n\n",
            super::dataset_suffix(&self.dataset),
            self.iou_mode,
            self.per_class.len()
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
