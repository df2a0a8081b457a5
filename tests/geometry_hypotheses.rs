//! Property tests of the ranked pose hypotheses (`unipose9d::geometry::hypotheses`): two planted
//! consensus sets over the same observed points (a front/back flip and a random second pose) are
//! both recovered and ranked by size, the weights follow the sets' shares and sum to 1, the first
//! hypothesis is bit for bit the plain N-hop solution, a known symmetry merges equivalent
//! hypotheses, and a single planted set yields no spurious alternatives.

use glam::{DMat3, DVec3};
use proptest::prelude::*;
use unipose9d::geometry::synthetic::{SyntheticSpec, generate, random_rotation, uniform};
use unipose9d::geometry::{
    HypothesisConfig, RansacConfig, Symmetry, solve_pairs, solve_pairs_hypotheses,
};
use unipose9d::rng::seeded;

/// A noisy box problem whose pairs are split into a set that sees the true pose `A`, a set that
/// sees `B = A·Sᵀ` (NOCS rotated by `S` about the box centre: the same observed points) and
/// random-NOCS outliers. Returns the problem and `R_B`.
fn planted(
    seed: u64,
    share_b: f64,
    outliers: f64,
    s: DMat3,
) -> (unipose9d::geometry::synthetic::SyntheticPairs, DMat3) {
    let spec = SyntheticSpec {
        pairs: 2048,
        points: 1024,
        outlier_ratio: outliers,
        noise: 0.005,
        max_translation: 2.0,
        min_size: 0.05,
        max_size: 1.0,
        // Near-cubic boxes, so a rotated NOCS set still fits the box the sizes describe.
        min_aspect: 0.8,
    };
    let mut rng = seeded(seed);
    let mut p = generate(&mut rng, &spec);
    let n_b = (share_b * spec.pairs as f64).round() as usize;
    let mut moved = 0;
    for i in 0..spec.pairs {
        if moved == n_b {
            break;
        }
        if p.outlier[i] || uniform(&mut rng) < 0.3 {
            continue;
        }
        let x1 = s * DVec3::from_array(p.nocs_1[i]);
        let x2 = s * DVec3::from_array(p.nocs_2[i]);
        p.nocs_1[i] = x1.to_array();
        p.nocs_2[i] = x2.to_array();
        moved += 1;
    }
    let r_b = p.truth.rotation * s.transpose();
    (p, r_b)
}

fn deg(a: &DMat3, b: &DMat3) -> f64 {
    unipose9d::geometry::hypotheses::rotation_distance_deg(a, b, None)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// A 55 % / 30 % split (15 % outliers) with a 180° flip about the object y axis: the top
    /// hypothesis is pose A, the second pose B (both within 2°), the inlier counts are ranked
    /// A > B, the weights sum to 1 and are within 0.1 of the planted shares among the two.
    #[test]
    fn flip_sets_are_both_recovered_and_ranked(seed in any::<u64>()) {
        let s = DMat3::from_axis_angle(DVec3::Y, std::f64::consts::PI);
        let (p, r_b) = planted(seed, 0.30, 0.15, s);
        let cfg = RansacConfig::default();
        let (sol, hyps) = solve_pairs_hypotheses(&p.input(), &cfg, &HypothesisConfig::default(), 4, None, &mut seeded(seed ^ 1)).unwrap();
        prop_assert!(hyps.len() >= 2, "{} hypotheses", hyps.len());
        let (a, b) = (&hyps[0], &hyps[1]);
        prop_assert_eq!(a.camera_from_object, sol.camera_from_object);
        prop_assert!(deg(&a.camera_from_object.rotation, &p.truth.rotation) < 2.0);
        prop_assert!(deg(&b.camera_from_object.rotation, &r_b) < 2.0,
            "second hypothesis {:.1}° from B", deg(&b.camera_from_object.rotation, &r_b));
        prop_assert!(a.inliers > b.inliers);
        prop_assert!(hyps[1..].windows(2).all(|w| w[0].inliers >= w[1].inliers));
        let total: usize = hyps.iter().map(|h| h.inliers).sum();
        for h in &hyps {
            prop_assert!((h.weight - h.inliers as f64 / total as f64).abs() < 1e-12);
        }
        let sum: f64 = hyps.iter().map(|h| h.weight).sum();
        prop_assert!((sum - 1.0).abs() < 1e-12);
        let share_a = a.weight / (a.weight + b.weight);
        prop_assert!((share_a - 0.55 / 0.85).abs() < 0.1, "share {share_a}");
    }

    /// Any second pose (a random rotation of the NOCS, 35 % of the pairs against 50 %) is found as
    /// the second hypothesis; a third planted-free hypothesis, if any, carries little weight.
    #[test]
    fn random_second_pose_is_recovered(seed in any::<u64>()) {
        let mut rng = seeded(seed ^ 7);
        let s = loop {
            let s = random_rotation(&mut rng);
            if deg(&s, &DMat3::IDENTITY) > 45.0 { break s; }
        };
        let (p, r_b) = planted(seed, 0.35, 0.15, s);
        let (_, hyps) = solve_pairs_hypotheses(&p.input(), &RansacConfig::default(), &HypothesisConfig::default(), 3, None, &mut seeded(seed)).unwrap();
        prop_assert!(hyps.len() >= 2);
        prop_assert!(deg(&hyps[0].camera_from_object.rotation, &p.truth.rotation) < 2.0);
        prop_assert!(deg(&hyps[1].camera_from_object.rotation, &r_b) < 2.0);
        prop_assert!(hyps[0].inliers > hyps[1].inliers);
        for h in &hyps[2..] {
            prop_assert!(h.weight < 0.15, "spurious third hypothesis with weight {}", h.weight);
        }
    }

    /// The first hypothesis is bit for bit what `solve_pairs` returns from the same generator
    /// state, for any number of hypotheses; asking for one returns exactly that with weight 1.
    #[test]
    fn first_hypothesis_is_the_plain_solution(seed in any::<u64>(), m in 1usize..6) {
        let spec = SyntheticSpec { pairs: 512, points: 256, ..SyntheticSpec::default() };
        let p = generate(&mut seeded(seed), &spec);
        let cfg = RansacConfig::default();
        let plain = solve_pairs(&p.input(), &cfg, &mut seeded(seed ^ 3)).unwrap();
        let (sol, hyps) = solve_pairs_hypotheses(&p.input(), &cfg, &HypothesisConfig::default(), m, None, &mut seeded(seed ^ 3)).unwrap();
        prop_assert_eq!(&sol, &plain);
        prop_assert_eq!(hyps[0].camera_from_object, plain.camera_from_object);
        prop_assert_eq!(hyps[0].inliers, plain.inliers);
        prop_assert!(hyps.len() <= m);
        if m == 1 {
            prop_assert_eq!(hyps.len(), 1);
            prop_assert_eq!(hyps[0].weight, 1.0);
        }
    }
}

/// One planted set (30 % outliers): no alternative reaches the support floor, so one hypothesis.
#[test]
fn single_set_gives_one_hypothesis() {
    for seed in 0..8u64 {
        let p = generate(&mut seeded(seed), &SyntheticSpec::default());
        let (_, hyps) = solve_pairs_hypotheses(
            &p.input(),
            &RansacConfig::default(),
            &HypothesisConfig::default(),
            4,
            None,
            &mut seeded(seed),
        )
        .unwrap();
        assert_eq!(hyps.len(), 1, "seed {seed}: {hyps:?}");
        assert_eq!(hyps[0].weight, 1.0);
    }
}

/// With the flip declared as the object's symmetry, pose B is not distinct from A: the second set
/// is claimed but not returned.
#[test]
fn known_symmetry_merges_the_flip() {
    let s = DMat3::from_axis_angle(DVec3::Y, std::f64::consts::PI);
    let sym = Symmetry::discrete(&[s]);
    for seed in 0..4u64 {
        let (p, _) = planted(seed, 0.3, 0.15, s);
        let cfg = RansacConfig::default();
        let hyp = HypothesisConfig::default();
        let mut rng = seeded(seed);
        let (sol, plain) =
            solve_pairs_hypotheses(&p.input(), &cfg, &hyp, 4, None, &mut rng.clone()).unwrap();
        assert!(plain.len() >= 2);
        let merged = solve_pairs_hypotheses(&p.input(), &cfg, &hyp, 4, Some(&sym), &mut rng)
            .unwrap()
            .1;
        assert_eq!(merged[0].camera_from_object, sol.camera_from_object);
        for h in &merged[1..] {
            let d = sym.rotation_error_deg(
                &h.camera_from_object.rotation,
                &sol.camera_from_object.rotation,
            );
            let dt =
                (h.camera_from_object.translation - sol.camera_from_object.translation).length();
            assert!(
                d > hyp.rotation_deg || dt > hyp.translation_m,
                "seed {seed}: {d}° {dt} m"
            );
        }
        assert!(merged.len() < plain.len(), "seed {seed}");
    }
}
