//! 3D IoU of two oriented boxes (paper §4 "Metrics and baselines"; CONVENTIONS §1 box convention).
//!
//! A box is the object's tight box, held as a [`Pose9D`] (the one pose/box type): centre `t`
//! (metres, camera frame), orientation `R` (`camera_from_object`) and full extents `s` (metres)
//! along the object axes, so its corners are `R · (±s_x/2, ±s_y/2, ±s_z/2) + t`
//! ([`Pose9D::corners`]).
//!
//! Three IoU definitions are offered, selected by [`IouMode`]:
//! - [`IouMode::Exact`] (default): the true volume IoU of the two oriented boxes. Box A is clipped
//!   by the six half-spaces of box B (convex polyhedron clipping, f64); the intersection volume is
//!   summed from the clipped faces.
//! - [`IouMode::NocsOfficial`]: what the official NOCS evaluation (`compute_3d_iou_new` /
//!   `asymmetric_3d_iou` in `hughw19/NOCS_CVPR2019/utils.py`, copied by most REAL275 papers)
//!   computes. It reduces each 3×8 corner matrix with `amax/amin(axis=0)`, i.e. over the three
//!   *coordinates of each corner*, giving two 8-vectors per box, and multiplies eight "overlaps".
//!   This is not a box IoU at all (see `docs/EVAL.md`), but published REAL275/HouseCat6D IoU
//!   numbers use it.
//! - [`IouMode::CameraAabb`]: the evident intent of that code (`axis=1`, used by e.g. Wild6D): the
//!   IoU of the two boxes' axis-aligned bounding boxes in the camera frame.

use glam::{DMat3, DVec3};

use crate::geometry::Pose9D;
use serde::{Deserialize, Serialize};

/// Which IoU definition to use (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IouMode {
    /// True oriented-box volume IoU.
    #[default]
    Exact,
    /// The official NOCS evaluation code (`amax(axis=0)` over the 3×8 corner matrix).
    NocsOfficial,
    /// IoU of the camera-frame axis-aligned bounding boxes (`amax(axis=1)`).
    CameraAabb,
}

/// The six faces as quads with consistently ordered vertices.
fn faces(b: &Pose9D) -> Vec<Vec<DVec3>> {
    let c = b.corners();
    // Indices into `corners()`: x = +: 0,1,4,5; y = +: 0,1,2,3; z = +: 0,2,4,6.
    const QUADS: [[usize; 4]; 6] = [
        [0, 1, 5, 4], // +x
        [2, 3, 7, 6], // -x
        [0, 1, 3, 2], // +y
        [4, 5, 7, 6], // -y
        [0, 2, 6, 4], // +z
        [1, 3, 7, 5], // -z
    ];
    QUADS
        .iter()
        .map(|q| q.iter().map(|&i| c[i]).collect())
        .collect()
}

/// The six half-spaces `n·x <= d` whose intersection is the box.
fn half_spaces(b: &Pose9D) -> [(DVec3, f64); 6] {
    let mut out = [(DVec3::ZERO, 0.0); 6];
    for k in 0..3 {
        let n = b.rotation.col(k);
        let c = n.dot(b.translation);
        let h = 0.5 * b.size[k].abs();
        out[2 * k] = (n, c + h);
        out[2 * k + 1] = (-n, -c + h);
    }
    out
}

/// IoU of two boxes under `mode`.
pub fn iou(a: &Pose9D, b: &Pose9D, mode: IouMode) -> f64 {
    match mode {
        IouMode::Exact => iou_exact(a, b),
        IouMode::NocsOfficial => iou_nocs_official(a, b),
        IouMode::CameraAabb => iou_camera_aabb(a, b),
    }
}

/// Exact volume of the intersection of two oriented boxes (m³).
pub fn intersection_volume(a: &Pose9D, b: &Pose9D) -> f64 {
    if a.volume() <= 0.0 || b.volume() <= 0.0 {
        return 0.0;
    }
    // Quick reject by bounding spheres.
    let ra = 0.5 * a.size.length();
    let rb = 0.5 * b.size.length();
    if (a.translation - b.translation).length() > ra + rb {
        return 0.0;
    }
    let scale =
        1.0 + a.translation.abs().max_element() + b.translation.abs().max_element() + ra + rb;
    let eps = 1e-12 * scale;
    let mut faces = faces(a);
    for (n, d) in half_spaces(b) {
        faces = clip_polyhedron(faces, n, d, eps);
        if faces.is_empty() {
            return 0.0;
        }
    }
    polyhedron_volume(&faces)
}

/// True oriented-box IoU, in [0, 1].
pub fn iou_exact(a: &Pose9D, b: &Pose9D) -> f64 {
    let inter = intersection_volume(a, b);
    let union = a.volume() + b.volume() - inter;
    if union <= 0.0 || !union.is_finite() {
        return 0.0;
    }
    (inter / union).clamp(0.0, 1.0)
}

/// The official NOCS `asymmetric_3d_iou`: per-corner max/min over the three coordinates
/// (`np.amax(bbox_3d, axis=0)` on a 3×8 matrix), eight-dimensional "overlap".
pub fn iou_nocs_official(a: &Pose9D, b: &Pose9D) -> f64 {
    let ca = a.corners();
    let cb = b.corners();
    let mut inter = 1.0;
    let mut vol_a = 1.0;
    let mut vol_b = 1.0;
    let mut disjoint = false;
    for j in 0..8 {
        let (max1, min1) = (ca[j].max_element(), ca[j].min_element());
        let (max2, min2) = (cb[j].max_element(), cb[j].min_element());
        let ov = max1.min(max2) - min1.max(min2);
        if ov < 0.0 {
            disjoint = true;
        }
        inter *= ov;
        vol_a *= max1 - min1;
        vol_b *= max2 - min2;
    }
    if disjoint {
        inter = 0.0;
    }
    let union = vol_a + vol_b - inter;
    if union <= 0.0 || !union.is_finite() {
        return 0.0;
    }
    inter / union
}

/// IoU of the camera-frame axis-aligned bounding boxes of the two boxes.
pub fn iou_camera_aabb(a: &Pose9D, b: &Pose9D) -> f64 {
    let bounds = |bx: &Pose9D| {
        let c = bx.corners();
        let mut lo = c[0];
        let mut hi = c[0];
        for p in &c[1..] {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        (lo, hi)
    };
    let (lo1, hi1) = bounds(a);
    let (lo2, hi2) = bounds(b);
    let ov = hi1.min(hi2) - lo1.max(lo2);
    let inter = if ov.min_element() < 0.0 {
        0.0
    } else {
        ov.x * ov.y * ov.z
    };
    let e1 = hi1 - lo1;
    let e2 = hi2 - lo2;
    let union = e1.x * e1.y * e1.z + e2.x * e2.y * e2.z - inter;
    if union <= 0.0 || !union.is_finite() {
        return 0.0;
    }
    inter / union
}

/// Rotation by `theta` (radians) about the object y axis, as NOCS' `y_rotation_matrix`.
pub fn y_rotation(theta: f64) -> DMat3 {
    let (s, c) = theta.sin_cos();
    // Rows [c 0 s; 0 1 0; -s 0 c], written as columns.
    DMat3::from_cols(
        DVec3::new(c, 0.0, -s),
        DVec3::new(0.0, 1.0, 0.0),
        DVec3::new(s, 0.0, c),
    )
}

/// The NOCS handling of y-symmetric classes: the maximum IoU over `n` rotations of the
/// *prediction* about its own y axis (`RT_1 @ y_rotation(2πi/n)`, i = 0..n; the official code
/// uses n = 20).
pub fn iou_max_over_y_rotations(pred: &Pose9D, gt: &Pose9D, mode: IouMode, n: usize) -> f64 {
    let mut best = 0.0f64;
    for i in 0..n.max(1) {
        let th = 2.0 * std::f64::consts::PI * i as f64 / n.max(1) as f64;
        let p = pred.with_rotation(pred.rotation * y_rotation(th));
        best = best.max(iou(&p, gt, mode));
    }
    best
}

/// Clips a convex polyhedron (list of planar faces) to the half-space `n·x <= d`.
fn clip_polyhedron(faces: Vec<Vec<DVec3>>, n: DVec3, d: f64, eps: f64) -> Vec<Vec<DVec3>> {
    let mut any_out = false;
    let mut any_in = false;
    for f in &faces {
        for p in f {
            let s = n.dot(*p) - d;
            if s > eps {
                any_out = true;
            }
            if s < -eps {
                any_in = true;
            }
        }
    }
    if !any_out {
        return faces;
    }
    if !any_in {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(faces.len() + 1);
    let mut cap: Vec<DVec3> = Vec::new();
    for f in faces {
        let m = f.len();
        let mut poly = Vec::with_capacity(m + 2);
        for i in 0..m {
            let p = f[i];
            let q = f[(i + 1) % m];
            let sp = n.dot(p) - d;
            let sq = n.dot(q) - d;
            let p_in = sp <= eps;
            let q_in = sq <= eps;
            if p_in && sp.abs() <= eps {
                cap.push(p);
            }
            if p_in != q_in {
                let t = sp / (sp - sq);
                let x = p + (q - p) * t;
                cap.push(x);
                poly.push(x);
            }
            if q_in {
                poly.push(q);
            }
        }
        if poly.len() >= 3 {
            out.push(poly);
        }
    }
    // Cap polygon: unique points on the plane, ordered by angle around their centroid.
    let tol = 1e3 * eps;
    let mut pts: Vec<DVec3> = Vec::new();
    for p in cap {
        if !pts.iter().any(|q| (*q - p).length() <= tol) {
            pts.push(p);
        }
    }
    if pts.len() >= 3 {
        let c = pts.iter().copied().sum::<DVec3>() / pts.len() as f64;
        let u = n.any_orthonormal_vector();
        let v = n.cross(u);
        pts.sort_by(|a, b| {
            let aa = (*a - c).dot(v).atan2((*a - c).dot(u));
            let ab = (*b - c).dot(v).atan2((*b - c).dot(u));
            aa.total_cmp(&ab)
        });
        out.push(pts);
    }
    out
}

/// Volume of a closed convex polyhedron given by ordered planar faces.
fn polyhedron_volume(faces: &[Vec<DVec3>]) -> f64 {
    let mut count = 0usize;
    let mut c = DVec3::ZERO;
    for f in faces {
        for p in f {
            c += *p;
            count += 1;
        }
    }
    if count == 0 {
        return 0.0;
    }
    c /= count as f64;
    let mut vol = 0.0;
    for f in faces {
        let m = f.len();
        let mut area = DVec3::ZERO;
        for i in 0..m {
            area += f[i].cross(f[(i + 1) % m]);
        }
        area *= 0.5;
        vol += area.dot(f[0] - c).abs() / 3.0;
    }
    vol
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_cube(center: DVec3) -> Pose9D {
        Pose9D::new(DMat3::IDENTITY, center, DVec3::ONE)
    }

    #[test]
    fn identical_boxes_have_iou_one() {
        let a = unit_cube(DVec3::new(0.1, -0.2, 1.0));
        for mode in [IouMode::Exact, IouMode::NocsOfficial, IouMode::CameraAabb] {
            assert!((iou(&a, &a, mode) - 1.0).abs() < 1e-12, "{mode:?}");
        }
    }

    #[test]
    fn half_offset_cubes() {
        let a = unit_cube(DVec3::ZERO);
        let b = unit_cube(DVec3::new(0.5, 0.0, 0.0));
        assert!((iou_exact(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
        assert!((iou_camera_aabb(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn disjoint_and_touching() {
        let a = unit_cube(DVec3::ZERO);
        assert_eq!(iou_exact(&a, &unit_cube(DVec3::new(3.0, 0.0, 0.0))), 0.0);
        assert!(iou_exact(&a, &unit_cube(DVec3::new(1.0, 0.0, 0.0))) < 1e-9);
    }

    #[test]
    fn rotated_45_square_prism() {
        // A unit cube and the same cube rotated 45° about z: the intersection is a regular
        // octagon prism of area 2(√2 − 1) (side 1 square ∩ its 45° rotation).
        let a = unit_cube(DVec3::ZERO);
        let r = DMat3::from_rotation_z(std::f64::consts::FRAC_PI_4);
        let b = a.with_rotation(r);
        let inter = 2.0 * (2.0f64.sqrt() - 1.0);
        let expected = inter / (2.0 - inter);
        assert!((iou_exact(&a, &b) - expected).abs() < 1e-12);
    }
}
