//! Rotation and translation errors, with object symmetries (paper §4 "Metrics and baselines").
//!
//! - [`rotation_error_deg`]: geodesic angle `arccos((tr(R_p R_gᵀ) − 1)/2)` in degrees.
//! - [`y_axis_error_deg`]: the NOCS protocol for bottle, bowl, can (and mug with its handle not
//!   visible): the angle between the two y axes, `arccos(R_p ŷ · R_g ŷ)`. This equals the minimum
//!   geodesic angle over all rotations of the ground truth about its y axis.
//! - [`Symmetry`]: a set of symmetry transforms of the object, as BOP `models_info.json` gives them
//!   (`symmetries_discrete`: 4×4 matrices, `symmetries_continuous`: axes). The symmetric error is
//!   the minimum over the ground-truth poses `R_g · S` equivalent under the symmetry. For a
//!   continuous axis `a` (BOP composes `S = C_a(θ)·D`) the minimum over θ is taken in closed form:
//!   `min_θ ∠(R_p, R_g C_a(θ) D) = ∠(R_g a, R_p Dᵀ a)`, so no sampling error enters the angle.
//! - [`translation_error_m`]: Euclidean distance of the box centres (metres; reports use cm).
//!
//! Symmetry offsets (BOP `t` of the 4×4, `offset` of continuous axes) are ignored: boxes are
//! centred on the tight box centre, which lies on the symmetry axes of a symmetric object.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Geodesic angle between two rotations, degrees, in [0, 180].
pub fn rotation_error_deg(r_pred: &DMat3, r_gt: &DMat3) -> f64 {
    let m = *r_pred * r_gt.transpose();
    let tr = m.x_axis.x + m.y_axis.y + m.z_axis.z;
    ((tr - 1.0) * 0.5).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Angle between two unit-ish vectors, degrees.
pub fn vector_angle_deg(a: DVec3, b: DVec3) -> f64 {
    let den = a.length() * b.length();
    if den <= 0.0 {
        return 180.0;
    }
    (a.dot(b) / den).clamp(-1.0, 1.0).acos().to_degrees()
}

/// NOCS y-symmetric error: the angle between the predicted and ground-truth y axes, degrees.
pub fn y_axis_error_deg(r_pred: &DMat3, r_gt: &DMat3) -> f64 {
    vector_angle_deg(r_pred.col(1), r_gt.col(1))
}

/// Distance between two centres, metres.
pub fn translation_error_m(t_pred: DVec3, t_gt: DVec3) -> f64 {
    (t_pred - t_gt).length()
}

/// Rotation about a unit axis (Rodrigues).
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

/// Converts a row-major 3×3 array to a matrix.
pub fn mat3_from_rows(m: &[[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(m).transpose()
}

/// Converts a matrix to a row-major 3×3 array.
pub fn mat3_to_rows(m: &DMat3) -> [[f64; 3]; 3] {
    m.transpose().to_cols_array_2d()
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

    /// The symmetry in the geometry core's form, for telling pose hypotheses apart
    /// ([`crate::geometry::hypotheses`]); a full symmetry becomes two continuous axes.
    pub fn object_symmetry(&self) -> crate::geometry::ObjectSymmetry {
        let continuous = if self.full {
            vec![DVec3::X, DVec3::Y]
        } else {
            self.continuous
                .iter()
                .map(|a| DVec3::from_array(*a))
                .collect()
        };
        crate::geometry::ObjectSymmetry {
            discrete: self.discrete.iter().map(mat3_from_rows).collect(),
            continuous,
        }
    }

    /// Discrete rotations including the identity (first).
    pub fn discrete_rotations(&self) -> Vec<DMat3> {
        let mut v = vec![DMat3::IDENTITY];
        v.extend(self.discrete.iter().map(mat3_from_rows));
        v
    }

    /// Parses a BOP `models_info.json` entry (`symmetries_discrete`: list of 16-element
    /// row-major 4×4; `symmetries_continuous`: list of `{axis, offset}`). `what` names the source
    /// for errors.
    pub fn from_bop_info(info: &serde_json::Value, what: &str) -> Result<Self> {
        let mut sym = Symmetry::default();
        if let Some(list) = info.get("symmetries_discrete") {
            let list = list
                .as_array()
                .ok_or_else(|| Error::invalid(what, "symmetries_discrete is not a list"))?;
            for (k, m) in list.iter().enumerate() {
                let vals: Vec<f64> = m
                    .as_array()
                    .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                    .unwrap_or_default();
                if vals.len() != 16 {
                    return Err(Error::invalid(
                        what,
                        format!(
                            "symmetries_discrete[{k}] must have 16 numbers, has {}",
                            vals.len()
                        ),
                    ));
                }
                let r = [
                    [vals[0], vals[1], vals[2]],
                    [vals[4], vals[5], vals[6]],
                    [vals[8], vals[9], vals[10]],
                ];
                sym.discrete.push(r);
            }
        }
        if let Some(list) = info.get("symmetries_continuous") {
            let list = list
                .as_array()
                .ok_or_else(|| Error::invalid(what, "symmetries_continuous is not a list"))?;
            for (k, s) in list.iter().enumerate() {
                let axis: Vec<f64> = s
                    .get("axis")
                    .and_then(|a| a.as_array())
                    .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                    .unwrap_or_default();
                if axis.len() != 3 || axis.iter().all(|x| *x == 0.0) {
                    return Err(Error::invalid(
                        what,
                        format!("symmetries_continuous[{k}].axis must be a non-zero 3-vector"),
                    ));
                }
                sym.continuous.push([axis[0], axis[1], axis[2]]);
            }
        }
        Ok(sym)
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
                    .push(mat3_to_rows(&axis_angle(axis, std::f64::consts::PI))),
                "quarter" => {
                    for k in 1..4 {
                        sym.discrete.push(mat3_to_rows(&axis_angle(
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
    fn y_flip_of_y_symmetric_object_is_zero() {
        let g = DMat3::from_rotation_x(0.4) * DMat3::from_rotation_z(-1.1);
        let p = g * DMat3::from_rotation_y(std::f64::consts::PI);
        assert!(y_axis_error_deg(&p, &g) < 1e-6);
        assert!(Symmetry::y_continuous().rotation_error_deg(&p, &g) < 1e-6);
        assert!((rotation_error_deg(&p, &g) - 180.0).abs() < 1e-6);
    }

    #[test]
    fn discrete_z_flip_is_zero() {
        let sym = Symmetry {
            discrete: vec![mat3_to_rows(&DMat3::from_rotation_z(std::f64::consts::PI))],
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
            discrete: vec![mat3_to_rows(&DMat3::from_rotation_x(std::f64::consts::PI))],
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
