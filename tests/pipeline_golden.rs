//! Full-pipeline golden cases (issue 4 "Must show"): the engine, fed the reference's draws
//! (pairs, initial noise, RANSAC hypotheses) and network inputs, must reproduce the PyTorch
//! reference's sampler trajectory, NOCS, per-hop RANSAC integers and final pose
//! (`conformance/README.md`, "Pipeline cases").
#![cfg(feature = "tools")]

use std::path::Path;

use candle_core::Tensor;
use glam::DMat3;
use unipose9d::estimator::{Draws, Estimator, EstimatorConfig};
use unipose9d::preprocess::Preprocessed;
use unipose9d::tools::conformance::Case;

fn f32s(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

fn i64s(t: &Tensor) -> Vec<i64> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn run_case(name: &str) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("conformance/cases")
        .join(name);
    let case = Case::load(&dir).unwrap();
    let p = &case.spec.params;
    let par = |k: &str| p[k].as_f64().unwrap();
    let net = case.network().unwrap();
    let model_cfg = case.config().unwrap();

    let mut cfg = EstimatorConfig {
        num_pairs: par("n_pairs") as usize,
        ..EstimatorConfig::default()
    };
    cfg.preprocess.num_points = par("n_points") as usize;
    cfg.sampler.num_steps = p["sampler"]["steps"].as_u64().unwrap() as usize;
    cfg.sampler.num_substeps = p["sampler"]["substeps"].as_u64().unwrap() as usize;
    cfg.sampler.order = p["sampler"]["order"].as_u64().unwrap() as u8;
    cfg.ransac.hops = p["ransac"]["hops"].as_u64().unwrap() as usize;
    cfg.ransac.hypotheses = p["ransac"]["hypotheses"].as_u64().unwrap() as usize;
    let est = Estimator::from_network(net, cfg.clone()).unwrap();

    let t = |n: &str| case.tensor(n).unwrap();
    let points: Vec<[f32; 3]> = f32s(t("input.points"))
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let uv: Vec<[f32; 2]> = f32s(t("input.uv"))
        .chunks(2)
        .map(|c| [c[0], c[1]])
        .collect();
    let prep = Preprocessed {
        crop: f32s(t("input.crop")),
        image_size: model_cfg.image_size,
        roi_scale: unipose9d::preprocess::roi_scale(&points),
        point_indices: (0..points.len()).collect(),
        num_valid: points.len(),
        points,
        uv,
        x0: par("x0") as i64,
        y0: par("y0") as i64,
        side: par("side") as usize,
    };
    let pairs: Vec<[usize; 2]> = i64s(t("input.pairs"))
        .chunks(2)
        .map(|c| [c[0] as usize, c[1] as usize])
        .collect();
    let hyp = i64s(t("draw.hypotheses"));
    let h = cfg.ransac.hypotheses;
    let hypotheses: Vec<Vec<[usize; 2]>> = hyp
        .chunks(h * 2)
        .map(|hop| {
            hop.chunks(2)
                .map(|c| [c[0] as usize, c[1] as usize])
                .collect()
        })
        .collect();
    let draws = Draws {
        point_indices: Vec::new(),
        pairs,
        noise: f32s(t("draw.noise")),
        hypotheses,
    };
    let mut out = est.estimate_prepared(vec![prep], &[draws]).unwrap();
    let (e, tr) = out.remove(0).unwrap();

    // Box sizes and the sampler trajectory (after every network step).
    let bs: Vec<f32> = tr.box_size.iter().flatten().copied().collect();
    let want_bs = f32s(t("box.size"));
    let scale = want_bs.iter().fold(0f32, |m, v| m.max(v.abs()));
    assert!(max_abs(&bs, &want_bs) <= 1e-4 * scale, "{name}: box.size");
    let want_x = f32s(t("sampler.x"));
    let steps = tr.sampler_steps.len();
    assert_eq!(steps, cfg.sampler.num_steps + 1);
    let got_x: Vec<f32> = tr.sampler_steps.iter().flatten().copied().collect();
    let ex = max_abs(&got_x, &want_x);
    assert!(ex <= 1e-3, "{name}: sampler.x off by {ex:e}");
    let nocs: Vec<f32> = tr.nocs.iter().flatten().copied().collect();
    let en = max_abs(&nocs, &f32s(t("sampler.nocs")));
    assert!(en <= 1e-3, "{name}: sampler.nocs off by {en:e}");
    eprintln!("{name}: sampler.x max err {ex:e}, nocs {en:e}");

    // RANSAC integers, per hop.
    let best = i64s(t("ransac.best"));
    let score = i64s(t("ransac.score"));
    for (k, hop) in tr.solution.hops.iter().enumerate() {
        assert_eq!(hop.best_hypothesis as i64, best[k], "{name}: hop {k} best");
        assert_eq!(hop.inliers as i64, score[k], "{name}: hop {k} score");
    }
    // Final pose.
    let r = f32s(t("pose.R"));
    let want_r = DMat3::from_cols_array(&std::array::from_fn(|i| r[i] as f64)).transpose();
    let got = e.camera_from_object;
    let d = got.rotation.transpose() * want_r;
    let ang = ((d.x_axis.x + d.y_axis.y + d.z_axis.z - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    assert!(ang <= 0.05, "{name}: rotation off by {ang}°");
    let tt = f32s(t("pose.t"));
    let sz = f32s(t("pose.size"));
    for i in 0..3 {
        assert!(
            (got.translation[i] - tt[i] as f64).abs() <= 1e-4,
            "{name}: t[{i}]"
        );
        assert!(
            (got.size[i] - sz[i] as f64).abs() <= 1e-4,
            "{name}: size[{i}]"
        );
    }
    let ir = f32s(t("pose.inlier_ratio"))[0] as f64;
    assert!((e.inlier_ratio - ir).abs() <= 1e-6, "{name}: inlier ratio");
}

#[test]
fn pipeline_vits14_matches_the_reference() {
    run_case("pipeline_vits14");
}

#[test]
fn pipeline_small_matches_the_reference() {
    run_case("pipeline_small");
}

#[test]
fn pipeline_small_order2_matches_the_reference() {
    run_case("pipeline_small_order2");
}
