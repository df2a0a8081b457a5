//! Object symmetries and the symmetry-aware rotation error (`docs/CONVENTIONS.md` §1; used by
//! the synthetic generator, the dataset readers and the evaluator — one type for all three).
//!
//! - [`Symmetry`]: the rotations (object frame) that map an object onto itself — a finite list
//!   of discrete rotations (identity implicit), continuous axes, or "every rotation" (a sphere),
//!   as BOP `models_info.json` (`symmetries_discrete`, `symmetries_continuous`) and Omni6DPose
//!   tags give them.
//! - [`rotation_error_deg`]: geodesic angle between two rotations in degrees, computed by
//!   [`rotation_angle`] (the `atan2` form, accurate near 0° and 180°).
//! - [`Symmetry::rotation_error_deg`]: the minimum over the ground-truth rotations `R_g · S`
//!   equivalent under the symmetry. For a continuous axis `a` (BOP composes `S = C_a(θ)·D`) the
//!   minimum over θ is taken in closed form, `min_θ ∠(R_p, R_g C_a(θ) D) = ∠(R_g a, R_p Dᵀ a)`,
//!   so no sampling error enters the angle.
//!
//! Symmetry offsets (the translation of a BOP 4×4, the `offset` of a continuous axis) are not
//! kept: boxes are centred on the tight-box centre, which lies on the symmetry axes of a
//! symmetric object.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::pose::{mat3_from_rows, mat3_rows, rotation_angle};
use crate::{Error, Result};

/// Geodesic angle between two rotations, degrees, in [0, 180].
pub fn rotation_error_deg(r_pred: &DMat3, r_gt: &DMat3) -> f64 {
    rotation_angle(r_pred.transpose() * *r_gt).to_degrees()
}

/// Angle between two vectors, degrees, in [0, 180] (180 when either is zero).
pub fn vector_angle_deg(a: DVec3, b: DVec3) -> f64 {
    if a.length() * b.length() <= 0.0 {
        return 180.0;
    }
    a.cross(b).length().atan2(a.dot(b)).to_degrees()
}

/// Rotation about an axis (Rodrigues; the axis is normalized).
pub fn axis_angle(axis: DVec3, theta: f64) -> DMat3 {
    DMat3::from_axis_angle(axis.normalize_or_zero(), theta)
}

/// The symmetry group of an object, as a finite set of discrete rotations (the identity is
/// implicit) and at most a few continuous axes.
///
/// `full = true` means the object looks the same under every rotation (a sphere): rotation errors
/// are 0 and IoU uses the prediction's own orientation for the ground truth.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Symmetry {
    /// Discrete symmetry rotations (object frame), each 3×3, row-major; identity implicit.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub discrete: Vec<[[f64; 3]; 3]>,
    /// Axes (object frame) of continuous rotational symmetry.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub continuous: Vec<[f64; 3]>,
    /// Symmetric under all rotations.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub full: bool,
}

/// PACE treats an object with more than this many discrete symmetries as a sphere.
pub const SPHERE_DISCRETE_COUNT: usize = 2000;

impl Symmetry {
    /// No symmetry.
    pub fn none() -> Self {
        Self::default()
    }

    /// Continuous symmetry about the object y axis (NOCS bottle, bowl, can).
    pub fn y_continuous() -> Self {
        Self {
            continuous: vec![[0.0, 1.0, 0.0]],
            ..Self::default()
        }
    }

    /// A finite group of rotations (object frame; the identity is implicit and may be left out).
    pub fn discrete(rotations: &[DMat3]) -> Self {
        Self {
            discrete: rotations.iter().map(|r| mat3_rows(*r)).collect(),
            ..Self::default()
        }
    }

    /// Short label (the synthetic generator's `scene_gt_9d.json`): `none`, `full`, `discrete`,
    /// `continuous_y` (one continuous axis, y), `continuous` (other continuous axes).
    pub fn label(&self) -> &'static str {
        if self.is_full() {
            "full"
        } else if let [a] = self.continuous.as_slice() {
            if a[0] == 0.0 && a[2] == 0.0 && a[1] > 0.0 {
                "continuous_y"
            } else {
                "continuous"
            }
        } else if !self.continuous.is_empty() {
            "continuous"
        } else if !self.discrete.is_empty() {
            "discrete"
        } else {
            "none"
        }
    }

    /// Whether there is no symmetry at all.
    pub fn is_none(&self) -> bool {
        !self.full && self.discrete.is_empty() && self.continuous.is_empty()
    }

    /// Whether every rotation is a symmetry (explicitly, two or more independent continuous
    /// axes, or more than [`SPHERE_DISCRETE_COUNT`] discrete ones as PACE decides).
    pub fn is_full(&self) -> bool {
        if self.full || self.discrete.len() > SPHERE_DISCRETE_COUNT {
            return true;
        }
        let axes: Vec<DVec3> = self
            .continuous
            .iter()
            .map(|a| DVec3::from_array(*a).normalize_or_zero())
            .collect();
        axes.iter()
            .enumerate()
            .any(|(i, a)| axes[i + 1..].iter().any(|b| a.cross(*b).length() > 1e-6))
    }

    /// Discrete rotations including the identity (first).
    pub fn discrete_rotations(&self) -> Vec<DMat3> {
        let mut v = vec![DMat3::IDENTITY];
        v.extend(self.discrete.iter().map(|m| mat3_from_rows(*m)));
        v
    }

    /// Parses an Omni6DPose symmetry tag (`cutoop.rotation.SymLabel` string form): `none`,
    /// `any` (sphere), or `<axis>-<kind>` with kind `cone`/`any` (continuous), `flip`/`half`
    /// (180°) or `quarter` (90°); several tags may be joined with `|` or `,`.
    pub fn from_omni_label(label: &str) -> Result<Self> {
        let mut sym = Symmetry::default();
        for part in label.split(['|', ',', ' ']).filter(|p| !p.is_empty()) {
            let p = part.trim().to_ascii_lowercase();
            if p == "none" {
                continue;
            }
            if p == "any" || p == "sphere" {
                sym.full = true;
                continue;
            }
            let (ax, kind) = p
                .split_once('-')
                .ok_or_else(|| Error::invalid("symmetry label", format!("unknown tag {part:?}")))?;
            let axis = match ax {
                "x" => DVec3::X,
                "y" => DVec3::Y,
                "z" => DVec3::Z,
                _ => {
                    return Err(Error::invalid(
                        "symmetry label",
                        format!("unknown axis in {part:?}"),
                    ));
                }
            };
            match kind {
                "cone" | "any" => sym.continuous.push(axis.to_array()),
                "flip" | "half" => sym
                    .discrete
                    .push(mat3_rows(axis_angle(axis, std::f64::consts::PI))),
                "quarter" => {
                    for k in 1..4 {
                        sym.discrete.push(mat3_rows(axis_angle(
                            axis,
                            k as f64 * std::f64::consts::FRAC_PI_2,
                        )));
                    }
                }
                _ => {
                    return Err(Error::invalid(
                        "symmetry label",
                        format!("unknown kind in {part:?}"),
                    ));
                }
            }
        }
        Ok(sym)
    }

    /// Ground-truth rotations equivalent to `r_gt` under the symmetry, sampled: every discrete
    /// rotation (with the identity) combined with `steps` rotations about each continuous axis,
    /// `R_g · C_a(2πk/steps) · D`. Used for IoU, which has no closed form.
    pub fn sampled_equivalents(&self, r_gt: &DMat3, steps: usize) -> Vec<DMat3> {
        let disc = self.discrete_rotations();
        let mut cont = vec![DMat3::IDENTITY];
        for a in &self.continuous {
            let axis = DVec3::from_array(*a);
            let n = steps.max(1);
            let base = cont.clone();
            cont.clear();
            for c in &base {
                for k in 0..n {
                    let th = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                    cont.push(axis_angle(axis, th) * *c);
                }
            }
        }
        let mut out = Vec::with_capacity(disc.len() * cont.len());
        for c in &cont {
            for d in &disc {
                out.push(*r_gt * *c * *d);
            }
        }
        out
    }

    /// Symmetry-aware rotation error (degrees) and the equivalent ground-truth rotation closest to
    /// `r_pred` (for calibrating the prediction before an IoU, as Omni6DPose does).
    pub fn closest(&self, r_pred: &DMat3, r_gt: &DMat3) -> (f64, DMat3) {
        if self.is_full() {
            return (0.0, *r_pred);
        }
        let mut best = (f64::INFINITY, *r_gt);
        for d in self.discrete_rotations() {
            let cand = match self.continuous.first() {
                None => *r_gt * d,
                Some(a) => {
                    // Maximise tr(R_pᵀ R_g C(θ) D) = tr(Q C(θ)), Q = D R_pᵀ R_g:
                    // tr(Q C) = cosθ (tr Q − aᵀQa) + sinθ tr(Q [a]×) + aᵀQa.
                    let a = DVec3::from_array(*a).normalize_or_zero();
                    let q = d * r_pred.transpose() * *r_gt;
                    let tr_q = q.x_axis.x + q.y_axis.y + q.z_axis.z;
                    let aqa = a.dot(q * a);
                    let ax = DMat3::from_cols(
                        DVec3::new(0.0, a.z, -a.y),
                        DVec3::new(-a.z, 0.0, a.x),
                        DVec3::new(a.y, -a.x, 0.0),
                    );
                    let qa = q * ax;
                    let tr_qa = qa.x_axis.x + qa.y_axis.y + qa.z_axis.z;
                    let theta = tr_qa.atan2(tr_q - aqa);
                    *r_gt * axis_angle(a, theta) * d
                }
            };
            let e = rotation_error_deg(r_pred, &cand);
            if e < best.0 {
                best = (e, cand);
            }
        }
        best
    }

    /// Symmetry-aware rotation error, degrees: `min_S ∠(R_p, R_g S)`.
    pub fn rotation_error_deg(&self, r_pred: &DMat3, r_gt: &DMat3) -> f64 {
        if self.is_full() {
            return 0.0;
        }
        match self.continuous.first() {
            None => self
                .discrete_rotations()
                .iter()
                .map(|d| rotation_error_deg(r_pred, &(*r_gt * *d)))
                .fold(f64::INFINITY, f64::min),
            Some(a) => {
                let a = DVec3::from_array(*a);
                self.discrete_rotations()
                    .iter()
                    .map(|d| vector_angle_deg(*r_gt * a, *r_pred * (d.transpose() * a)))
                    .fold(f64::INFINITY, f64::min)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_angle() {
        let r = DMat3::from_rotation_x(0.3);
        assert!((rotation_error_deg(&r, &DMat3::IDENTITY) - 0.3f64.to_degrees()).abs() < 1e-9);
        assert!(rotation_error_deg(&r, &r) < 1e-6);
    }

    #[test]
    fn y_flip_of_y_continuous_object_is_zero() {
        let g = DMat3::from_rotation_x(0.4) * DMat3::from_rotation_z(-1.1);
        let p = g * DMat3::from_rotation_y(std::f64::consts::PI);
        assert!(Symmetry::y_continuous().rotation_error_deg(&p, &g) < 1e-6);
        assert!((rotation_error_deg(&p, &g) - 180.0).abs() < 1e-6);
    }

    #[test]
    fn discrete_z_flip_is_zero() {
        let sym = Symmetry {
            discrete: vec![mat3_rows(DMat3::from_rotation_z(std::f64::consts::PI))],
            ..Symmetry::default()
        };
        let g = DMat3::from_rotation_y(0.7);
        let p = g * DMat3::from_rotation_z(std::f64::consts::PI);
        assert!(sym.rotation_error_deg(&p, &g) < 1e-6);
        let (e, c) = sym.closest(&p, &g);
        assert!(e < 1e-6 && rotation_error_deg(&p, &c) < 1e-6);
    }

    #[test]
    fn closed_form_matches_sampling() {
        let sym = Symmetry {
            discrete: vec![mat3_rows(DMat3::from_rotation_x(std::f64::consts::PI))],
            continuous: vec![[0.0, 0.0, 1.0]],
            full: false,
        };
        let g = DMat3::from_euler(glam::EulerRot::XYZ, 0.3, -0.8, 1.9);
        let p = DMat3::from_euler(glam::EulerRot::XYZ, 0.5, -0.2, 0.4);
        let exact = sym.rotation_error_deg(&p, &g);
        let sampled = sym
            .sampled_equivalents(&g, 3600)
            .iter()
            .map(|c| rotation_error_deg(&p, c))
            .fold(f64::INFINITY, f64::min);
        assert!((exact - sampled).abs() < 0.1, "{exact} vs {sampled}");
        let (e2, c) = sym.closest(&p, &g);
        assert!((e2 - exact).abs() < 1e-6, "{e2} vs {exact}");
        assert!((rotation_error_deg(&p, &c) - exact).abs() < 1e-6);
    }

    #[test]
    fn omni_labels() {
        assert!(Symmetry::from_omni_label("none").unwrap().is_none());
        assert!(Symmetry::from_omni_label("any").unwrap().is_full());
        assert_eq!(
            Symmetry::from_omni_label("y-cone")
                .unwrap()
                .continuous
                .len(),
            1
        );
        assert_eq!(
            Symmetry::from_omni_label("x-flip").unwrap().discrete.len(),
            1
        );
        assert_eq!(
            Symmetry::from_omni_label("z-quarter")
                .unwrap()
                .discrete
                .len(),
            3
        );
        assert!(Symmetry::from_omni_label("w-flip").is_err());
    }
}
