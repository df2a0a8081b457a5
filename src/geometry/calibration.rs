//! Pairwise scale calibration (paper §3.4 Eq. "scale_cal"; CONVENTIONS §8): for each pair
//! `γ_T = ‖p_i2 − p_i1‖ / ‖x̂_i2 − x̂_i1‖`, scaled NOCS `x^s = γ_T x̂`, correspondences
//! `(x^s_i1, p_i1)` and `(x^s_i2, p_i2)`. A pair with `‖x̂_i2 − x̂_i1‖ < 1e-3` (configurable) or a
//! non-finite γ is dropped.
//!
//! Non-finite *inputs* are rejected with [`Error::NonFinite`] rather than silently dropped (a
//! non-finite input is a caller's bug; `docs/CONVENTIONS.md` lists this difference from CONVENTIONS §8).

use glam::DVec3;

use super::Point3;
use crate::{Error, Result};

/// Per-pair inputs of the solver, all of equal length `T` (one element per pair `(i1, i2)`).
#[derive(Debug, Clone, Copy)]
pub struct PairInput<'a, P: Point3> {
    /// Observed camera-frame point of each pair's first point, metres.
    pub points_1: &'a [P],
    /// Observed camera-frame point of each pair's second point, metres.
    pub points_2: &'a [P],
    /// Predicted NOCS of the first point (`[-0.5, 0.5]³`, longest box side 1).
    pub nocs_1: &'a [P],
    /// Predicted NOCS of the second point.
    pub nocs_2: &'a [P],
    /// Predicted metric box size `ŝ` of each pair, metres.
    pub sizes: &'a [P],
}

impl<P: Point3> PairInput<'_, P> {
    /// Number of pairs (after [`PairInput::validate`], all arrays have this length).
    pub fn len(&self) -> usize {
        self.points_1.len()
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.points_1.is_empty()
    }

    /// Checks equal lengths and finiteness.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] naming the array whose length differs from `points_1`;
    /// [`Error::NonFinite`] naming the array and pair index of the first NaN/inf.
    pub fn validate(&self) -> Result<()> {
        let n = self.points_1.len();
        let arrays: [(&str, &[P]); 5] = [
            ("points_1", self.points_1),
            ("points_2", self.points_2),
            ("nocs_1", self.nocs_1),
            ("nocs_2", self.nocs_2),
            ("sizes", self.sizes),
        ];
        for (name, a) in arrays {
            if a.len() != n {
                return Err(Error::ShapeMismatch {
                    message: format!("{name} has {} pairs but points_1 has {n}", a.len()),
                });
            }
        }
        for (name, a) in arrays {
            if let Some(i) = a.iter().position(|p| !p.to_dvec3().is_finite()) {
                return Err(Error::NonFinite {
                    what: name.to_string(),
                    index: i,
                });
            }
        }
        Ok(())
    }
}

/// The pairs that survive calibration, as f64 arrays indexed by *kept-pair index* `k`
/// (`0..kept.len()`, in input order).
#[derive(Debug, Clone, Default)]
pub struct CalibratedPairs {
    /// Input pair index of each kept pair (strictly increasing).
    pub kept: Vec<usize>,
    /// Number of input pairs.
    pub input_len: usize,
    /// Per-pair scale `γ_T`.
    pub gamma: Vec<f64>,
    /// Scaled NOCS `γ_T x̂_i1`.
    pub scaled_1: Vec<DVec3>,
    /// Scaled NOCS `γ_T x̂_i2`.
    pub scaled_2: Vec<DVec3>,
    /// Observed `p_i1`.
    pub points_1: Vec<DVec3>,
    /// Observed `p_i2`.
    pub points_2: Vec<DVec3>,
    /// Predicted size `ŝ_T`.
    pub sizes: Vec<DVec3>,
}

impl CalibratedPairs {
    /// Number of kept pairs.
    pub fn len(&self) -> usize {
        self.kept.len()
    }

    /// Whether no pair was kept.
    pub fn is_empty(&self) -> bool {
        self.kept.is_empty()
    }

    /// Number of dropped pairs.
    pub fn dropped(&self) -> usize {
        self.input_len - self.kept.len()
    }

    /// `‖ŝ_T‖∞` of kept pair `k`.
    pub fn size_inf(&self, k: usize) -> f64 {
        self.sizes[k].abs().max_element()
    }
}

/// CONVENTIONS §8 calibration. Validates the input, then keeps every pair with
/// `‖x̂_i2 − x̂_i1‖ ≥ min_nocs_distance` and a finite γ.
///
/// # Errors
/// Those of [`PairInput::validate`]; [`Error::Config`] for a negative or non-finite
/// `min_nocs_distance`. An empty result is *not* an error here (the solver decides).
pub fn calibrate_pairs<P: Point3>(
    input: &PairInput<'_, P>,
    min_nocs_distance: f64,
) -> Result<CalibratedPairs> {
    input.validate()?;
    if !(min_nocs_distance.is_finite() && min_nocs_distance >= 0.0) {
        return Err(Error::Config {
            message: format!("min_nocs_distance must be finite and ≥ 0, got {min_nocs_distance}"),
        });
    }
    let n = input.len();
    let mut out = CalibratedPairs {
        input_len: n,
        ..Default::default()
    };
    for i in 0..n {
        let p1 = input.points_1[i].to_dvec3();
        let p2 = input.points_2[i].to_dvec3();
        let x1 = input.nocs_1[i].to_dvec3();
        let x2 = input.nocs_2[i].to_dvec3();
        let dx = (x2 - x1).length();
        if dx.is_nan() || dx < min_nocs_distance || dx == 0.0 {
            continue;
        }
        let gamma = (p2 - p1).length() / dx;
        if !gamma.is_finite() {
            continue;
        }
        let (s1, s2) = (gamma * x1, gamma * x2);
        if !(s1.is_finite() && s2.is_finite()) {
            continue;
        }
        out.kept.push(i);
        out.gamma.push(gamma);
        out.scaled_1.push(s1);
        out.scaled_2.push(s2);
        out.points_1.push(p1);
        out.points_2.push(p2);
        out.sizes.push(input.sizes[i].to_dvec3());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gamma_and_drops() {
        let p1 = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]];
        let p2 = [[0.2, 0.0, 1.0], [0.0, 0.1, 1.0], [1.0, 1.0, 1.0]];
        let x1 = [[0.0, 0.0, 0.0], [0.1, 0.1, 0.1], [0.0, 0.0, 0.0]];
        let x2 = [[0.5, 0.0, 0.0], [0.1, 0.1, 0.1005], [0.1, 0.0, 0.0]];
        let s = [[0.4, 0.2, 0.1]; 3];
        let input = PairInput {
            points_1: &p1,
            points_2: &p2,
            nocs_1: &x1,
            nocs_2: &x2,
            sizes: &s,
        };
        let c = calibrate_pairs(&input, 1e-3).unwrap();
        // pair 1 has ‖Δx̂‖ = 5e-4 < 1e-3: dropped; pair 2 has γ = 0 (finite): kept (CONVENTIONS §8).
        assert_eq!(c.kept, vec![0, 2]);
        assert_eq!(c.dropped(), 1);
        assert!((c.gamma[0] - 0.4).abs() < 1e-15);
        assert_eq!(c.gamma[1], 0.0);
        assert!((c.scaled_2[0] - DVec3::new(0.2, 0.0, 0.0)).length() < 1e-15);
        assert_eq!(c.size_inf(0), 0.4);
    }

    #[test]
    fn validation_errors() {
        let a = [[0.0f32, 0.0, 1.0]; 3];
        let mut b = a;
        b[1][2] = f32::INFINITY;
        let input = PairInput {
            points_1: &a,
            points_2: &a,
            nocs_1: &a,
            nocs_2: &b,
            sizes: &a,
        };
        let e = calibrate_pairs(&input, 1e-3).unwrap_err();
        assert!(matches!(e, Error::NonFinite { ref what, index: 1 } if what == "nocs_2"));
        let input = PairInput {
            sizes: &a[..2],
            ..input
        };
        let e = calibrate_pairs(&input, 1e-3).unwrap_err();
        assert!(e.to_string().contains("sizes has 2 pairs"));
    }
}
