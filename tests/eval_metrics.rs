//! Metric tests against hand-computed cases and properties .
#![cfg(feature = "tools")]

use glam::{DMat3, DQuat, DVec3, EulerRot};
use proptest::prelude::*;
use unipose9d::geometry::Symmetry;
use unipose9d::geometry::{Pose9D, mat3_rows};
use unipose9d::tools::eval::ap::{ApAccumulator, ApGrid, FrameClass, ap_from_matches};
use unipose9d::tools::eval::iou::{IouMode, iou, iou_exact, iou_max_over_y_rotations};
use unipose9d::tools::eval::rotation::{rotation_error_deg, y_axis_error_deg};

fn cube(c: DVec3) -> Pose9D {
    Pose9D::new(DMat3::IDENTITY, c, DVec3::ONE)
}

#[test]
fn identical_boxes_iou_is_one() {
    let r = DMat3::from_euler(EulerRot::XYZ, 0.3, 1.0, -0.4);
    let b = Pose9D::new(r, DVec3::new(0.1, 0.2, 0.9), DVec3::new(0.1, 0.25, 0.07));
    assert!((iou_exact(&b, &b) - 1.0).abs() < 1e-12);
    assert!((iou(&b, &b, IouMode::NocsOfficial) - 1.0).abs() < 1e-12);
    assert!((iou(&b, &b, IouMode::CameraAabb) - 1.0).abs() < 1e-12);
}

#[test]
fn known_offsets() {
    // Unit cubes offset by 0.5 along x: intersection 0.5, union 1.5 → 1/3.
    let o = |x, y, z| iou_exact(&cube(DVec3::ZERO), &cube(DVec3::new(x, y, z)));
    assert!((o(0.5, 0.0, 0.0) - 1.0 / 3.0).abs() < 1e-12);
    // Offset (0.5, 0.5, 0): intersection 0.25, union 1.75 → 1/7.
    assert!((o(0.5, 0.5, 0.0) - 1.0 / 7.0).abs() < 1e-12);
    // Offset (0.5, 0.5, 0.5): 0.125 / 1.875 = 1/15.
    assert!((o(0.5, 0.5, 0.5) - 1.0 / 15.0).abs() < 1e-12);
}

#[test]
fn nocs_official_iou_is_not_a_box_iou() {
    // A unit cube against itself rotated 90° about y: geometrically the same box (IoU 1), but the
    // official NOCS formula pairs corners by index and reports less than 1.
    let a = cube(DVec3::new(0.0, 0.0, 1.0));
    let b = a.with_rotation(DMat3::from_rotation_y(std::f64::consts::FRAC_PI_2));
    assert!((iou_exact(&a, &b) - 1.0).abs() < 1e-9);
    assert!((iou(&a, &b, IouMode::CameraAabb) - 1.0).abs() < 1e-9);
    assert!(iou(&a, &b, IouMode::NocsOfficial) < 0.99);
}

#[test]
fn rotated_case_matches_monte_carlo() {
    // Jittered-stratified Monte-Carlo: one random point in each cell of a 150³ grid over a cube
    // holding both boxes.
    use rand_chacha::ChaCha8Rng;
    use rand_core::{Rng, SeedableRng};
    let a = Pose9D::new(
        DMat3::from_euler(EulerRot::ZYX, 0.4, 0.2, -0.3),
        DVec3::ZERO,
        DVec3::new(1.0, 0.6, 0.8),
    );
    let b = Pose9D::new(
        DMat3::from_euler(EulerRot::ZYX, -0.5, 0.7, 0.1),
        DVec3::new(0.2, -0.1, 0.15),
        DVec3::new(0.9, 0.9, 0.5),
    );
    let inside = |bx: &Pose9D, p: DVec3| {
        let l = bx.rotation.transpose() * (p - bx.translation);
        l.x.abs() <= bx.size.x / 2.0 && l.y.abs() <= bx.size.y / 2.0 && l.z.abs() <= bx.size.z / 2.0
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = 150usize;
    let (lo, hi) = (-1.2, 1.2);
    let h = (hi - lo) / n as f64;
    let (mut ia, mut ib, mut both) = (0usize, 0usize, 0usize);
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let mut u = || (rng.next_u32() as f64 + 0.5) / 4294967296.0;
                let p = DVec3::new(
                    lo + (i as f64 + u()) * h,
                    lo + (j as f64 + u()) * h,
                    lo + (k as f64 + u()) * h,
                );
                let (x, y) = (inside(&a, p), inside(&b, p));
                ia += x as usize;
                ib += y as usize;
                both += (x && y) as usize;
            }
        }
    }
    let mc = both as f64 / (ia + ib - both) as f64;
    let exact = iou_exact(&a, &b);
    let cell = h * h * h;
    assert!((ia as f64 * cell - a.volume()).abs() / a.volume() < 2e-3);
    assert!(
        (exact - mc).abs() < 2e-3,
        "exact {exact} vs Monte-Carlo {mc}"
    );
    assert!(exact > 0.2 && exact < 0.9, "{exact}");
}

#[test]
fn y_flip_of_symmetric_object_is_zero_degrees() {
    let g = DMat3::from_euler(EulerRot::XYZ, 0.2, -0.7, 0.5);
    let p = g * DMat3::from_rotation_y(std::f64::consts::PI);
    assert!(y_axis_error_deg(&p, &g) < 1e-6);
    assert!((rotation_error_deg(&p, &g) - 180.0).abs() < 1e-6);
    // Any angle about y, too.
    let p2 = g * DMat3::from_rotation_y(1.234);
    assert!(y_axis_error_deg(&p2, &g) < 1e-6);
    // A tilt of the y axis is measured.
    let p3 = g * DMat3::from_rotation_x(10f64.to_radians());
    assert!((y_axis_error_deg(&p3, &g) - 10.0).abs() < 1e-9);
}

#[test]
fn discrete_symmetry_box_180_about_z() {
    let sym = Symmetry {
        discrete: vec![mat3_rows(DMat3::from_rotation_z(std::f64::consts::PI))],
        ..Symmetry::default()
    };
    let g = DMat3::from_euler(EulerRot::XYZ, 1.0, 0.1, -0.3);
    let p = g * DMat3::from_rotation_z(std::f64::consts::PI);
    assert!(sym.rotation_error_deg(&p, &g) < 1e-6);
    // 170° about z is 10° from the flipped pose.
    let p2 = g * DMat3::from_rotation_z(170f64.to_radians());
    assert!((sym.rotation_error_deg(&p2, &g) - 10.0).abs() < 1e-6);
}

#[test]
fn nocs_symmetric_iou_recovers_y_rotation() {
    // A box with a square x–z section rotated 36° about y: the 20-step y search finds IoU 1.
    let g = Pose9D::new(
        DMat3::IDENTITY,
        DVec3::new(0.0, 0.0, 1.0),
        DVec3::new(0.2, 0.4, 0.2),
    );
    let p = g.with_rotation(DMat3::from_rotation_y(36f64.to_radians()));
    assert!(iou_exact(&p, &g) < 0.9);
    assert!((iou_max_over_y_rotations(&p, &g, IouMode::Exact, 20) - 1.0).abs() < 1e-9);
}

#[test]
fn ap_of_a_known_matching() {
    // Five predictions of one class over two frames, 4 GT.
    // Frame 1: GT a, b; preds (0.9 → a, IoU 0.8), (0.6 → b, IoU 0.3), (0.5 → a duplicate, 0.7).
    // Frame 2: GT c, d; preds (0.8 → c, IoU 0.9), (0.7 → nothing, 0.0).
    // At IoU 0.5: ranked 0.9 TP, 0.8 TP, 0.7 FP, 0.6 FP, 0.5 FP (a already taken).
    // Precisions 1, 1, 2/3, 1/2, 2/5; recalls 1/4, 1/2, 1/2, 1/2, 1/2 → AP = 1/2.
    // At IoU 0.25: 0.6 → b becomes TP: precisions 1, 1, 2/3, 3/4, 3/5; recalls ¼, ½, ½, ¾, ¾;
    // monotone precision 1, 1, ¾, ¾, ⅗ → AP = ¼ + ¼ + ¼·¾ = 11/16.
    let mut acc = ApAccumulator::new(ApGrid {
        iou: vec![0.25, 0.5],
        degrees: vec![360.0],
        shifts_cm: vec![100.0],
        iou_pose_threshold: None,
        pose_cells: None,
    });
    acc.add(
        "mug",
        FrameClass {
            scores: vec![0.9, 0.6, 0.5],
            iou: vec![vec![0.8, 0.0], vec![0.0, 0.3], vec![0.7, 0.0]],
            pose: vec![vec![(1.0, 1.0), (90.0, 50.0)]; 3],
            n_gt: 2,
        },
    );
    acc.add(
        "mug",
        FrameClass {
            scores: vec![0.8, 0.7],
            iou: vec![vec![0.9, 0.0], vec![0.0, 0.0]],
            pose: vec![vec![(1.0, 1.0), (90.0, 50.0)]; 2],
            n_gt: 2,
        },
    );
    let res = acc.finish();
    let m = &res["mug"];
    assert!((m.iou_ap[1] - 0.5).abs() < 1e-12, "{:?}", m.iou_ap);
    assert!((m.iou_ap[0] - 11.0 / 16.0).abs() < 1e-12, "{:?}", m.iou_ap);
    assert_eq!(m.n_gt, 4);
    assert_eq!(m.n_pred, 5);
    // Direct form of the same ranking.
    let ap = ap_from_matches(
        &[true, true, false, false, false],
        &[0.9, 0.8, 0.7, 0.6, 0.5],
        4,
    );
    assert!((ap - 0.5).abs() < 1e-12);
}

fn arb_rot() -> impl Strategy<Value = DMat3> {
    (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0).prop_filter_map(
        "zero quaternion",
        |(a, b, c, d)| {
            let q = DQuat::from_xyzw(a, b, c, d);
            (q.length() > 0.1).then(|| DMat3::from_quat(q.normalize()))
        },
    )
}

fn arb_box() -> impl Strategy<Value = Pose9D> {
    (
        arb_rot(),
        (-0.3f64..0.3, -0.3f64..0.3, -0.3f64..0.3),
        (0.05f64..0.6, 0.05f64..0.6, 0.05f64..0.6),
    )
        .prop_map(|(r, c, s)| Pose9D::new(r, DVec3::new(c.0, c.1, c.2), DVec3::new(s.0, s.1, s.2)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn iou_symmetric_and_bounded(a in arb_box(), b in arb_box()) {
        let ab = iou_exact(&a, &b);
        let ba = iou_exact(&b, &a);
        prop_assert!((0.0..=1.0).contains(&ab));
        prop_assert!((ab - ba).abs() < 1e-9, "{} vs {}", ab, ba);
        prop_assert!(ab <= a.volume().min(b.volume()) / a.volume().max(b.volume()) + 1e-9);
    }

    #[test]
    fn iou_invariant_to_common_rigid_transform(a in arb_box(), b in arb_box(), r in arb_rot(),
        t in (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0)) {
        let t = DVec3::new(t.0, t.1, t.2);
        let move_box = |x: &Pose9D| Pose9D::new(r * x.rotation, r * x.translation + t, x.size);
        let before = iou_exact(&a, &b);
        let after = iou_exact(&move_box(&a), &move_box(&b));
        prop_assert!((before - after).abs() < 1e-9, "{} vs {}", before, after);
    }

    #[test]
    fn iou_of_inner_scaled_box_is_volume_ratio(a in arb_box(), k in 0.05f64..1.0) {
        let inner = Pose9D::new(a.rotation, a.translation, a.size * k);
        let got = iou_exact(&a, &inner);
        prop_assert!((got - k * k * k).abs() < 1e-9, "{} vs {}", got, k * k * k);
    }

    #[test]
    fn y_symmetric_error_is_y_axis_angle(p in arb_rot(), g in arb_rot()) {
        let sym = Symmetry { continuous: vec![[0.0, 1.0, 0.0]], ..Symmetry::default() };
        let e = sym.rotation_error_deg(&p, &g);
        prop_assert!(e <= rotation_error_deg(&p, &g) + 1e-9);
        prop_assert!((e - y_axis_error_deg(&p, &g)).abs() < 1e-9);
        let (e2, _) = sym.closest(&p, &g);
        prop_assert!((e2 - e).abs() < 1e-6, "{} vs {}", e2, e);
    }
}

#[test]
fn official_nocs_iou_of_half_overlapping_cubes_is_zero() {
    // Unit cubes at z = 1 and z = 1.5 (identity rotation): the true IoU is 1/3, but corner
    // (+, +, −) of the first cube is (0.5, 0.5, 0.5), whose coordinate span is 0, so the official
    // formula's "volume" of box 1 and its intersection are 0 and it reports IoU 0.
    let a = cube(DVec3::new(0.0, 0.0, 1.0));
    let b = cube(DVec3::new(0.0, 0.0, 1.5));
    assert!((iou_exact(&a, &b) - 1.0 / 3.0).abs() < 1e-12);
    assert!((iou(&a, &b, IouMode::CameraAabb) - 1.0 / 3.0).abs() < 1e-12);
    assert_eq!(iou(&a, &b, IouMode::NocsOfficial), 0.0);
}

#[test]
fn pose_ap_only_counts_iou_matched_pairs_like_nocs() {
    // GT 0 is detected (IoU 0.8, 2°, 1 cm); GT 1 only by a prediction with IoU 0.05 and 20°.
    let frame = FrameClass {
        scores: vec![0.9, 0.5],
        iou: vec![vec![0.8, 0.0], vec![0.0, 0.05]],
        pose: vec![
            vec![(2.0, 1.0), (90.0, 50.0)],
            vec![(90.0, 50.0), (20.0, 1.0)],
        ],
        n_gt: 2,
    };
    let grid = |restrict: Option<f64>| ApGrid {
        iou: vec![0.1],
        degrees: vec![5.0, 360.0],
        shifts_cm: vec![2.0, 100.0],
        iou_pose_threshold: restrict,
        pose_cells: None,
    };
    let run = |restrict| {
        let mut acc = ApAccumulator::new(grid(restrict));
        acc.add("can", frame.clone());
        acc.finish()["can"].clone()
    };
    // Restricted to IoU-0.1 matches (NOCS): only GT 0 and prediction 0 remain → AP 1 at 5°2 cm.
    assert_eq!(run(Some(0.1)).pose_ap[0][0], 1.0);
    // All pairs: TP then FP over 2 GT → AP 1/2.
    assert_eq!(run(None).pose_ap[0][0], 0.5);
    // Any rotation and translation: both match in the unrestricted case.
    assert_eq!(run(None).pose_ap[1][1], 1.0);
}
