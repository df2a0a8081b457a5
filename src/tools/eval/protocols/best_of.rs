//! Best-of-k (oracle) scoring of ranked pose hypotheses (records with `hypotheses`,
//! `docs/EVAL.md`): for every ground-truth object and every `k`, the smallest symmetry-aware
//! rotation error among the prediction's first `k` hypotheses (median over objects), the fraction
//! with some hypothesis among the first `k` within 10° and 5 cm, and the fraction with some
//! hypothesis within [`RIGHT_DEG`] of the truth; plus the calibration of the hypothesis weights:
//! every hypothesis of every object, binned by weight, against the fraction of them that are
//! *right* (rotation error under [`RIGHT_DEG`]). `k = 1` is the plain top-1 score. A ground
//! truth without a usable prediction counts as a miss (180°, infinitely far).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::omni6d::score_object;
use super::{EvalConfig, assemble, num, pct};
use crate::tools::eval::ap::median;
use crate::tools::eval::record::{GtRecord, PredictionRecord};

/// A hypothesis is *right* when its symmetry-aware rotation error is under this (degrees).
pub const RIGHT_DEG: f64 = 15.0;

/// Upper edges of the weight bins of the calibration table (the first bin starts at 0).
pub const WEIGHT_BINS: [f64; 5] = [0.2, 0.4, 0.6, 0.8, 1.0];

/// Best-of-k scores of one set of objects.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BestOfRow {
    /// Number of hypotheses considered.
    pub k: usize,
    /// Median over objects of the smallest rotation error among the first `k`, degrees.
    pub median_deg: f64,
    /// Fraction of objects with a hypothesis among the first `k` within 10° and 5 cm.
    pub acc_10deg_5cm: f64,
    /// Fraction of objects with a hypothesis among the first `k` within [`RIGHT_DEG`].
    pub within_right_deg: f64,
    pub n_gt: usize,
}

/// One weight bin of the calibration table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CalibrationBin {
    /// Weight range `[lo, hi)` (the last bin includes 1).
    pub lo: f64,
    pub hi: f64,
    /// Hypotheses in the bin.
    pub n: usize,
    /// Their mean weight.
    pub mean_weight: f64,
    /// Fraction of them within [`RIGHT_DEG`] of the truth.
    pub right: f64,
}

/// Report of the best-of-k scoring.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BestOfReport {
    /// Largest number of hypotheses of any prediction.
    pub max_hypotheses: usize,
    /// Mean number of hypotheses per scored prediction.
    pub mean_hypotheses: f64,
    /// Pooled rows, one per `k`.
    pub all: Vec<BestOfRow>,
    /// Per-class rows.
    pub per_class: BTreeMap<String, Vec<BestOfRow>>,
    /// Weight calibration over all hypotheses.
    pub calibration: Vec<CalibrationBin>,
}

/// Per object: (rotation error °, translation error cm, weight) of each hypothesis in rank order
/// (one `(180, ∞, 0)` entry for a missing prediction).
type Ranked = Vec<(f64, f64, f64)>;

fn rows(objs: &[&Ranked], ks: &[usize]) -> Vec<BestOfRow> {
    ks.iter()
        .map(|&k| {
            let n = objs.len();
            let best: Vec<f64> = objs
                .iter()
                .map(|o| o.iter().take(k).map(|h| h.0).fold(180.0, f64::min))
                .collect();
            let share = |f: &dyn Fn(&(f64, f64, f64)) -> bool| {
                if n == 0 {
                    return f64::NAN;
                }
                objs.iter().filter(|o| o.iter().take(k).any(f)).count() as f64 / n as f64
            };
            BestOfRow {
                k,
                median_deg: median(&best),
                acc_10deg_5cm: share(&|h| h.0 < 10.0 && h.1 < 5.0),
                within_right_deg: share(&|h| h.0 < RIGHT_DEG),
                n_gt: n,
            }
        })
        .collect()
}

/// Scores the predictions' hypotheses against the ground truth (module docs). `None` when no
/// prediction carries more than one hypothesis.
pub fn evaluate(
    cfg: &EvalConfig,
    gts: &[GtRecord],
    preds: &[PredictionRecord],
) -> Option<BestOfReport> {
    let max_m = preds
        .iter()
        .map(|p| p.hypotheses.as_ref().map_or(1, Vec::len))
        .max()
        .unwrap_or(1);
    if max_m < 2 {
        return None;
    }
    let (frames, _) = assemble(gts, preds);
    let mut by_class: BTreeMap<String, Vec<Ranked>> = BTreeMap::new();
    let (mut n_pred, mut n_hyp) = (0usize, 0usize);
    for f in &frames {
        for (g, p) in f.gts.iter().zip(f.pair_by_instance()) {
            let boxes = p
                .map(PredictionRecord::hypothesis_boxes)
                .unwrap_or_default();
            let ranked: Ranked = if boxes.is_empty() {
                vec![(180.0, f64::INFINITY, 0.0)]
            } else {
                n_pred += 1;
                n_hyp += boxes.len();
                boxes
                    .iter()
                    .map(|(b, w)| {
                        let s = score_object(cfg, g, b, false);
                        (s.rotation_deg, s.translation_cm, *w)
                    })
                    .collect()
            };
            by_class
                .entry(g.class().to_string())
                .or_default()
                .push(ranked);
        }
    }
    let mut ks: Vec<usize> = [1, 2, 4, max_m]
        .into_iter()
        .filter(|&k| k <= max_m)
        .collect();
    ks.dedup();
    let all: Vec<&Ranked> = by_class.values().flatten().collect();
    let mut calibration: Vec<CalibrationBin> = WEIGHT_BINS
        .iter()
        .enumerate()
        .map(|(i, &hi)| CalibrationBin {
            lo: if i == 0 { 0.0 } else { WEIGHT_BINS[i - 1] },
            hi,
            ..CalibrationBin::default()
        })
        .collect();
    let mut right = vec![0usize; calibration.len()];
    for h in all.iter().filter(|o| o[0].2 > 0.0).flat_map(|o| o.iter()) {
        let b = WEIGHT_BINS
            .iter()
            .position(|&hi| h.2 < hi)
            .unwrap_or(WEIGHT_BINS.len() - 1);
        calibration[b].n += 1;
        calibration[b].mean_weight += h.2;
        right[b] += usize::from(h.0 < RIGHT_DEG);
    }
    for (c, r) in calibration.iter_mut().zip(right) {
        let n = c.n.max(1) as f64;
        c.mean_weight /= n;
        c.right = if c.n == 0 { f64::NAN } else { r as f64 / n };
    }
    Some(BestOfReport {
        max_hypotheses: max_m,
        mean_hypotheses: n_hyp as f64 / n_pred.max(1) as f64,
        all: rows(&all, &ks),
        per_class: by_class
            .iter()
            .map(|(k, v)| (k.clone(), rows(&v.iter().collect::<Vec<_>>(), &ks)))
            .collect(),
        calibration,
    })
}

impl BestOfReport {
    /// The report as Markdown tables.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "\n## Pose hypotheses (best of k, oracle)\n\nUp to {} hypotheses per object, {:.2} on average. For each k: the median over objects of the smallest rotation error (°) among the first k hypotheses, and the fraction (%) of objects with one of them within 10° 5 cm and within {RIGHT_DEG}°. k = 1 is the top-1 score.\n\n",
            self.max_hypotheses, self.mean_hypotheses
        );
        let head =
            "| Class | k | Med° | 10°5cm | within 15° | objects |\n|---|---|---|---|---|---|\n";
        s.push_str(head);
        let mut line = |name: &str, r: &BestOfRow| {
            s.push_str(&format!(
                "| {name} | {} | {} | {} | {} | {} |\n",
                r.k,
                num(r.median_deg, 2),
                pct(r.acc_10deg_5cm),
                pct(r.within_right_deg),
                r.n_gt
            ));
        };
        for r in &self.all {
            line("all", r);
        }
        for (k, rows) in &self.per_class {
            for r in rows {
                line(k, r);
            }
        }
        s.push_str(&format!(
            "\n### Weight calibration\n\nEvery hypothesis, binned by its weight, against the fraction of them within {RIGHT_DEG}° of the truth.\n\n| weight | hypotheses | mean weight | right (%) |\n|---|---|---|---|\n"
        ));
        for c in &self.calibration {
            s.push_str(&format!(
                "| {:.1}–{:.1} | {} | {} | {} |\n",
                c.lo,
                c.hi,
                c.n,
                num(c.mean_weight, 3),
                pct(c.right)
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn best_of_k_takes_the_smallest_error() {
        let a: Ranked = vec![(170.0, 1.0, 0.6), (5.0, 1.0, 0.4)];
        let b: Ranked = vec![(3.0, 1.0, 1.0)];
        let miss: Ranked = vec![(180.0, f64::INFINITY, 0.0)];
        let r = rows(&[&a, &b, &miss], &[1, 2]);
        assert_eq!(r[0].median_deg, 170.0);
        assert_eq!(r[1].median_deg, 5.0);
        assert!((r[0].acc_10deg_5cm - 1.0 / 3.0).abs() < 1e-12);
        assert!((r[1].acc_10deg_5cm - 2.0 / 3.0).abs() < 1e-12);
        assert!((r[1].within_right_deg - 2.0 / 3.0).abs() < 1e-12);
    }
}
