//! Cross-check of `geometry::solve_pairs_replay` (SPEC §8) against the PyTorch reference's pose
//! stages in the pipeline golden cases (`conformance/cases/{pose_synthetic,pipeline_small,
//! pipeline_small_order2,
//! pipeline_vits14}`, written by `conformance/dump_cases.py`, see `conformance/README.md`): the
//! same NOCS, sizes and hypothesis draws must give the same per-hop thresholds, winners and
//! scores, the same inlier set and the same pose (issue 4's tolerances: rotation ≤ 0.05°,
//! translation and size ≤ 0.1 mm).

use std::path::Path;

use safetensors::{Dtype, SafeTensors};
use unipose9d::geometry::{PairInput, RansacConfig, solve_pairs_replay};

struct Tensors {
    bytes: Vec<u8>,
}

impl Tensors {
    fn load(case: &str) -> Tensors {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("conformance/cases")
            .join(case)
            .join("tensors.safetensors");
        Tensors {
            bytes: std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
        }
    }
    fn f32(&self, name: &str) -> (Vec<f64>, Vec<usize>) {
        let st = SafeTensors::deserialize(&self.bytes).unwrap();
        let t = st.tensor(name).unwrap();
        assert_eq!(t.dtype(), Dtype::F32, "{name}");
        let v = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
            .collect();
        (v, t.shape().to_vec())
    }
    fn i64(&self, name: &str) -> (Vec<i64>, Vec<usize>) {
        let st = SafeTensors::deserialize(&self.bytes).unwrap();
        let t = st.tensor(name).unwrap();
        assert_eq!(t.dtype(), Dtype::I64, "{name}");
        let v = t
            .data()
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        (v, t.shape().to_vec())
    }
}

fn rows3(v: &[f64]) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Angle between two rotations, 2 asin(‖A − B‖_F / √8), degrees.
fn rot_err_deg(a: &[f64], b: &[f64]) -> f64 {
    let f: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt();
    (2.0 * (f / 8f64.sqrt()).min(1.0).asin()).to_degrees()
}

fn check(case: &str) {
    let t = Tensors::load(case);
    let (points, _) = t.f32("input.points");
    let points = rows3(&points);
    let (pairs, _) = t.i64("input.pairs");
    let (nocs, sizes) = if case == "pose_synthetic" {
        (t.f32("input.nocs").0, t.f32("input.sizes").0)
    } else {
        (t.f32("sampler.nocs").0, t.f32("box.size").0)
    };
    let n_pairs = pairs.len() / 2;
    let p1: Vec<[f64; 3]> = (0..n_pairs)
        .map(|i| points[pairs[2 * i] as usize])
        .collect();
    let p2: Vec<[f64; 3]> = (0..n_pairs)
        .map(|i| points[pairs[2 * i + 1] as usize])
        .collect();
    let x1: Vec<[f64; 3]> = (0..n_pairs)
        .map(|i| [nocs[6 * i], nocs[6 * i + 1], nocs[6 * i + 2]])
        .collect();
    let x2: Vec<[f64; 3]> = (0..n_pairs)
        .map(|i| [nocs[6 * i + 3], nocs[6 * i + 4], nocs[6 * i + 5]])
        .collect();
    let s = rows3(&sizes);
    let (hyp, hshape) = t.i64("draw.hypotheses");
    let draws: Vec<Vec<[usize; 2]>> = (0..hshape[0])
        .map(|h| {
            (0..hshape[1])
                .map(|j| {
                    let k = 2 * (h * hshape[1] + j);
                    [hyp[k] as usize, hyp[k + 1] as usize]
                })
                .collect()
        })
        .collect();
    let input = PairInput {
        points_1: &p1,
        points_2: &p2,
        nocs_1: &x1,
        nocs_2: &x2,
        sizes: &s,
    };
    let sol = solve_pairs_replay(&input, &RansacConfig::paper(), &draws).unwrap();

    let (keep, _) = t.i64("calib.keep");
    let kept = keep.iter().filter(|k| **k != 0).count();
    assert_eq!(sol.kept_pairs, kept, "{case}: kept pairs");
    let (tau, _) = t.f32("ransac.tau");
    let (best, _) = t.i64("ransac.best");
    let (score, _) = t.i64("ransac.score");
    for (h, hop) in sol.hops.iter().enumerate() {
        assert!(
            (hop.tau - tau[h]).abs() <= 1e-6 * tau[h],
            "{case}: hop {h} tau {} vs reference {}",
            hop.tau,
            tau[h]
        );
        assert_eq!(hop.best_hypothesis as i64, best[h], "{case}: hop {h} best");
        assert_eq!(hop.inliers as i64, score[h], "{case}: hop {h} score");
    }
    // reference inlier mask is over the kept pairs; the engine's over the input pairs
    let (inl, _) = t.i64("ransac.inliers");
    let kept_idx: Vec<usize> = (0..n_pairs).filter(|&i| keep[i] != 0).collect();
    for (k, &i) in kept_idx.iter().enumerate() {
        assert_eq!(
            sol.inlier_mask[i],
            inl[k] != 0,
            "{case}: inlier flag of pair {i}"
        );
    }
    let pose = &sol.camera_from_object;
    let r = pose.rotation.to_cols_array(); // column-major
    let r_rowmajor = [r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]];
    let (r_ref, _) = t.f32("pose.R");
    let e_rot = rot_err_deg(&r_rowmajor, &r_ref);
    let (t_ref, _) = t.f32("pose.t");
    let (s_ref, _) = t.f32("pose.size");
    let e_t = (0..3)
        .map(|i| (pose.translation[i] - t_ref[i]).abs())
        .fold(0.0, f64::max);
    let e_s = (0..3)
        .map(|i| (pose.size[i] - s_ref[i]).abs())
        .fold(0.0, f64::max);
    println!("{case}: rotation {e_rot:.2e} deg, translation {e_t:.2e} m, size {e_s:.2e} m");
    assert!(e_rot <= 0.05, "{case}: rotation error {e_rot} deg");
    assert!(e_t <= 1e-4, "{case}: translation error {e_t} m");
    assert!(e_s <= 1e-4, "{case}: size error {e_s} m");
}

#[test]
fn pose_synthetic_matches_the_reference() {
    check("pose_synthetic");
}

#[test]
fn pipeline_small_pose_matches_the_reference() {
    check("pipeline_small");
}

#[test]
fn pipeline_small_order2_pose_matches_the_reference() {
    check("pipeline_small_order2");
}

#[test]
fn pipeline_vits14_pose_matches_the_reference() {
    check("pipeline_vits14");
}
