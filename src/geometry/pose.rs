//! [`Pose9D`]: a 9D object pose — rotation, translation and metric box size — mapping object to
//! camera (`p_cam = R p_obj + t`, CONVENTIONS §1), with conversions to the forms other tools use:
//! unit quaternions, 4×4 rigid transforms, and the NOCS / PACE evaluation form "RT with a uniform
//! scale + normalized scales" (paper §3.4 output; CONVENTIONS §1 conventions).

use glam::{DMat3, DMat4, DQuat, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// A 9D pose `camera_from_object`: `p_cam = rotation · p_obj + translation`, plus the metric
/// extents `size` of the object's tight box along the object axes (metres).
///
/// Serialized as `{"rotation": [[..3], [..3], [..3]] (row-major), "translation": [x, y, z],
/// "size": [sx, sy, sz]}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(into = "Pose9DJson", from = "Pose9DJson")]
pub struct Pose9D {
    /// Rotation object → camera (proper orthonormal).
    pub rotation: DMat3,
    /// Translation of the object origin (box centre) in the camera frame, metres.
    pub translation: DVec3,
    /// Full metric extents of the tight box along the object axes, metres.
    pub size: DVec3,
}

/// Which normalization the NOCS-style "uniform scale + normalized scales" form uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NocsNormalization {
    /// The NOCS paper / `nocs` evaluation code and PACE: the box diagonal is 1, so
    /// `scale = ‖size‖₂` and `scales = size / ‖size‖₂`.
    #[default]
    Diagonal,
    /// This engine's NOCS space (CONVENTIONS §1): the longest side is 1, so `scale = max(size)`.
    LongestSide,
}

/// NOCS / PACE evaluation form of a pose: `rt = [scale·R  t; 0 0 0 1]` (row-major 4×4) and
/// `scales` such that the metric box is `scale · scales`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NocsRt {
    /// Row-major 4×4 similarity transform `[scale·R t; 0 1]`.
    pub rt: [[f64; 4]; 4],
    /// Normalized box extents (`size / scale`).
    pub scales: [f64; 3],
    /// The uniform scale folded into `rt`.
    pub scale: f64,
}

impl Pose9D {
    /// Builds a pose from its parts.
    pub fn new(rotation: DMat3, translation: DVec3, size: DVec3) -> Self {
        Self {
            rotation,
            translation,
            size,
        }
    }

    /// The identity pose with the given size.
    pub fn identity(size: DVec3) -> Self {
        Self::new(DMat3::IDENTITY, DVec3::ZERO, size)
    }

    /// Maps a point from the object frame to the camera frame.
    pub fn transform_point(&self, p_obj: DVec3) -> DVec3 {
        self.rotation * p_obj + self.translation
    }

    /// Rotation as a unit quaternion (glam order x, y, z, w).
    pub fn quaternion(&self) -> DQuat {
        DQuat::from_mat3(&self.rotation).normalize()
    }

    /// Rotation as a unit quaternion `[w, x, y, z]` with `w ≥ 0`.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        let q = self.quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        [s * q.w, s * q.x, s * q.y, s * q.z]
    }

    /// Builds a pose from a quaternion `[w, x, y, z]` (normalized here), translation and size.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] if the quaternion is zero or not finite.
    pub fn from_quaternion_wxyz(q: [f64; 4], translation: DVec3, size: DVec3) -> Result<Self> {
        let v = DVec4::new(q[1], q[2], q[3], q[0]);
        let n = v.length();
        if !n.is_finite() || n < 1e-12 {
            return Err(Error::invalid(
                "quaternion",
                format!("{q:?} has no direction (norm {n})"),
            ));
        }
        let v = v / n;
        let quat = DQuat::from_xyzw(v.x, v.y, v.z, v.w);
        Ok(Self::new(DMat3::from_quat(quat), translation, size))
    }

    /// The rigid 4×4 transform `[R t; 0 1]` (size not included).
    pub fn matrix4(&self) -> DMat4 {
        DMat4::from_cols(
            self.rotation.x_axis.extend(0.0),
            self.rotation.y_axis.extend(0.0),
            self.rotation.z_axis.extend(0.0),
            self.translation.extend(1.0),
        )
    }

    /// The rigid 4×4 transform as row-major nested arrays.
    pub fn matrix4_rows(&self) -> [[f64; 4]; 4] {
        let m = self.matrix4();
        std::array::from_fn(|i| std::array::from_fn(|j| m.col(j)[i]))
    }

    /// Builds a pose from a rigid 4×4 transform `[R t; 0 1]` and a size. The rotation block is
    /// projected onto SO(3) (nearest rotation), so slightly non-orthonormal input is accepted.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] if the matrix is not finite or its rotation block is singular.
    pub fn from_matrix4(m: DMat4, size: DVec3) -> Result<Self> {
        let r = DMat3::from_cols(
            m.x_axis.truncate(),
            m.y_axis.truncate(),
            m.z_axis.truncate(),
        );
        let rotation = nearest_rotation(r)?;
        Ok(Self::new(rotation, m.w_axis.truncate(), size))
    }

    /// The NOCS / PACE evaluation form `(RT with uniform scale, normalized scales)`.
    pub fn to_nocs_rt(&self, normalization: NocsNormalization) -> NocsRt {
        let scale = match normalization {
            NocsNormalization::Diagonal => self.size.length(),
            NocsNormalization::LongestSide => self.size.max_element(),
        };
        let inv = if scale > 0.0 { 1.0 / scale } else { 0.0 };
        let sr = self.rotation * scale;
        let mut rt = [[0.0; 4]; 4];
        for (i, row) in rt.iter_mut().enumerate().take(3) {
            for (j, v) in row.iter_mut().enumerate().take(3) {
                *v = sr.col(j)[i];
            }
            row[3] = self.translation[i];
        }
        rt[3][3] = 1.0;
        NocsRt {
            rt,
            scales: (self.size * inv).to_array(),
            scale,
        }
    }

    /// Inverse of [`Pose9D::to_nocs_rt`]: the uniform scale is the cube root of the determinant
    /// of the 3×3 block, the rotation the nearest rotation to the block over that scale, and
    /// `size = scale · scales`. Works for either normalization.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] if `rt` is not finite or its 3×3 block is singular or reflecting.
    pub fn from_nocs_rt(rt: &[[f64; 4]; 4], scales: [f64; 3]) -> Result<Self> {
        let block = DMat3::from_cols(
            DVec3::new(rt[0][0], rt[1][0], rt[2][0]),
            DVec3::new(rt[0][1], rt[1][1], rt[2][1]),
            DVec3::new(rt[0][2], rt[1][2], rt[2][2]),
        );
        let det = block.determinant();
        if !det.is_finite() || det <= 0.0 {
            return Err(Error::invalid(
                "NOCS RT",
                format!(
                    "3×3 block has determinant {det}; expected a positive scale times a rotation"
                ),
            ));
        }
        let scale = det.cbrt();
        let rotation = nearest_rotation(block * (1.0 / scale))?;
        let t = DVec3::new(rt[0][3], rt[1][3], rt[2][3]);
        Ok(Self::new(rotation, t, DVec3::from_array(scales) * scale))
    }

    /// The pose as an oriented box: the eight corners `R · (±s_x/2, ±s_y/2, ±s_z/2) + t` in the
    /// camera frame, in the order of NOCS' `get_3d_bbox` (sign patterns of x, y, z:
    /// `+++, ++-, -++, -+-, +-+, +--, --+, ---`).
    pub fn corners(&self) -> [DVec3; 8] {
        const SIGNS: [[f64; 3]; 8] = [
            [1.0, 1.0, 1.0],
            [1.0, 1.0, -1.0],
            [-1.0, 1.0, 1.0],
            [-1.0, 1.0, -1.0],
            [1.0, -1.0, 1.0],
            [1.0, -1.0, -1.0],
            [-1.0, -1.0, 1.0],
            [-1.0, -1.0, -1.0],
        ];
        let h = self.size * 0.5;
        SIGNS.map(|s| {
            self.rotation * DVec3::new(s[0] * h.x, s[1] * h.y, s[2] * h.z) + self.translation
        })
    }

    /// Box volume `|s_x s_y s_z|`, m³.
    pub fn volume(&self) -> f64 {
        self.size.x.abs() * self.size.y.abs() * self.size.z.abs()
    }

    /// The same box with another orientation (symmetry handling).
    pub fn with_rotation(&self, rotation: DMat3) -> Self {
        Self { rotation, ..*self }
    }

    /// Rotation as row-major nested arrays.
    pub fn rotation_rows(&self) -> [[f64; 3]; 3] {
        mat3_rows(self.rotation)
    }

    /// Geodesic angle between two rotations, radians in `[0, π]`.
    pub fn rotation_error(&self, other: &Pose9D) -> f64 {
        rotation_angle(self.rotation.transpose() * other.rotation)
    }

    /// Euclidean distance between the two translations, metres.
    pub fn translation_error(&self, other: &Pose9D) -> f64 {
        (self.translation - other.translation).length()
    }
}

/// Row-major nested arrays of a glam (column-major) matrix.
pub fn mat3_rows(m: DMat3) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| m.col(j)[i]))
}

/// A glam matrix from row-major nested arrays.
pub fn mat3_from_rows(rows: [[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(rows[0][0], rows[1][0], rows[2][0]),
        DVec3::new(rows[0][1], rows[1][1], rows[2][1]),
        DVec3::new(rows[0][2], rows[1][2], rows[2][2]),
    )
}

/// Rotation angle of a rotation matrix, radians in `[0, π]` (robust near 0 and π).
pub fn rotation_angle(r: DMat3) -> f64 {
    // atan2(‖skew‖, trace − 1) is accurate over the whole range, unlike acos.
    let s = DVec3::new(
        r.y_axis.z - r.z_axis.y,
        r.z_axis.x - r.x_axis.z,
        r.x_axis.y - r.y_axis.x,
    )
    .length();
    let c = r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0;
    s.atan2(c)
}

/// Nearest rotation (Frobenius) to a 3×3 matrix, via the faer SVD with the det fix.
fn nearest_rotation(m: DMat3) -> Result<DMat3> {
    if !m.is_finite() {
        return Err(Error::invalid("rotation", "matrix is not finite"));
    }
    let (rotation, singular) = super::kabsch::polar_rotation(m)?;
    if singular[1] < 1e-12 * singular[0].max(1e-300) {
        return Err(Error::invalid("rotation", "matrix has rank < 2"));
    }
    Ok(rotation)
}

/// JSON form of [`Pose9D`] (row-major rotation).
#[derive(Serialize, Deserialize)]
struct Pose9DJson {
    rotation: [[f64; 3]; 3],
    translation: [f64; 3],
    size: [f64; 3],
}

impl From<Pose9D> for Pose9DJson {
    fn from(p: Pose9D) -> Self {
        Self {
            rotation: mat3_rows(p.rotation),
            translation: p.translation.to_array(),
            size: p.size.to_array(),
        }
    }
}

impl From<Pose9DJson> for Pose9D {
    fn from(p: Pose9DJson) -> Self {
        Pose9D::new(
            mat3_from_rows(p.rotation),
            DVec3::from_array(p.translation),
            DVec3::from_array(p.size),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Pose9D {
        let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 2.1);
        Pose9D::new(
            DMat3::from_quat(q),
            DVec3::new(0.1, -0.2, 1.3),
            DVec3::new(0.3, 0.1, 0.2),
        )
    }

    #[test]
    fn quaternion_roundtrip() {
        let p = sample();
        let q = p.quaternion_wxyz();
        assert!(q[0] >= 0.0);
        let back = Pose9D::from_quaternion_wxyz(q, p.translation, p.size).unwrap();
        assert!(p.rotation_error(&back) < 1e-12);
        assert!(Pose9D::from_quaternion_wxyz([0.0; 4], p.translation, p.size).is_err());
    }

    #[test]
    fn matrix4_roundtrip() {
        let p = sample();
        let m = p.matrix4();
        let rows = p.matrix4_rows();
        assert_eq!(rows[0][3], 0.1);
        assert_eq!(rows[3], [0.0, 0.0, 0.0, 1.0]);
        let back = Pose9D::from_matrix4(m, p.size).unwrap();
        assert!(p.rotation_error(&back) < 1e-12);
        assert_eq!(back.translation, p.translation);
        let x = DVec3::new(0.01, 0.02, -0.03);
        assert!((m.transform_point3(x) - p.transform_point(x)).length() < 1e-15);
    }

    #[test]
    fn nocs_rt_roundtrip_both_normalizations() {
        let p = sample();
        for norm in [NocsNormalization::Diagonal, NocsNormalization::LongestSide] {
            let n = p.to_nocs_rt(norm);
            let back = Pose9D::from_nocs_rt(&n.rt, n.scales).unwrap();
            assert!(p.rotation_error(&back) < 1e-12);
            assert!((back.size - p.size).length() < 1e-12);
            assert!((back.translation - p.translation).length() < 1e-15);
        }
        let d = p.to_nocs_rt(NocsNormalization::Diagonal);
        let norm: f64 = d.scales.iter().map(|s| s * s).sum::<f64>();
        assert!((norm - 1.0).abs() < 1e-12);
        let l = p.to_nocs_rt(NocsNormalization::LongestSide);
        assert!((l.scales[0] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn json_is_row_major() {
        let p = Pose9D::new(
            mat3_from_rows([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
            DVec3::X,
            DVec3::ONE,
        );
        let j = serde_json::to_value(p).unwrap();
        assert_eq!(j["rotation"][0][1], -1.0);
        let back: Pose9D = serde_json::from_value(j).unwrap();
        assert_eq!(back, p);
        // rotating x by 90° about z gives y
        assert!((p.rotation * DVec3::X - DVec3::Y).length() < 1e-15);
    }

    #[test]
    fn rotation_angle_range() {
        assert_eq!(rotation_angle(DMat3::IDENTITY), 0.0);
        let r = DMat3::from_axis_angle(DVec3::Z, std::f64::consts::PI);
        assert!((rotation_angle(r) - std::f64::consts::PI).abs() < 1e-12);
        let r = DMat3::from_axis_angle(DVec3::Y, 1e-8);
        assert!((rotation_angle(r) - 1e-8).abs() < 1e-20);
    }
}
