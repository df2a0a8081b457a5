//! Average precision and threshold sweeps (paper §4 "Metrics and baselines").
//!
//! - [`ap_from_matches`]: the NOCS `compute_ap_from_matches_scores` interpolation (VOC style:
//!   predictions sorted by score, precision made monotone from the right, summed over recall
//!   steps; padded with recall 0 → 1 and precision 0).
//! - [`match_by_iou`] / [`match_by_pose`]: the NOCS greedy matchings (`compute_3d_matches`,
//!   `compute_match_from_degree_cm`), quirks included (an IoU exactly equal to the threshold
//!   neither matches nor stops the search).
//! - [`ApAccumulator`]: NOCS `compute_degree_cm_mAP` over a whole dataset: per class, IoU AP on a
//!   threshold grid and pose AP on a (degree × cm) grid, optionally with pose matching restricted
//!   to the pairs matched at one IoU threshold (`use_matches_for_pose`, IoU 0.1 in NOCS and PACE).
//! - [`auc_midpoint`] / [`vus_midpoint`]: the Omni6DPose (`cutoop.eval_utils`) normalised area
//!   (volume) under the accuracy–threshold curve (surface), sampled at interval midpoints.
//! - [`median`], [`fraction`]: cross-domain statistics (median error, Acc@threshold).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// How equal keys (tied scores, tied IoUs) are ordered when sorting in decreasing order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TieOrder {
    /// Ties keep their input order (a stable descending sort). Our default.
    #[default]
    InputOrder,
    /// The official NOCS / PACE codes' `np.argsort(x)[::-1]`: a stable ascending sort reversed,
    /// so ties come in reverse input order. (NumPy's argsort is stable only for ≤ 16 elements
    /// without its SIMD sort; beyond that the official order of ties is machine-dependent.)
    NumpyReversed,
}

/// Indices of `keys` in decreasing order, ties ordered by `ties`.
pub fn order_desc(keys: &[f64], ties: TieOrder) -> Vec<usize> {
    let mut order: Vec<usize> = (0..keys.len()).collect();
    match ties {
        TieOrder::InputOrder => order.sort_by(|&a, &b| keys[b].total_cmp(&keys[a])),
        TieOrder::NumpyReversed => {
            order.sort_by(|&a, &b| keys[a].total_cmp(&keys[b]));
            order.reverse();
        }
    }
    order
}

/// NOCS AP from per-prediction match flags, scores and the number of ground-truth objects.
///
/// Predictions are sorted by decreasing score; ties keep their input order (the NOCS code's order
/// for ties is unspecified). Returns 0 when `n_gt == 0`.
pub fn ap_from_matches(matched: &[bool], scores: &[f64], n_gt: usize) -> f64 {
    debug_assert_eq!(matched.len(), scores.len());
    let mut order: Vec<usize> = (0..matched.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let flags: Vec<bool> = order.iter().map(|&i| matched[i]).collect();
    ap_sorted(&flags, n_gt)
}

/// [`ap_from_matches`] for flags already in decreasing-score order.
pub fn ap_sorted(flags: &[bool], n_gt: usize) -> f64 {
    if n_gt == 0 {
        return 0.0;
    }
    let n = flags.len();
    let mut prec = Vec::with_capacity(n + 2);
    let mut rec = Vec::with_capacity(n + 2);
    prec.push(0.0);
    rec.push(0.0);
    let mut tp = 0usize;
    for (i, &f) in flags.iter().enumerate() {
        if f {
            tp += 1;
        }
        prec.push(tp as f64 / (i + 1) as f64);
        rec.push(tp as f64 / n_gt as f64);
    }
    prec.push(0.0);
    rec.push(1.0);
    for i in (0..prec.len() - 1).rev() {
        if prec[i + 1] > prec[i] {
            prec[i] = prec[i + 1];
        }
    }
    let mut ap = 0.0;
    for i in 1..rec.len() {
        if rec[i] != rec[i - 1] {
            ap += (rec[i] - rec[i - 1]) * prec[i];
        }
    }
    ap
}

/// Greedy IoU matching of NOCS `compute_3d_matches` for one frame and class.
///
/// `iou[i][j]`: prediction `i` (already sorted by decreasing score) against ground truth `j`.
/// Returns `(pred_match, gt_match)`.
pub fn match_by_iou(
    iou: &[Vec<f64>],
    n_gt: usize,
    threshold: f64,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    match_by_iou_ties(iou, n_gt, threshold, TieOrder::InputOrder)
}

/// [`match_by_iou`] with ground truths of equal IoU ordered by `ties`.
pub fn match_by_iou_ties(
    iou: &[Vec<f64>],
    n_gt: usize,
    threshold: f64,
    ties: TieOrder,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let mut pm = vec![None; iou.len()];
    let mut gm = vec![None; n_gt];
    for (i, row) in iou.iter().enumerate() {
        let js = order_desc(&row[..n_gt.min(row.len())], ties);
        for j in js {
            if gm[j].is_some() {
                continue;
            }
            let v = row[j];
            if v < threshold {
                break;
            }
            if v > threshold {
                gm[j] = Some(i);
                pm[i] = Some(j);
                break;
            }
        }
    }
    (pm, gm)
}

/// Greedy pose matching of NOCS `compute_match_from_degree_cm` for one frame and class.
///
/// `err[i][j] = (degrees, cm)`; ground truths are tried in increasing `degrees + cm`.
pub fn match_by_pose(
    err: &[Vec<(f64, f64)>],
    n_gt: usize,
    max_deg: f64,
    max_cm: f64,
) -> (Vec<Option<usize>>, Vec<Option<usize>>) {
    let mut pm = vec![None; err.len()];
    let mut gm = vec![None; n_gt];
    for (i, row) in err.iter().enumerate() {
        let mut js: Vec<usize> = (0..n_gt).collect();
        js.sort_by(|&a, &b| (row[a].0 + row[a].1).total_cmp(&(row[b].0 + row[b].1)));
        for j in js {
            if gm[j].is_some() {
                continue;
            }
            if row[j].0 > max_deg || row[j].1 > max_cm {
                continue;
            }
            gm[j] = Some(i);
            pm[i] = Some(j);
            break;
        }
    }
    (pm, gm)
}

/// `pose[i][j] = (degrees, cm)` for predictions `i` and ground truths `j`.
pub type PoseMatrix = Vec<Vec<(f64, f64)>>;

/// Threshold grids of a NOCS-style AP evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApGrid {
    /// IoU thresholds (fractions).
    pub iou: Vec<f64>,
    /// Rotation thresholds (degrees). NOCS appends 360 ("any rotation"); include it here.
    pub degrees: Vec<f64>,
    /// Translation thresholds (cm). NOCS appends 100 ("any translation"); include it here.
    pub shifts_cm: Vec<f64>,
    /// Pose matching only among the pairs matched at this IoU threshold (NOCS/PACE: 0.1).
    pub iou_pose_threshold: Option<f64>,
    /// Compute pose AP only at these `(degree index, cm index)` cells (others are NaN); `None`
    /// computes the full grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose_cells: Option<Vec<(usize, usize)>>,
}

impl ApGrid {
    /// The REAL275 grid of the NOCS/SPD evaluation scripts: IoU 0:1 step 0.01, 0–60° step 1°,
    /// 0–10 cm step 0.5 cm, plus 360° and 100 cm; pose matching among IoU-0.1 matches.
    pub fn nocs() -> Self {
        let mut degrees: Vec<f64> = (0..=60).map(f64::from).collect();
        degrees.push(360.0);
        let mut shifts_cm: Vec<f64> = (0..=20).map(|i| f64::from(i) / 2.0).collect();
        shifts_cm.push(100.0);
        Self {
            iou: (0..=100).map(|i| f64::from(i) / 100.0).collect(),
            degrees,
            shifts_cm,
            iou_pose_threshold: Some(0.1),
            pose_cells: None,
        }
    }

    /// The PACE grid (`eval/category/compute_ap.py`): `linspace(0,1,61)·60` degrees,
    /// `linspace(0,1,61)·15` cm, `linspace(0,1,101)` IoU, plus 360° and 100 cm; IoU-0.1 matches.
    pub fn pace() -> Self {
        let mut degrees: Vec<f64> = (0..=60).map(|i| f64::from(i) / 60.0 * 60.0).collect();
        degrees.push(360.0);
        let mut shifts_cm: Vec<f64> = (0..=60).map(|i| f64::from(i) / 60.0 * 15.0).collect();
        shifts_cm.push(100.0);
        Self {
            iou: (0..=100).map(|i| f64::from(i) / 100.0).collect(),
            degrees,
            shifts_cm,
            iou_pose_threshold: Some(0.1),
            pose_cells: None,
        }
    }

    /// Index of the threshold equal to `v` (within 1e-9).
    pub fn iou_index(&self, v: f64) -> Option<usize> {
        self.iou.iter().position(|x| (x - v).abs() < 1e-9)
    }
    /// Index of the degree threshold equal to `v`.
    pub fn degree_index(&self, v: f64) -> Option<usize> {
        self.degrees.iter().position(|x| (x - v).abs() < 1e-9)
    }
    /// Index of the cm threshold equal to `v`.
    pub fn shift_index(&self, v: f64) -> Option<usize> {
        self.shifts_cm.iter().position(|x| (x - v).abs() < 1e-9)
    }
}

/// One frame's predictions and ground truths of one class, ready for matching.
#[derive(Debug, Clone, Default)]
pub struct FrameClass {
    /// Prediction scores.
    pub scores: Vec<f64>,
    /// `iou[i][j]` between prediction `i` and ground truth `j` (symmetry already handled).
    pub iou: Vec<Vec<f64>>,
    /// `pose[i][j] = (degrees, cm)` errors (symmetry already handled).
    pub pose: PoseMatrix,
    /// Number of ground-truth objects.
    pub n_gt: usize,
}

/// Per-class AP on the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassAp {
    /// AP per IoU threshold.
    pub iou_ap: Vec<f64>,
    /// AP per (degree, cm) threshold: `pose_ap[d][s]`.
    pub pose_ap: Vec<Vec<f64>>,
    pub n_gt: usize,
    pub n_pred: usize,
}

/// Accumulates frames and computes NOCS-style per-class AP (see the module documentation).
#[derive(Debug, Clone)]
pub struct ApAccumulator {
    pub grid: ApGrid,
    frames: BTreeMap<String, Vec<FrameClass>>,
    ties: TieOrder,
}

impl ApAccumulator {
    pub fn new(grid: ApGrid) -> Self {
        Self {
            grid,
            frames: BTreeMap::new(),
            ties: TieOrder::InputOrder,
        }
    }

    /// The same, ordering tied scores and IoUs by `ties`.
    pub fn with_ties(mut self, ties: TieOrder) -> Self {
        self.ties = ties;
        self
    }

    /// Adds one frame's data for `class`. Predictions are re-sorted by decreasing score.
    pub fn add(&mut self, class: &str, mut fc: FrameClass) {
        let order = order_desc(&fc.scores, self.ties);
        fc.scores = order.iter().map(|&i| fc.scores[i]).collect();
        fc.iou = order.iter().map(|&i| fc.iou[i].clone()).collect();
        fc.pose = order.iter().map(|&i| fc.pose[i].clone()).collect();
        self.frames.entry(class.to_string()).or_default().push(fc);
    }

    /// The classes seen so far.
    pub fn classes(&self) -> Vec<String> {
        self.frames.keys().cloned().collect()
    }

    /// Computes the AP tables of every class.
    pub fn finish(&self) -> BTreeMap<String, ClassAp> {
        self.frames
            .iter()
            .map(|(c, frames)| (c.clone(), self.class_ap(frames)))
            .collect()
    }

    fn class_ap(&self, frames: &[FrameClass]) -> ClassAp {
        let g = &self.grid;
        let n_gt: usize = frames.iter().map(|f| f.n_gt).sum();
        let n_pred: usize = frames.iter().map(|f| f.scores.len()).sum();
        // Global score order of (frame, local index).
        let global_order = |sel: &[Vec<usize>]| -> Vec<(usize, usize)> {
            let mut all: Vec<(usize, usize)> = Vec::new();
            let mut keys: Vec<f64> = Vec::new();
            for (fi, idx) in sel.iter().enumerate() {
                for (k, &i) in idx.iter().enumerate() {
                    all.push((fi, k));
                    keys.push(frames[fi].scores[i]);
                }
            }
            order_desc(&keys, self.ties)
                .into_iter()
                .map(|i| all[i])
                .collect()
        };
        let all_idx: Vec<Vec<usize>> = frames
            .iter()
            .map(|f| (0..f.scores.len()).collect())
            .collect();
        let order = global_order(&all_idx);
        let iou_ap = g
            .iou
            .iter()
            .map(|&t| {
                let per: Vec<Vec<Option<usize>>> = frames
                    .iter()
                    .map(|f| match_by_iou_ties(&f.iou, f.n_gt, t, self.ties).0)
                    .collect();
                let flags: Vec<bool> = order.iter().map(|&(fi, k)| per[fi][k].is_some()).collect();
                ap_sorted(&flags, n_gt)
            })
            .collect();

        // Pose sub-problems: all pairs, or only the IoU-matched ones.
        let mut subs: Vec<(PoseMatrix, usize)> = Vec::with_capacity(frames.len());
        let mut sel: Vec<Vec<usize>> = Vec::with_capacity(frames.len());
        for f in frames {
            match g.iou_pose_threshold {
                None => {
                    subs.push((f.pose.clone(), f.n_gt));
                    sel.push((0..f.scores.len()).collect());
                }
                Some(t) => {
                    let (pm, gm) = match_by_iou_ties(&f.iou, f.n_gt, t, self.ties);
                    let ps: Vec<usize> = (0..pm.len()).filter(|&i| pm[i].is_some()).collect();
                    let gs: Vec<usize> = (0..gm.len()).filter(|&j| gm[j].is_some()).collect();
                    let m = ps
                        .iter()
                        .map(|&i| gs.iter().map(|&j| f.pose[i][j]).collect())
                        .collect();
                    subs.push((m, gs.len()));
                    sel.push(ps);
                }
            }
        }
        let pose_n_gt: usize = subs.iter().map(|s| s.1).sum();
        let pose_order = global_order(&sel);
        // Ground truths of each prediction row in increasing degrees + cm (fixed per row).
        let row_orders: Vec<Vec<Vec<usize>>> = subs
            .iter()
            .map(|(m, ng)| {
                m.iter()
                    .map(|row| {
                        let mut js: Vec<usize> = (0..*ng).collect();
                        js.sort_by(|&a, &b| {
                            (row[a].0 + row[a].1).total_cmp(&(row[b].0 + row[b].1))
                        });
                        js
                    })
                    .collect()
            })
            .collect();
        let cell = |d: f64, s: f64| -> f64 {
            let mut per: Vec<Vec<bool>> = Vec::with_capacity(subs.len());
            for ((m, ng), orders) in subs.iter().zip(&row_orders) {
                let mut gm = vec![false; *ng];
                let mut pm = vec![false; m.len()];
                for (i, row) in m.iter().enumerate() {
                    for &j in &orders[i] {
                        if gm[j] || row[j].0 > d || row[j].1 > s {
                            continue;
                        }
                        gm[j] = true;
                        pm[i] = true;
                        break;
                    }
                }
                per.push(pm);
            }
            let flags: Vec<bool> = pose_order.iter().map(|&(fi, k)| per[fi][k]).collect();
            ap_sorted(&flags, pose_n_gt)
        };
        let nd = g.degrees.len();
        let ns = g.shifts_cm.len();
        let mut pose_ap = vec![vec![f64::NAN; ns]; nd];
        match &g.pose_cells {
            None => {
                for (di, &d) in g.degrees.iter().enumerate() {
                    for (si, &s) in g.shifts_cm.iter().enumerate() {
                        pose_ap[di][si] = cell(d, s);
                    }
                }
            }
            Some(cells) => {
                for &(di, si) in cells {
                    if di < nd && si < ns {
                        pose_ap[di][si] = cell(g.degrees[di], g.shifts_cm[si]);
                    }
                }
            }
        }
        ClassAp {
            iou_ap,
            pose_ap,
            n_gt,
            n_pred,
        }
    }
}

/// Mean of finite values; NaN when there is none.
pub fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = v
        .into_iter()
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Median (average of the two middle values for an even count); NaN for no values.
/// Infinite values count (as failures) and sort last.
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Fraction of values satisfying `pred`; NaN for no values.
pub fn fraction(v: &[f64], pred: impl Fn(f64) -> bool) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().filter(|&&x| pred(x)).count() as f64 / v.len() as f64
}

/// Number of samples numpy's `arange(start, stop, step)` produces.
fn arange_len(start: f64, stop: f64, step: f64) -> usize {
    let n = ((stop - start) / step).ceil();
    if n.is_finite() && n > 0.0 {
        n as usize
    } else {
        0
    }
}

/// Omni6DPose normalised AUC: `Σ f(x_i + step/2)·step / (stop − start)` over
/// `x_i = start + i·step`, i.e. the mean of `f` at interval midpoints.
pub fn auc_midpoint(range: (f64, f64, f64), f: impl Fn(f64) -> f64) -> f64 {
    let (a, b, s) = range;
    let n = arange_len(a, b, s);
    let sum: f64 = (0..n).map(|i| f(a + i as f64 * s + s / 2.0)).sum();
    sum * s / (b - a)
}

/// Omni6DPose normalised volume under the surface `f(x, y)` over two midpoint grids.
pub fn vus_midpoint(xr: (f64, f64, f64), yr: (f64, f64, f64), f: impl Fn(f64, f64) -> f64) -> f64 {
    let nx = arange_len(xr.0, xr.1, xr.2);
    let ny = arange_len(yr.0, yr.1, yr.2);
    let mut sum = 0.0;
    for i in 0..nx {
        let x = xr.0 + i as f64 * xr.2 + xr.2 / 2.0;
        for j in 0..ny {
            let y = yr.0 + j as f64 * yr.2 + yr.2 / 2.0;
            sum += f(x, y);
        }
    }
    sum * xr.2 * yr.2 / (xr.1 - xr.0) / (yr.1 - yr.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ap_of_known_ranking() {
        // Ranked TP, FP, TP with 3 GT: precisions 1, 1/2, 2/3; recalls 1/3, 1/3, 2/3.
        // Monotone precision: 1, 2/3, 2/3 → AP = 1/3·1 + 1/3·2/3 = 5/9.
        let ap = ap_from_matches(&[true, false, true], &[0.9, 0.8, 0.7], 3);
        assert!((ap - 5.0 / 9.0).abs() < 1e-12, "{ap}");
        // Order by score, not by input position.
        let ap2 = ap_from_matches(&[true, true, false], &[0.7, 0.9, 0.8], 3);
        assert!((ap2 - 5.0 / 9.0).abs() < 1e-12);
        assert_eq!(ap_from_matches(&[], &[], 2), 0.0);
        assert_eq!(ap_from_matches(&[true, true], &[1.0, 1.0], 2), 1.0);
    }

    #[test]
    fn iou_matching_quirks() {
        let iou = vec![vec![0.6, 0.9], vec![0.8, 0.2]];
        let (pm, gm) = match_by_iou(&iou, 2, 0.5);
        assert_eq!(pm, vec![Some(1), Some(0)]);
        assert_eq!(gm, vec![Some(1), Some(0)]);
        // Exactly at the threshold: no match.
        let (pm, _) = match_by_iou(&[vec![0.5]], 1, 0.5);
        assert_eq!(pm, vec![None]);
    }

    #[test]
    fn omni_auc_grids() {
        // f = 1 everywhere → 1; the IoU 0.25 grid has 10 midpoints.
        assert!((auc_midpoint((0.25, 1.0, 0.075), |_| 1.0) - 1.0).abs() < 1e-12);
        let ious = [0.3, 0.6, 0.9];
        let auc = auc_midpoint((0.5, 1.0, 0.005), |t| fraction(&ious, |x| x > t));
        // ∫_{0.5}^{1} frac(>t) dt / 0.5 = (0.1·2/3 + 0.3·1/3)/0.5 = 1/3 (midpoints exact here).
        assert!((auc - 1.0 / 3.0).abs() < 1e-9, "{auc}");
        let v = vus_midpoint((0.0, 5.0, 0.05), (0.0, 2.0, 0.02), |_, _| 0.5);
        assert!((v - 0.5).abs() < 1e-12);
    }

    #[test]
    fn median_and_fraction() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(median(&[1.0, f64::INFINITY, f64::INFINITY]), f64::INFINITY);
        assert_eq!(fraction(&[1.0, 3.0, 6.0], |x| x < 5.0), 2.0 / 3.0);
    }
}
