//! Benchmark protocol drivers (paper §4 "Metrics and baselines"; `docs/EVAL.md`).
//!
//! Each driver takes ground-truth records and prediction records, pairs them frame by frame and
//! produces a typed report ([`Report`]) that serialises to JSON, renders as a Markdown table laid
//! out like the paper's, and lists the plots of AP (or accuracy) against threshold.
//!
//! - [`nocs`]: NOCS REAL275 / HouseCat6D — IoU25/50/75 AP and mAP at 5°2 cm, 5°5 cm, 10°2 cm,
//!   10°5 cm (y-axis errors for bottle, bowl, can and handle-less mugs).
//! - [`pace`]: PACE — IoU25/50 AP, AP@0:20°, 0:60°, 0:5 cm, 0:15 cm and the joint sweeps, with
//!   per-object symmetries.
//! - [`omni6d`]: Omni6DPose — AUC@IoU25/50/75 and VUS at 5°2 cm, 5°5 cm, 10°2 cm, 10°5 cm.
//! - [`xdomain`]: YCB-Video / HOPE — median rotation error, Acc@5°, Acc@2 cm.
//! - [`accuracy`]: per-object medians and success rates (IoU25/50, 5°2 cm, 10°5 cm) per class —
//!   the acceptance table of our trained model on synthetic data (`weights/README.md`), with the
//!   [`confidence`] reliability table when the records carry a confidence.

pub mod accuracy;
pub mod best_of;
pub mod confidence;
pub mod nocs;
pub mod omni6d;
pub mod pace;
pub mod xdomain;

use std::collections::{BTreeMap, HashMap};

use serde::{Deserialize, Serialize};

use super::iou::IouMode;
use super::plot::PlotSpec;
use super::record::{GtRecord, PredictionRecord, canonical_scene_id};

/// Which benchmark protocol to score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    Nocs,
    Pace,
    Omni6d,
    Xdomain,
    Accuracy,
}

impl Protocol {
    pub fn name(&self) -> &'static str {
        match self {
            Protocol::Nocs => "nocs",
            Protocol::Pace => "pace",
            Protocol::Omni6d => "omni6d",
            Protocol::Xdomain => "xdomain",
            Protocol::Accuracy => "accuracy",
        }
    }
}

/// Whose conventions to score with (`eval --compat`; `docs/EVAL.md` "Deliberate differences").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compat {
    /// Ours: exact rotation errors under continuous symmetries, exact Omni6DPose calibration,
    /// tied scores in input order.
    #[default]
    Ours,
    /// Each benchmark's own code: Omni6DPose calibrates continuous symmetries in 3.6° steps
    /// (`rot_canonical_sym`, `split=100`) and measures the rotation error after that calibration;
    /// PACE takes continuous symmetries as 10° steps (36 rotations) for the rotation error too;
    /// NOCS and PACE order tied scores and IoUs as `np.argsort(x)[::-1]`.
    Official,
}

impl Compat {
    /// The tie order of the AP protocols.
    pub fn ties(self) -> super::ap::TieOrder {
        match self {
            Compat::Ours => super::ap::TieOrder::InputOrder,
            Compat::Official => super::ap::TieOrder::NumpyReversed,
        }
    }
}

/// Evaluation options (defaults = the protocols' own settings).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvalConfig {
    /// IoU definition. Default exact; the published NOCS numbers use [`IouMode::NocsOfficial`].
    pub iou_mode: IouMode,
    /// NOCS: classes symmetric about y (mug is added when its handle is not visible).
    pub y_symmetric_classes: Vec<String>,
    /// NOCS: rotations about y tried for the IoU of symmetric classes (official: 20).
    pub y_symmetry_steps: usize,
    /// Samples per continuous symmetry axis for IoU (rotation errors are exact).
    pub continuous_iou_steps: usize,
    /// Row label of the method in the Markdown tables.
    pub method: String,
    /// Dataset name shown in reports.
    pub dataset: String,
    /// Our conventions or each benchmark's own code's.
    pub compat: Compat,
    /// `--classes` (obj_id → class): a prediction whose `obj_id` is mapped is scored under that
    /// class; otherwise under its ground truth's class ([`Frame::pred_class`]).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub class_map: BTreeMap<u64, String>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            iou_mode: IouMode::Exact,
            y_symmetric_classes: vec!["bottle".into(), "bowl".into(), "can".into()],
            y_symmetry_steps: 20,
            continuous_iou_steps: 36,
            method: "Ours".into(),
            dataset: String::new(),
            compat: Compat::Ours,
            class_map: BTreeMap::new(),
        }
    }
}

/// Counts describing how the inputs were paired.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct InputStats {
    pub gt_objects: usize,
    pub gt_frames: usize,
    pub predictions: usize,
    /// Records with an `error` (or an incomplete pose): no estimate.
    pub prediction_errors: usize,
    /// Predictions in frames that have no ground truth (ignored).
    pub predictions_outside_gt: usize,
    /// Later records with the same (scene, image, instance) replaced earlier ones.
    pub duplicate_predictions: usize,
    /// Ground-truth files or objects that could not be used (each names the file).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gt_problems: Vec<String>,
}

/// One frame: its ground truths and its usable predictions (errors removed).
#[derive(Debug, Clone)]
pub struct Frame<'a> {
    pub scene_id: String,
    pub im_id: u64,
    pub gts: Vec<&'a GtRecord>,
    pub preds: Vec<&'a PredictionRecord>,
}

impl Frame<'_> {
    /// The class a prediction is scored under: the `--classes` class of its `obj_id` (`map`),
    /// else the class of the ground truth with its `inst_id`, else of the first with its `obj_id`,
    /// else its own `class_name`, else `"object"`. The ground truth's class wins over the
    /// record's own `class_name` (`batch` writes the dataset's category there, which need not be
    /// the `--classes` name).
    pub fn pred_class(&self, p: &PredictionRecord, map: &BTreeMap<u64, String>) -> String {
        if let Some(c) = p.obj_id.and_then(|o| map.get(&o)) {
            return c.clone();
        }
        if let Some(i) = p.inst_id
            && let Some(g) = self.gts.iter().find(|g| g.inst_id == i)
        {
            return g.class().to_string();
        }
        if let Some(o) = p.obj_id
            && let Some(g) = self.gts.iter().find(|g| g.obj_id == Some(o))
        {
            return g.class().to_string();
        }
        if let Some(c) = &p.class_name {
            return c.clone();
        }
        "object".into()
    }

    /// For each ground truth, the prediction made for it (same `inst_id`; else the same `obj_id`
    /// when that object occurs once in the frame), as for the "GT detection" protocols.
    pub fn pair_by_instance(&self) -> Vec<Option<&PredictionRecord>> {
        self.gts
            .iter()
            .map(|g| {
                let by_inst = self
                    .preds
                    .iter()
                    .rev()
                    .find(|p| p.inst_id == Some(g.inst_id));
                let by_obj = || {
                    let o = g.obj_id?;
                    let unique = self.gts.iter().filter(|h| h.obj_id == Some(o)).count() == 1;
                    if !unique {
                        return None;
                    }
                    self.preds
                        .iter()
                        .rev()
                        .find(|p| p.inst_id.is_none() && p.obj_id == Some(o))
                        .copied()
                };
                by_inst.copied().or_else(by_obj)
            })
            .collect()
    }
}

/// Groups records into frames (in ground-truth order) and counts what could not be used.
pub fn assemble<'a>(
    gts: &'a [GtRecord],
    preds: &'a [PredictionRecord],
) -> (Vec<Frame<'a>>, InputStats) {
    let mut stats = InputStats {
        gt_objects: gts.len(),
        predictions: preds.len(),
        ..InputStats::default()
    };
    let mut index: HashMap<(String, u64), usize> = HashMap::new();
    let mut frames: Vec<Frame<'a>> = Vec::new();
    for g in gts {
        let key = (canonical_scene_id(&g.scene_id), g.im_id);
        let k = *index.entry(key.clone()).or_insert_with(|| {
            frames.push(Frame {
                scene_id: key.0.clone(),
                im_id: key.1,
                gts: Vec::new(),
                preds: Vec::new(),
            });
            frames.len() - 1
        });
        frames[k].gts.push(g);
    }
    stats.gt_frames = frames.len();
    // Last record wins for a repeated (scene, image, instance).
    let mut seen: HashMap<(String, u64, u64), usize> = HashMap::new();
    let mut keep = vec![true; preds.len()];
    for (i, p) in preds.iter().enumerate() {
        if let Some(inst) = p.inst_id {
            let key = (canonical_scene_id(&p.scene_id), p.im_id, inst);
            if let Some(prev) = seen.insert(key, i) {
                keep[prev] = false;
                stats.duplicate_predictions += 1;
            }
        }
    }
    for (i, p) in preds.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        if p.oriented_box().is_none() {
            stats.prediction_errors += 1;
            continue;
        }
        match index.get(&(canonical_scene_id(&p.scene_id), p.im_id)) {
            Some(&k) => frames[k].preds.push(p),
            None => stats.predictions_outside_gt += 1,
        }
    }
    (frames, stats)
}

/// A protocol's report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "protocol", rename_all = "lowercase")]
pub enum Report {
    Nocs(nocs::NocsReport),
    Pace(pace::PaceReport),
    Omni6d(omni6d::Omni6dReport),
    Xdomain(xdomain::XdomainReport),
    Accuracy(accuracy::AccuracyReport),
}

impl Report {
    /// The input counts of the report.
    pub fn input_mut(&mut self) -> &mut InputStats {
        match self {
            Report::Nocs(r) => &mut r.input,
            Report::Pace(r) => &mut r.input,
            Report::Omni6d(r) => &mut r.input,
            Report::Xdomain(r) => &mut r.input,
            Report::Accuracy(r) => &mut r.input,
        }
    }

    /// Markdown tables (paper layout, then per class), followed by the plot legend.
    pub fn markdown(&self) -> String {
        let mut s = match self {
            Report::Nocs(r) => r.markdown(),
            Report::Pace(r) => r.markdown(),
            Report::Omni6d(r) => r.markdown(),
            Report::Xdomain(r) => r.markdown(),
            Report::Accuracy(r) => r.markdown(),
        };
        let plots = self.plots();
        if !plots.is_empty() {
            s.push_str("\n## Plots\n\n");
            for p in &plots {
                s.push_str(&format!(
                    "- `{}`: {} — x: {}, y: {}. {}\n",
                    p.file,
                    p.title,
                    p.x_label,
                    p.y_label,
                    super::plot::legend(p).join(", ")
                ));
            }
        }
        s
    }

    /// The plots of this report, their titles naming the protocol and the dataset.
    pub fn plots(&self) -> Vec<PlotSpec> {
        let (mut plots, protocol, dataset) = match self {
            Report::Nocs(r) => (r.plots(), "NOCS", &r.dataset),
            Report::Pace(r) => (r.plots(), "PACE", &r.dataset),
            Report::Omni6d(r) => (r.plots(), "Omni6DPose", &r.dataset),
            Report::Xdomain(r) => (r.plots(), "Cross-domain", &r.dataset),
            Report::Accuracy(r) => (
                r.confidence.iter().map(|c| c.plot()).collect(),
                "Accuracy",
                &r.dataset,
            ),
        };
        for p in &mut plots {
            p.title = format!("{protocol}{}: {}", dataset_suffix(dataset), p.title);
        }
        plots
    }
}

/// Scores `preds` against `gts` under `protocol`.
pub fn evaluate(
    protocol: Protocol,
    cfg: &EvalConfig,
    gts: &[GtRecord],
    preds: &[PredictionRecord],
) -> Report {
    match protocol {
        Protocol::Nocs => Report::Nocs(nocs::evaluate(cfg, gts, preds)),
        Protocol::Pace => Report::Pace(pace::evaluate(cfg, gts, preds)),
        Protocol::Omni6d => Report::Omni6d(omni6d::evaluate(cfg, gts, preds)),
        Protocol::Xdomain => Report::Xdomain(xdomain::evaluate(cfg, gts, preds)),
        Protocol::Accuracy => Report::Accuracy(accuracy::evaluate(cfg, gts, preds)),
    }
}

/// `" — name"` for a report title (empty when the dataset has no name).
pub(crate) fn dataset_suffix(name: &str) -> String {
    if name.is_empty() {
        String::new()
    } else {
        format!(" — {name}")
    }
}

/// Formats a fraction as a percentage with one decimal (`--` for NaN).
pub(crate) fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.1}", 100.0 * v)
    } else {
        "--".into()
    }
}

/// Formats a plain number with `d` decimals (`--` for NaN, `inf` kept).
pub(crate) fn num(v: f64, d: usize) -> String {
    if v.is_nan() {
        "--".into()
    } else if v.is_infinite() {
        "inf".into()
    } else {
        format!("{v:.d$}")
    }
}

/// A row of a protocol's Markdown tables: the column headers and the formatted cells.
pub(crate) trait TableRow {
    /// Headers of the value columns (the label column comes first and is not listed).
    const COLUMNS: &'static [&'static str];
    /// The cells, one per entry of [`Self::COLUMNS`].
    fn cells(&self) -> Vec<String>;
}

/// A protocol row whose mean row (the benchmark's mAP row) is the mean over the classes of each
/// metric (NaN-skipping, [`super::ap::mean`]) and the sum of each count. Written by
/// [`class_row!`], which declares the row's fields once.
pub(crate) trait ClassMean: Sized {
    /// The mean row of `rows`.
    fn mean_of(rows: &[&Self]) -> Self;
}

/// Declares a protocol row: `metrics` are `f64` fractions or errors averaged over the classes for
/// the mean row, `counts` are `usize` sums ([`ClassMean`]).
macro_rules! class_row {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            metrics: { $($(#[$fmeta:meta])* $metric:ident),* $(,)? },
            counts: { $($(#[$cmeta:meta])* $count:ident),* $(,)? } $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
        pub struct $name {
            $($(#[$fmeta])* pub $metric: f64,)*
            $($(#[$cmeta])* pub $count: usize,)*
        }

        impl $crate::tools::eval::protocols::ClassMean for $name {
            fn mean_of(rows: &[&Self]) -> Self {
                Self {
                    $($metric: $crate::tools::eval::ap::mean(rows.iter().map(|r| r.$metric)),)*
                    $($count: rows.iter().map(|r| r.$count).sum(),)*
                }
            }
        }
    };
}
pub(crate) use class_row;

/// Per-class rows (classes in name order) and their mean row.
pub(crate) fn rows_with_mean<T, R: ClassMean>(
    per_class: &BTreeMap<String, T>,
    row: impl Fn(&T) -> R,
) -> (BTreeMap<String, R>, R) {
    let rows: BTreeMap<String, R> = per_class.iter().map(|(k, t)| (k.clone(), row(t))).collect();
    let mean = R::mean_of(&rows.values().collect::<Vec<_>>());
    (rows, mean)
}

/// The table pair of every protocol report: the method's row under `| Method |`, then
/// `## Per class` with one row per class, labelled by `label(class, row)`.
pub(crate) fn class_tables<R: TableRow>(
    method: &str,
    all: &R,
    per_class: &BTreeMap<String, R>,
    label: impl Fn(&str, &R) -> String,
) -> String {
    let head = |first: &str| {
        let sep = "---|".repeat(R::COLUMNS.len() + 1);
        format!("| {first} | {} |\n|{sep}\n", R::COLUMNS.join(" | "))
    };
    let line = |name: &str, r: &R| format!("| {name} | {} |\n", r.cells().join(" | "));
    let mut s = head("Method");
    s.push_str(&line(method, all));
    s.push_str("\n## Per class\n\n");
    s.push_str(&head("Class"));
    for (k, r) in per_class {
        s.push_str(&line(&label(k, r), r));
    }
    s
}

/// Mean over classes of per-class vectors (NaN-skipping).
pub(crate) fn mean_curve(per_class: &BTreeMap<String, Vec<f64>>) -> Vec<f64> {
    let n = per_class.values().map(Vec::len).max().unwrap_or(0);
    (0..n)
        .map(|i| super::ap::mean(per_class.values().filter_map(|v| v.get(i).copied())))
        .collect()
}

/// Markdown paragraph with the input counts.
pub(crate) fn stats_markdown(s: &InputStats) -> String {
    let mut out = format!(
        "\nInputs: {} ground-truth objects in {} frames; {} prediction records ({} errors, {} outside the ground-truth frames, {} duplicates replaced).\n",
        s.gt_objects,
        s.gt_frames,
        s.predictions,
        s.prediction_errors,
        s.predictions_outside_gt,
        s.duplicate_predictions
    );
    if !s.gt_problems.is_empty() {
        out.push_str(&format!(
            "\nGround-truth problems ({}):\n\n",
            s.gt_problems.len()
        ));
        for p in &s.gt_problems {
            out.push_str(&format!("- {p}\n"));
        }
    }
    out
}
