//! Property tests of the geometry core (CONVENTIONS §8, §9): exact recovery, Horn fast path = faer
//! Kabsch, conversions, determinism across thread counts, typed errors instead of panics, and the
//! seeded accuracy criterion (rotation < 2°, translation < 2% of the size in ≥ 99% of 1000 trials
//! per outlier setting).

use glam::{DMat3, DVec3};
use proptest::prelude::*;
use unipose9d::Error;
use unipose9d::geometry::kabsch::polar_rotation;
use unipose9d::geometry::synthetic::{
    SyntheticSpec, accuracy_summary, gaussian, generate, random_rotation,
};
use unipose9d::geometry::{
    NocsNormalization, PairInput, Pose9D, RansacConfig, draw_hypotheses, horn_rotation, kabsch,
    kabsch_fast, solve_pairs, solve_pairs_replay, umeyama,
};
use unipose9d::rng::seeded;

fn cloud(seed: u64, n: usize, scale: f64) -> Vec<DVec3> {
    let mut rng = seeded(seed);
    (0..n)
        .map(|_| DVec3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)) * scale)
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Noise-free pairs without outliers give the pose to 1e-9 (rotation angle in rad,
    /// translation in m relative to 1 m) and the size exactly (mean of equal sizes).
    #[test]
    fn noise_free_recovers_pose_to_1e9(seed in any::<u64>(), pairs in 16usize..300) {
        let spec = SyntheticSpec { pairs, points: 256, outlier_ratio: 0.0, noise: 0.0, ..SyntheticSpec::default() };
        let mut rng = seeded(seed);
        let s = generate(&mut rng, &spec);
        let sol = solve_pairs(&s.input(), &RansacConfig::default(), &mut rng).unwrap();
        let p = sol.camera_from_object;
        prop_assert!(p.rotation_error(&s.truth) < 1e-9, "rot {}", p.rotation_error(&s.truth));
        prop_assert!(p.translation_error(&s.truth) < 1e-9, "trans {}", p.translation_error(&s.truth));
        prop_assert!((p.size - s.truth.size).length() < 1e-12);
        prop_assert_eq!(sol.inliers, sol.kept_pairs);
        prop_assert!(!sol.weak);
    }

    /// Horn's quaternion fast path gives the same rotation as the faer SVD Kabsch.
    #[test]
    fn horn_matches_faer(seed in any::<u64>(), n in 3usize..40, noise in 0.0f64..0.5) {
        let src = cloud(seed, n, 0.3);
        let mut rng = seeded(seed ^ 0x9e37_79b9);
        let r = random_rotation(&mut rng);
        let dst: Vec<DVec3> = src.iter()
            .map(|a| r * *a + DVec3::new(1.0, -2.0, 0.5)
                + noise * DVec3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng)))
            .collect();
        let mu_s = src.iter().copied().sum::<DVec3>() / n as f64;
        let mu_d = dst.iter().copied().sum::<DVec3>() / n as f64;
        let mut cov = DMat3::ZERO;
        for (a, b) in src.iter().zip(&dst) {
            let (a, b) = (*a - mu_s, *b - mu_d);
            cov.x_axis += a.x * b; cov.y_axis += a.y * b; cov.z_axis += a.z * b;
        }
        let (reference, s) = polar_rotation(cov).unwrap();
        // the optimal rotation is unique (and well conditioned) when s1 + sign·s2 is not tiny
        let d = cov.determinant().signum();
        prop_assume!(s[1] + d * s[2] > 1e-6 * s[0]);
        let fast = horn_rotation(&cov);
        let diff = (fast - reference).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
        prop_assert!(diff < 1e-7 * s[0] / (s[1] + d * s[2]), "diff {diff} s {s:?}");
        prop_assert!((fast.determinant() - 1.0).abs() < 1e-12);
        let k = kabsch(&src, &dst, None).unwrap();
        let f = kabsch_fast(&src, &dst);
        prop_assert!((k.translation - f.translation).length() < 1e-6 * (1.0 + diff.max(1.0)));
    }

    /// Umeyama recovers an exact similarity; a zero-weight point may be anything.
    #[test]
    fn umeyama_weighted_exact(seed in any::<u64>(), scale in 0.01f64..100.0) {
        let src = cloud(seed, 12, 1.0);
        let mut rng = seeded(seed.wrapping_add(1));
        let r = random_rotation(&mut rng);
        let t = DVec3::new(0.3, 2.0, -1.0);
        let mut dst: Vec<DVec3> = src.iter().map(|a| scale * (r * *a) + t).collect();
        dst[5] = DVec3::new(1e3, -7.0, 4.0);
        let mut w = vec![1.0; 12];
        w[5] = 0.0;
        w[2] = 3.5;
        let u = umeyama(&src, &dst, Some(&w)).unwrap();
        prop_assert!((u.scale / scale - 1.0).abs() < 1e-10);
        prop_assert!((u.rotation - r).abs_diff_eq(DMat3::ZERO, 1e-10));
        prop_assert!((u.translation - t).length() < 1e-9 * (1.0 + scale));
    }

    /// Quaternion, 4×4 and NOCS RT conversions round-trip.
    #[test]
    fn pose_conversions_roundtrip(seed in any::<u64>()) {
        let mut rng = seeded(seed);
        let r = random_rotation(&mut rng);
        let t = DVec3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng));
        let size = DVec3::new(0.02 + gaussian(&mut rng).abs(), 0.05, 0.3 + gaussian(&mut rng).abs());
        let p = Pose9D::new(r, t, size);
        let q = Pose9D::from_quaternion_wxyz(p.quaternion_wxyz(), t, size).unwrap();
        prop_assert!(q.rotation_error(&p) < 1e-12);
        let m = Pose9D::from_matrix4(p.matrix4(), size).unwrap();
        prop_assert!(m.rotation_error(&p) < 1e-12 && m.translation == t);
        for norm in [NocsNormalization::Diagonal, NocsNormalization::LongestSide] {
            let n = p.to_nocs_rt(norm);
            let b = Pose9D::from_nocs_rt(&n.rt, n.scales).unwrap();
            prop_assert!(b.rotation_error(&p) < 1e-12);
            prop_assert!((b.size - size).length() < 1e-12 * size.length());
        }
        let json: Pose9D = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        prop_assert!(json.rotation.abs_diff_eq(p.rotation, 1e-15) && json.translation.abs_diff_eq(t, 1e-15));
    }

    /// Any input — NaN, inf, zeros, huge values, wrong lengths — gives Ok or a typed error,
    /// never a panic.
    #[test]
    fn never_panics(vals in proptest::collection::vec(
        prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(0.0), Just(1e300), -1.0f64..1.0],
        0..60), cut in 0usize..4) {
        let pts: Vec<[f64; 3]> = vals.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let n = pts.len();
        let short = &pts[..n.saturating_sub(cut % 2)];
        let input = PairInput { points_1: &pts, points_2: &pts[..], nocs_1: short, nocs_2: &pts, sizes: &pts };
        let config = RansacConfig { hypotheses: 8, ..RansacConfig::default() };
        let _ = solve_pairs(&input, &config, &mut seeded(cut as u64));
        let draws = vec![vec![[0usize, 1usize]; 8]; 3];
        let _ = solve_pairs_replay(&input, &config, &draws);
    }
}

#[test]
fn typed_errors() {
    let a = [[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.0]];
    let x = [[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.2, 0.0]];
    let b = [[0.1, 0.0, 1.0], [0.0, 0.1, 1.0], [0.0, 0.0, 1.1]];
    let y = [[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.2]];
    let s = [[0.2, 0.2, 0.2]; 3];
    let ok = PairInput {
        points_1: &a,
        points_2: &b,
        nocs_1: &x,
        nocs_2: &y,
        sizes: &s,
    };
    let cfg = RansacConfig::default();
    let mut rng = seeded(0);
    assert!(solve_pairs(&ok, &cfg, &mut rng).is_ok());
    let one = PairInput {
        points_1: &a[..1],
        points_2: &b[..1],
        nocs_1: &x[..1],
        nocs_2: &y[..1],
        sizes: &s[..1],
    };
    assert!(matches!(
        solve_pairs(&one, &cfg, &mut rng),
        Err(Error::TooFew {
            found: 1,
            needed: 2,
            ..
        })
    ));
    let short = PairInput {
        nocs_2: &y[..2],
        ..ok
    };
    assert!(matches!(
        solve_pairs(&short, &cfg, &mut rng),
        Err(Error::ShapeMismatch { .. })
    ));
    let mut nan = y;
    nan[2][0] = f64::NAN;
    let bad = PairInput { nocs_2: &nan, ..ok };
    assert!(matches!(
        solve_pairs(&bad, &cfg, &mut rng),
        Err(Error::NonFinite { index: 2, .. })
    ));
    // every NOCS difference zero → degenerate
    let zero = PairInput { nocs_2: &x, ..ok };
    assert!(matches!(
        solve_pairs(&zero, &cfg, &mut rng),
        Err(Error::Degenerate { .. })
    ));
    // collinear NOCS (all on the x axis) → degenerate
    let lx = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.3, 0.0, 0.0]];
    let ly = [[0.2, 0.0, 0.0], [0.4, 0.0, 0.0], [-0.1, 0.0, 0.0]];
    let line = PairInput {
        nocs_1: &lx,
        nocs_2: &ly,
        ..ok
    };
    assert!(matches!(
        solve_pairs(&line, &cfg, &mut rng),
        Err(Error::Degenerate { .. })
    ));
    // only one usable pair
    let x1 = [[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.2, 0.0]];
    let y1 = [[0.2, 0.0, 0.0], [0.2, 0.0, 0.0], [0.0, 0.2, 0.0]];
    let single = PairInput {
        nocs_1: &x1,
        nocs_2: &y1,
        ..ok
    };
    assert!(matches!(
        solve_pairs(&single, &cfg, &mut rng),
        Err(Error::TooFew { found: 1, .. })
    ));
    // zero sizes without a tau0 override → degenerate; with one → fine
    let zs = [[0.0; 3]; 3];
    let zsize = PairInput { sizes: &zs, ..ok };
    assert!(matches!(
        solve_pairs(&zsize, &cfg, &mut rng),
        Err(Error::Degenerate { .. })
    ));
    let cfg_t = RansacConfig {
        tau0: Some(0.05),
        ..cfg.clone()
    };
    assert!(solve_pairs(&zsize, &cfg_t, &mut rng).is_ok());
    // replay shape / index checks
    let draws = vec![vec![[0, 1]; 512]; 2];
    assert!(matches!(
        solve_pairs_replay(&ok, &cfg, &draws),
        Err(Error::ShapeMismatch { .. })
    ));
    let draws = vec![vec![[0, 3]; 512]; 3];
    assert!(matches!(
        solve_pairs_replay(&ok, &cfg, &draws),
        Err(Error::InvalidInput { .. })
    ));
    let draws = vec![vec![[1, 1]; 512]; 3];
    assert!(matches!(
        solve_pairs_replay(&ok, &cfg, &draws),
        Err(Error::InvalidInput { .. })
    ));
}

#[test]
fn weak_result_is_flagged_not_hidden() {
    // all pairs outliers: only chance support; the ratio is reported as measured
    let spec = SyntheticSpec {
        pairs: 400,
        outlier_ratio: 1.0,
        ..SyntheticSpec::default()
    };
    let mut rng = seeded(3);
    let s = generate(&mut rng, &spec);
    let sol = solve_pairs(&s.input(), &RansacConfig::default(), &mut rng).unwrap();
    assert_eq!(sol.weak, sol.inlier_ratio < 0.1);
    assert!(sol.inlier_ratio < 0.3, "{}", sol.inlier_ratio);
    // a threshold nothing can meet: no inliers in any hop → weak, pose from all kept pairs
    let cfg = RansacConfig {
        tau0: Some(1e-12),
        relax_factor: 1.0001,
        ..RansacConfig::default()
    };
    let sol = solve_pairs(&s.input(), &cfg, &mut rng).unwrap();
    assert!(sol.weak);
    assert_eq!(sol.best_hop, None);
    assert_eq!(sol.inliers, 0);
    assert!(sol.inlier_mask.iter().all(|m| !m));
    assert!(sol.camera_from_object.rotation.is_finite());
    assert_eq!(sol.hops.len(), 3);
}

#[test]
fn replay_of_drawn_hypotheses_equals_seeded_solve_and_hops_follow_algorithm1() {
    let spec = SyntheticSpec {
        pairs: 1000,
        outlier_ratio: 0.5,
        ..SyntheticSpec::default()
    };
    let mut rng = seeded(42);
    let s = generate(&mut rng, &spec);
    let cfg = RansacConfig::default();
    let mut r1 = rng.clone();
    let sol = solve_pairs(&s.input(), &cfg, &mut r1).unwrap();
    let draws = draw_hypotheses(&mut rng, sol.kept_pairs, &cfg);
    assert_eq!(draws.len(), 3);
    assert!(draws.iter().all(|h| h.len() == 512));
    let replay = solve_pairs_replay(&s.input(), &cfg, &draws).unwrap();
    assert_eq!(sol, replay);
    // Algorithm 1: τ0 = 0.1 · median ‖ŝ‖∞; supported hops tighten to 0.05 · mean over inliers
    let longest = s.truth.size.max_element();
    assert!((sol.hops[0].tau - 0.1 * longest).abs() < 1e-12);
    for h in 1..3 {
        let prev = sol.hops[h - 1];
        let expect = if prev.inliers as f64 >= 0.1 * sol.kept_pairs as f64 {
            0.05 * longest
        } else {
            1.5 * prev.tau
        };
        assert!((sol.hops[h].tau - expect).abs() < 1e-12);
    }
    let best = sol.hops.iter().map(|h| h.inliers).max().unwrap();
    assert_eq!(sol.inliers, best);
    assert_eq!(sol.hops[sol.best_hop.unwrap()].inliers, best);
    assert_eq!(sol.inlier_mask.iter().filter(|m| **m).count(), best);
}

#[test]
fn bit_identical_for_one_and_two_threads() {
    let spec = SyntheticSpec {
        pairs: 2048,
        outlier_ratio: 0.6,
        ..SyntheticSpec::default()
    };
    let mut rng = seeded(9);
    let s = generate(&mut rng, &spec);
    let solve_on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            solve_pairs(&s.input(), &RansacConfig::default(), &mut rng.clone()).unwrap()
        })
    };
    let one = solve_on(1);
    let two = solve_on(2);
    let four = solve_on(4);
    let bits = |p: &Pose9D| {
        p.rotation
            .to_cols_array()
            .iter()
            .chain(&p.translation.to_array())
            .chain(&p.size.to_array())
            .map(|x| x.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&one.camera_from_object), bits(&two.camera_from_object));
    assert_eq!(one, two);
    assert_eq!(one, four);
}

/// The accuracy criterion: for 0/30/60/80% outlier pairs and 2% point noise, rotation < 2° and
/// translation < 2% of the size in ≥ 99% of 1000 seeded trials per setting (seeds as in
/// `examples/accuracy_table.rs`, which prints the full table). Uses T = 256 pairs to keep the
/// dev-profile test short; the example reports T = 2048 too. Objects have aspect ratios up to
/// 5:1 (`SyntheticSpec::min_aspect`); see the example for the independent-sides variant.
#[test]
fn accuracy_at_least_99_percent_of_1000_trials() {
    for (k, ratio) in [0.0, 0.3, 0.6, 0.8].into_iter().enumerate() {
        let spec = SyntheticSpec {
            pairs: 512,
            outlier_ratio: ratio,
            ..SyntheticSpec::default()
        };
        let s = accuracy_summary(1_000_000 * k as u64, 1000, &spec, &RansacConfig::default());
        eprintln!("{s:?}");
        assert!(s.failures <= 10, "{ratio}: {s:?}");
    }
}
