//! Cross-domain protocol for YCB-Video and HOPE (paper Table "YCB-Video and HOPE"): over every
//! ground-truth object (paired with the prediction for its mask), the median symmetry-aware
//! rotation error (degrees; BOP `models_info.json` symmetries), Acc@5° = fraction with rotation
//! error below 5°, and Acc@2 cm = fraction with box-centre error below 2 cm. A ground truth
//! without a usable prediction counts as a failure (180°, infinite distance). Statistics pool all
//! objects of the dataset (not a class mean); per-class rows are given for reference.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::omni6d::{AccCurves, ObjectErrors, object_errors};
use super::{EvalConfig, InputStats, TableRow, class_tables, num, pct};
use crate::tools::eval::ap::{fraction, median};
use crate::tools::eval::plot::PlotSpec;
use crate::tools::eval::record::{GtRecord, PredictionRecord};

/// The paper's cross-domain columns.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct XdomainRow {
    pub median_deg: f64,
    pub acc_5deg: f64,
    pub acc_2cm: f64,
    pub median_cm: f64,
    pub n_gt: usize,
    pub n_missing: usize,
}

impl TableRow for XdomainRow {
    const COLUMNS: &'static [&'static str] =
        &["Med°", "5°", "2 cm", "median cm", "objects", "missing"];

    fn cells(&self) -> Vec<String> {
        vec![
            num(self.median_deg, 2),
            pct(self.acc_5deg),
            pct(self.acc_2cm),
            num(self.median_cm, 2),
            self.n_gt.to_string(),
            self.n_missing.to_string(),
        ]
    }
}

/// Report of the cross-domain protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct XdomainReport {
    pub dataset: String,
    pub method: String,
    pub all: XdomainRow,
    pub per_class: BTreeMap<String, XdomainRow>,
    pub curves: AccCurves,
    pub input: InputStats,
}

fn row(deg: &[f64], cm: &[f64], missing: usize) -> XdomainRow {
    XdomainRow {
        median_deg: median(deg),
        acc_5deg: fraction(deg, |d| d < 5.0),
        acc_2cm: fraction(cm, |c| c < 2.0),
        median_cm: median(cm),
        n_gt: deg.len(),
        n_missing: missing,
    }
}

/// Scores the cross-domain protocol.
pub fn evaluate(cfg: &EvalConfig, gts: &[GtRecord], preds: &[PredictionRecord]) -> XdomainReport {
    let (errs, input) = object_errors(cfg, gts, preds, false);
    let per_class: BTreeMap<String, XdomainRow> = errs
        .iter()
        .map(|(k, e)| (k.clone(), row(&e.deg, &e.cm, e.missing)))
        .collect();
    let deg: Vec<f64> = errs.values().flat_map(|e| e.deg.iter().copied()).collect();
    let cm: Vec<f64> = errs.values().flat_map(|e| e.cm.iter().copied()).collect();
    let missing = errs.values().map(|e| e.missing).sum();
    // Curves pool all objects into one "mean" series.
    let pooled: BTreeMap<String, ObjectErrors> = [(
        "all".to_string(),
        ObjectErrors {
            iou: vec![f64::NAN; deg.len()],
            deg: deg.clone(),
            cm: cm.clone(),
            missing,
        },
    )]
    .into_iter()
    .collect();
    let mut curves = AccCurves::from_errors(&pooled, 60.0, 10.0);
    curves.acc_vs_iou.clear();
    curves.iou_thresholds.clear();
    curves.acc_vs_degrees.remove("all");
    curves.acc_vs_cm.remove("all");
    XdomainReport {
        dataset: cfg.dataset.clone(),
        method: cfg.method.clone(),
        all: row(&deg, &cm, missing),
        per_class,
        curves,
        input,
    }
}

impl XdomainReport {
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Cross-domain protocol{}\n\nMedian rotation error (°), Acc@5° and Acc@2 cm (%) over {} objects.\n\n",
            super::dataset_suffix(&self.dataset),
            self.all.n_gt
        );
        s.push_str(&class_tables(
            &self.method,
            &self.all,
            &self.per_class,
            |k, _| k.to_string(),
        ));
        s.push_str(&super::stats_markdown(&self.input));
        s
    }

    pub fn plots(&self) -> Vec<PlotSpec> {
        self.curves
            .plots()
            .into_iter()
            .filter(|p| p.file != "acc_vs_iou.png")
            .collect()
    }
}
