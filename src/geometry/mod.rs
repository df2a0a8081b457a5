//! Geometry core: 9D poses, Kabsch/Umeyama, pairwise scale calibration and N-hop RANSAC
//! (paper §3.4 and supplement Algorithm 1; CONVENTIONS §1, §8, §9).
//!
//! The entry points are [`solve_pairs`] (seeded RANSAC draws) and [`solve_pairs_replay`]
//! (explicit hypothesis draws, for conformance). They take per-pair observed camera-frame points
//! `p_i1, p_i2`, predicted NOCS `x̂_i1, x̂_i2` and per-pair metric sizes `ŝ` ([`PairInput`]),
//! calibrate a scale per pair ([`calibrate_pairs`], CONVENTIONS §8), run N-hop RANSAC-Kabsch with the
//! adaptive threshold of Algorithm 1 ([`RansacConfig`]) and return a [`PoseSolution`] holding
//! `camera_from_object` as a [`Pose9D`].
//!
//! Module map: [`pose`] (the 9D pose and its conversions), [`mod@kabsch`] (faer reference and Horn
//! fast path), [`calibration`] (CONVENTIONS §8 per-pair γ), [`ransac`] (one hop: batched SoA scoring),
//! [`nhop`] (Algorithm 1), [`hypotheses`] (ranked distinct poses from the scored hops,
//! [`solve_pairs_hypotheses`]), [`symmetry`] (object symmetries and symmetry-aware rotation errors),
//! [`confidence`] (per-object signals and the calibrated confidence model stored with the weights).

pub mod calibration;
pub mod confidence;
pub mod hypotheses;
pub mod kabsch;
pub mod nhop;
pub mod pose;
pub mod ransac;
pub mod symmetry;
pub mod synthetic;

pub use calibration::{CalibratedPairs, PairInput, calibrate_pairs};
pub use confidence::{ConfidenceModel, ConfidenceSignals};
pub use hypotheses::{HypothesisConfig, PoseHypothesis};
pub use kabsch::{Rigid, Similarity, horn_rotation, kabsch, kabsch_fast, umeyama};
pub use nhop::{
    HopReport, PoseSolution, draw_hypotheses, solve_calibrated_replay,
    solve_calibrated_replay_hypotheses, solve_pairs, solve_pairs_hypotheses, solve_pairs_replay,
    solve_pairs_replay_hypotheses,
};
pub use pose::{NocsNormalization, NocsRt, Pose9D, mat3_from_rows, mat3_rows, rotation_angle};
pub use ransac::RansacConfig;
pub use symmetry::Symmetry;

use glam::{DVec3, Vec3};

/// A 3D point the geometry functions accept: `[f64; 3]`, `[f32; 3]`, `glam::DVec3` or
/// `glam::Vec3`. Everything is converted to f64 on entry.
pub trait Point3: Copy {
    /// The point in f64.
    fn to_dvec3(self) -> DVec3;
}

impl Point3 for [f64; 3] {
    #[inline]
    fn to_dvec3(self) -> DVec3 {
        DVec3::from_array(self)
    }
}

impl Point3 for [f32; 3] {
    #[inline]
    fn to_dvec3(self) -> DVec3 {
        DVec3::new(self[0] as f64, self[1] as f64, self[2] as f64)
    }
}

impl Point3 for DVec3 {
    #[inline]
    fn to_dvec3(self) -> DVec3 {
        self
    }
}

impl Point3 for Vec3 {
    #[inline]
    fn to_dvec3(self) -> DVec3 {
        self.as_dvec3()
    }
}
