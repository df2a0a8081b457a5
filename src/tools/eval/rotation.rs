//! Rotation and translation errors of the protocols (paper §4 "Metrics and baselines").
//!
//! - [`rotation_error_deg`] and [`Symmetry`] live in [`crate::geometry::symmetry`] (one symmetry
//!   type for the generator, the dataset readers and the evaluator); they are re-exported here.
//! - [`y_axis_error_deg`]: the NOCS protocol for bottle, bowl, can (and mug with its handle not
//!   visible): the angle between the two y axes, `∠(R_p ŷ, R_g ŷ)`. This equals the minimum
//!   geodesic angle over all rotations of the ground truth about its y axis.
//! - [`translation_error_m`]: Euclidean distance of the box centres (metres; reports use cm).

use glam::{DMat3, DVec3};

pub use crate::geometry::symmetry::{
    SPHERE_DISCRETE_COUNT, Symmetry, axis_angle, rotation_error_deg, vector_angle_deg,
};

/// NOCS y-symmetric error: the angle between the predicted and ground-truth y axes, degrees.
pub fn y_axis_error_deg(r_pred: &DMat3, r_gt: &DMat3) -> f64 {
    vector_angle_deg(r_pred.col(1), r_gt.col(1))
}

/// Distance between two centres, metres.
pub fn translation_error_m(t_pred: DVec3, t_gt: DVec3) -> f64 {
    (t_pred - t_gt).length()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn y_flip_of_y_symmetric_object_is_zero() {
        let g = DMat3::from_rotation_x(0.4) * DMat3::from_rotation_z(-1.1);
        let p = g * DMat3::from_rotation_y(std::f64::consts::PI);
        assert!(y_axis_error_deg(&p, &g) < 1e-6);
        assert!((rotation_error_deg(&p, &g) - 180.0).abs() < 1e-6);
        let q = g * DMat3::from_rotation_x(0.25);
        assert!((y_axis_error_deg(&q, &g) - 0.25f64.to_degrees()).abs() < 1e-9);
    }
}
