//! Kabsch (rigid) and Umeyama (similarity) alignment of corresponding point sets, the solver
//! inside RANSAC-Umeyama (paper §3.4, Algorithm 1; CONVENTIONS §8 "Kabsch without scale (SVD, det fix)").
//!
//! * [`kabsch`] / [`umeyama`] — the reference path: f64, weighted centroids and cross-covariance,
//!   faer SVD, reflection fix `D = diag(1, 1, sign det(U Vᵀ))` (Umeyama 1991).
//! * [`horn_rotation`] / [`kabsch_fast`] — the RANSAC fast path: the same optimal proper rotation
//!   from Horn's quaternion form (largest eigenvector of a symmetric 4×4, cyclic Jacobi), no
//!   allocation, no error path (degenerate input gives *a* rotation, never NaN). Property-tested
//!   against faer in `tests/geometry_props.rs`, benchmarked in `benches/ransac.rs`.

use faer::Mat;
use glam::{DMat3, DVec3};

use super::Point3;
use crate::{Error, Result};

/// A rigid transform `dst ≈ rotation · src + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Proper rotation.
    pub rotation: DMat3,
    /// Translation.
    pub translation: DVec3,
}

/// A similarity transform `dst ≈ scale · rotation · src + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Proper rotation.
    pub rotation: DMat3,
    /// Translation.
    pub translation: DVec3,
    /// Uniform scale (> 0).
    pub scale: f64,
}

/// Weighted centroids and cross-covariance `H = Σ wᵢ (dstᵢ − μ_d)(srcᵢ − μ_s)ᵀ / Σ w` (plus the
/// source variance `Σ wᵢ ‖srcᵢ − μ_s‖² / Σ w`), after validating the inputs.
struct Moments {
    mu_src: DVec3,
    mu_dst: DVec3,
    cov: DMat3,
    var_src: f64,
}

fn moments<P: Point3>(src: &[P], dst: &[P], weights: Option<&[f64]>) -> Result<Moments> {
    if src.len() != dst.len() {
        return Err(Error::ShapeMismatch {
            message: format!(
                "alignment: {} source points but {} target points",
                src.len(),
                dst.len()
            ),
        });
    }
    if let Some(w) = weights {
        if w.len() != src.len() {
            return Err(Error::ShapeMismatch {
                message: format!("alignment: {} points but {} weights", src.len(), w.len()),
            });
        }
        if let Some(i) = w.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "alignment weights".into(),
                index: i,
            });
        }
        if let Some(i) = w.iter().position(|v| *v < 0.0) {
            return Err(Error::invalid(
                "alignment weights",
                format!("weight {i} is negative ({})", w[i]),
            ));
        }
    }
    let weight = |i: usize| weights.map_or(1.0, |w| w[i]);
    let mut total = 0.0;
    let mut mu_src = DVec3::ZERO;
    let mut mu_dst = DVec3::ZERO;
    let mut used = 0usize;
    for i in 0..src.len() {
        let (s, d) = (src[i].to_dvec3(), dst[i].to_dvec3());
        if !s.is_finite() {
            return Err(Error::NonFinite {
                what: "alignment source points".into(),
                index: i,
            });
        }
        if !d.is_finite() {
            return Err(Error::NonFinite {
                what: "alignment target points".into(),
                index: i,
            });
        }
        let w = weight(i);
        if w > 0.0 {
            used += 1;
        }
        total += w;
        mu_src += w * s;
        mu_dst += w * d;
    }
    if used < 2 || total <= 0.0 {
        return Err(Error::TooFew {
            what: "weighted correspondences for alignment",
            found: used,
            needed: 2,
        });
    }
    mu_src /= total;
    mu_dst /= total;
    let mut cov = DMat3::ZERO;
    let mut var_src = 0.0;
    for i in 0..src.len() {
        let w = weight(i);
        let a = src[i].to_dvec3() - mu_src;
        let b = dst[i].to_dvec3() - mu_dst;
        // cov += w · b aᵀ  (column j of b aᵀ is b · a_j)
        cov.x_axis += (w * a.x) * b;
        cov.y_axis += (w * a.y) * b;
        cov.z_axis += (w * a.z) * b;
        var_src += w * a.length_squared();
    }
    Ok(Moments {
        mu_src,
        mu_dst,
        cov: cov * (1.0 / total),
        var_src: var_src / total,
    })
}

/// faer SVD of a 3×3 matrix: `(U, singular values (descending), V)`.
fn svd3(m: DMat3) -> Result<(DMat3, [f64; 3], DMat3)> {
    let a = Mat::<f64>::from_fn(3, 3, |i, j| m.col(j)[i]);
    let svd = a.svd().map_err(|e| Error::Degenerate {
        message: format!("3×3 SVD did not converge: {e:?}"),
    })?;
    let (u, v, s) = (svd.U(), svd.V(), svd.S().column_vector());
    let to_glam = |x: faer::MatRef<'_, f64>| {
        DMat3::from_cols(
            DVec3::new(x[(0, 0)], x[(1, 0)], x[(2, 0)]),
            DVec3::new(x[(0, 1)], x[(1, 1)], x[(2, 1)]),
            DVec3::new(x[(0, 2)], x[(1, 2)], x[(2, 2)]),
        )
    };
    Ok((to_glam(u), [s[0], s[1], s[2]], to_glam(v)))
}

/// Optimal proper rotation `R = U D Vᵀ` maximizing `tr(Rᵀ m)` (the rotation factor of the polar
/// decomposition, with the reflection fix), plus the singular values of `m`, via faer.
pub fn polar_rotation(m: DMat3) -> Result<(DMat3, [f64; 3])> {
    let (u, s, v) = svd3(m)?;
    let d = (u * v.transpose()).determinant().signum();
    let ud = DMat3::from_cols(u.x_axis, u.y_axis, u.z_axis * d);
    Ok((ud * v.transpose(), s))
}

fn check_rank(s: [f64; 3], what: &str) -> Result<()> {
    if s[0].is_nan() || s[0] <= 0.0 || s[1] <= 1e-12 * s[0] {
        return Err(Error::Degenerate {
            message: format!(
                "{what}: the points are coincident or collinear (singular values {s:?}), so the rotation is undetermined"
            ),
        });
    }
    Ok(())
}

/// Rigid Kabsch alignment: the proper rotation and translation minimizing
/// `Σ wᵢ ‖R srcᵢ + t − dstᵢ‖²` (weights default to 1), f64, faer SVD with the reflection fix.
///
/// # Errors
/// [`Error::ShapeMismatch`] for unequal lengths, [`Error::NonFinite`] for NaN/inf,
/// [`Error::InvalidInput`] for negative weights, [`Error::TooFew`] for fewer than 2 points of
/// positive weight, [`Error::Degenerate`] if the centred points are collinear (rank < 2).
pub fn kabsch<P: Point3>(src: &[P], dst: &[P], weights: Option<&[f64]>) -> Result<Rigid> {
    let m = moments(src, dst, weights)?;
    let (rotation, s) = polar_rotation(m.cov)?;
    check_rank(s, "Kabsch")?;
    Ok(Rigid {
        rotation,
        translation: m.mu_dst - rotation * m.mu_src,
    })
}

/// Umeyama similarity alignment: rotation, translation and uniform scale minimizing
/// `Σ wᵢ ‖c R srcᵢ + t − dstᵢ‖²`, f64, faer SVD with the reflection fix.
///
/// # Errors
/// As [`kabsch`].
pub fn umeyama<P: Point3>(src: &[P], dst: &[P], weights: Option<&[f64]>) -> Result<Similarity> {
    let m = moments(src, dst, weights)?;
    let (u, s, v) = svd3(m.cov)?;
    check_rank(s, "Umeyama")?;
    let d = (u * v.transpose()).determinant().signum();
    let ud = DMat3::from_cols(u.x_axis, u.y_axis, u.z_axis * d);
    let rotation = ud * v.transpose();
    let scale = (s[0] + s[1] + d * s[2]) / m.var_src;
    Ok(Similarity {
        rotation,
        translation: m.mu_dst - scale * (rotation * m.mu_src),
        scale,
    })
}

/// Optimal proper rotation for a cross-covariance `cov = Σ bᵢ aᵢᵀ` (target `b`, source `a`,
/// both centred), by Horn's method: the unit quaternion is the eigenvector of the largest
/// eigenvalue of a symmetric 4×4 built from `cov`, found by cyclic Jacobi in f64.
///
/// Same rotation as [`polar_rotation`] whenever that is unique (property-tested). Never fails:
/// for a zero or degenerate `cov` it returns one of the optimal rotations.
pub fn horn_rotation(cov: &DMat3) -> DMat3 {
    // s[i][j] = Σ a_i b_j = cov[j][i]  (cov row j, column i)
    let s = |i: usize, j: usize| cov.col(i)[j];
    let (sxx, sxy, sxz) = (s(0, 0), s(0, 1), s(0, 2));
    let (syx, syy, syz) = (s(1, 0), s(1, 1), s(1, 2));
    let (szx, szy, szz) = (s(2, 0), s(2, 1), s(2, 2));
    let mut a = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let mut v = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    jacobi4(&mut a, &mut v);
    let mut k = 0;
    for i in 1..4 {
        if a[i][i] > a[k][k] {
            k = i;
        }
    }
    let (w, x, y, z) = (v[0][k], v[1][k], v[2][k], v[3][k]);
    let n2 = w * w + x * x + y * y + z * z;
    let inv = if n2 > 0.0 { 1.0 / n2 } else { 1.0 };
    DMat3::from_cols(
        DVec3::new(
            (w * w + x * x - y * y - z * z) * inv,
            2.0 * (x * y + w * z) * inv,
            2.0 * (x * z - w * y) * inv,
        ),
        DVec3::new(
            2.0 * (x * y - w * z) * inv,
            (w * w - x * x + y * y - z * z) * inv,
            2.0 * (y * z + w * x) * inv,
        ),
        DVec3::new(
            2.0 * (x * z + w * y) * inv,
            2.0 * (y * z - w * x) * inv,
            (w * w - x * x - y * y + z * z) * inv,
        ),
    )
}

/// Cyclic Jacobi eigen-decomposition of a symmetric 4×4 in place: on return `a` is (nearly)
/// diagonal with the eigenvalues and the columns of `v` are the eigenvectors.
#[inline]
#[allow(clippy::needless_range_loop)] // ok: rows p and q are updated together
fn jacobi4(a: &mut [[f64; 4]; 4], v: &mut [[f64; 4]; 4]) {
    const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let scale: f64 = a
        .iter()
        .flat_map(|r| r.iter())
        .map(|x| x * x)
        .sum::<f64>()
        .max(f64::MIN_POSITIVE);
    for _sweep in 0..16 {
        let off: f64 = PAIRS.iter().map(|&(p, q)| a[p][q] * a[p][q]).sum();
        if off <= 1e-32 * scale {
            break;
        }
        for &(p, q) in &PAIRS {
            let apq = a[p][q];
            if apq == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with J the rotation in the (p, q) plane.
            for k in 0..4 {
                let akp = a[k][p];
                let akq = a[k][q];
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..4 {
                let apk = a[p][k];
                let aqk = a[q][k];
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            a[p][q] = 0.0;
            a[q][p] = 0.0;
            for row in v.iter_mut() {
                let vkp = row[p];
                let vkq = row[q];
                row[p] = c * vkp - s * vkq;
                row[q] = s * vkp + c * vkq;
            }
        }
    }
}

/// Unweighted rigid Kabsch on a handful of correspondences via [`horn_rotation`] (the RANSAC
/// minimal-sample fit). No validation and no allocation; callers pass finite points.
pub fn kabsch_fast(src: &[DVec3], dst: &[DVec3]) -> Rigid {
    let n = src.len().min(dst.len());
    if n == 0 {
        return Rigid {
            rotation: DMat3::IDENTITY,
            translation: DVec3::ZERO,
        };
    }
    let inv = 1.0 / n as f64;
    let mu_s = src[..n].iter().copied().sum::<DVec3>() * inv;
    let mu_d = dst[..n].iter().copied().sum::<DVec3>() * inv;
    let mut cov = DMat3::ZERO;
    for i in 0..n {
        let a = src[i] - mu_s;
        let b = dst[i] - mu_d;
        cov.x_axis += a.x * b;
        cov.y_axis += a.y * b;
        cov.z_axis += a.z * b;
    }
    let rotation = horn_rotation(&cov);
    Rigid {
        rotation,
        translation: mu_d - rotation * mu_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn cloud() -> Vec<[f64; 3]> {
        vec![
            [0.1, 0.0, 0.0],
            [0.0, 0.2, 0.0],
            [0.0, 0.0, 0.3],
            [0.1, 0.1, 0.1],
            [-0.2, 0.05, 0.1],
        ]
    }

    fn transformed(r: DMat3, t: DVec3, c: f64) -> Vec<[f64; 3]> {
        cloud()
            .iter()
            .map(|p| (c * (r * DVec3::from_array(*p)) + t).to_array())
            .collect()
    }

    #[test]
    fn kabsch_and_umeyama_exact() {
        let r = DMat3::from_quat(DQuat::from_axis_angle(
            DVec3::new(0.3, -1.0, 0.2).normalize(),
            2.5,
        ));
        let t = DVec3::new(0.5, -0.1, 2.0);
        let dst = transformed(r, t, 1.0);
        let k = kabsch(&cloud(), &dst, None).unwrap();
        assert!((k.rotation - r).abs_diff_eq(DMat3::ZERO, 1e-12));
        assert!((k.translation - t).length() < 1e-12);
        let dst = transformed(r, t, 3.7);
        let u = umeyama(&cloud(), &dst, Some(&[1.0, 2.0, 0.5, 1.0, 3.0])).unwrap();
        assert!((u.scale - 3.7).abs() < 1e-12);
        assert!((u.rotation - r).abs_diff_eq(DMat3::ZERO, 1e-12));
        let fast = kabsch_fast(
            &cloud()
                .iter()
                .map(|p| DVec3::from_array(*p))
                .collect::<Vec<_>>(),
            &transformed(r, t, 1.0)
                .iter()
                .map(|p| DVec3::from_array(*p))
                .collect::<Vec<_>>(),
        );
        assert!((fast.rotation - r).abs_diff_eq(DMat3::ZERO, 1e-12));
    }

    #[test]
    fn reflection_is_fixed() {
        // Mirror image: the best *proper* rotation must have det +1.
        let src = cloud();
        let dst: Vec<[f64; 3]> = src.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        let k = kabsch(&src, &dst, None).unwrap();
        assert!((k.rotation.determinant() - 1.0).abs() < 1e-12);
        let fast = kabsch_fast(
            &src.iter()
                .map(|p| DVec3::from_array(*p))
                .collect::<Vec<_>>(),
            &dst.iter()
                .map(|p| DVec3::from_array(*p))
                .collect::<Vec<_>>(),
        );
        assert!((fast.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let a = cloud();
        assert!(matches!(
            kabsch(&a, &a[..3], None),
            Err(Error::ShapeMismatch { .. })
        ));
        let mut b = a.clone();
        b[2][1] = f64::NAN;
        assert!(matches!(
            kabsch(&a, &b, None),
            Err(Error::NonFinite { index: 2, .. })
        ));
        assert!(matches!(
            kabsch(&a[..1], &a[..1], None),
            Err(Error::TooFew { .. })
        ));
        let line: Vec<[f64; 3]> = (0..4).map(|i| [i as f64, 0.0, 0.0]).collect();
        assert!(matches!(
            kabsch(&line, &line, None),
            Err(Error::Degenerate { .. })
        ));
        assert!(matches!(
            kabsch(&a, &a, Some(&[1.0, -1.0, 1.0, 1.0, 1.0])),
            Err(Error::InvalidInput { .. })
        ));
        // zero covariance in the fast path: a rotation, no NaN
        let z = [DVec3::ZERO; 4];
        let f = kabsch_fast(&z, &z);
        assert!(f.rotation.is_finite() && (f.rotation.determinant() - 1.0).abs() < 1e-12);
    }
}
