//! The per-kind runners: each turns a case's inputs into the engine's stage outputs, named as in
//! `conformance/README.md`; [`run_kind`] compares the selected ones with the expected tensors.

use candle_core::{DType, Device, Tensor};
use serde_json::Value;

use super::{Case, RunOptions, StageReport, WeightsSource, compare};
use crate::estimator::{Draws, Estimator, EstimatorConfig, network_inputs};
use crate::geometry::ransac::fit_hypothesis;
use crate::geometry::{PairInput, PoseSolution, RansacConfig, calibrate_pairs, solve_pairs_replay};
use crate::io::sha256::sha256_file;
use crate::io::{DepthMap, Frame, Intrinsics, Mask, RgbImage, load_mask};
use crate::model::NetworkInputs;
use crate::model::visual::CropWindow;
use crate::preprocess::{self, PreprocessConfig, Preprocessed, Roi};
use crate::{Error, Result};

/// The engine's outputs for one case, in pipeline order, and stages it could not produce.
#[derive(Default)]
struct Outputs {
    stages: Vec<(String, Tensor)>,
    errors: Vec<(String, String)>,
}

impl Outputs {
    fn push(&mut self, name: &str, t: Tensor) {
        if !self.stages.iter().any(|(n, _)| n == name) {
            self.stages.push((name.to_string(), t));
        }
    }
}

fn cpu() -> Device {
    Device::Cpu
}

fn f32_tensor(v: Vec<f32>, shape: &[usize]) -> Result<Tensor> {
    Ok(Tensor::from_vec(v, shape, &cpu())?)
}

fn i64_tensor(v: Vec<i64>, shape: &[usize]) -> Result<Tensor> {
    Ok(Tensor::from_vec(v, shape, &cpu())?)
}

fn f32s(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?)
}

fn i64s(t: &Tensor) -> Result<Vec<i64>> {
    Ok(t.to_dtype(DType::I64)?.flatten_all()?.to_vec1()?)
}

fn indices(case: &Case, t: &Tensor, what: &str) -> Result<Vec<usize>> {
    i64s(t)?
        .into_iter()
        .map(|i| usize::try_from(i).map_err(|_| case.bad(format!("{what}: negative index {i}"))))
        .collect()
}

fn rows<T: Copy, const K: usize>(v: &[T]) -> Vec<[T; K]> {
    v.chunks_exact(K)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect()
}

/// Why a case must not run with these options: a frame file that changed since the case was
/// made, or weights other than the ones it was made from (unless `any_weights`).
pub(super) fn refusal(case: &Case, opts: &RunOptions) -> Result<Option<String>> {
    if let Some(frame) = &case.spec.frame {
        for (name, want) in &frame.sha256 {
            let got = sha256_file(&case.dir.join(name))?;
            if !got.eq_ignore_ascii_case(want) {
                return Ok(Some(format!(
                    "frame file {name} changed since the case was made (sha256 {got}, recorded {want})"
                )));
            }
        }
    }
    let uses_network = case.spec.model_config.is_some();
    if !uses_network || opts.any_weights {
        return Ok(None);
    }
    let file = match (&opts.weights, &case.spec.weights) {
        (Some(w), _) => w.clone(),
        (None, Some(WeightsSource::External { path: Some(p), .. })) => case.dir.join(p),
        _ => return Ok(None),
    };
    Ok(case
        .weights_mismatch(&file)?
        .map(|why| format!("refused: {why} (pass --any-weights to run it anyway)")))
}

/// Runs the case's kind and compares every selected stage it holds.
pub(super) fn run_kind(case: &Case, opts: &RunOptions) -> Result<Vec<StageReport>> {
    let out = match case.spec.kind.as_str() {
        "network" => network_outputs(case)?,
        "preprocess" => preprocess_only(case)?,
        "pipeline" if case.spec.model_config.is_some() => pipeline_outputs(case)?,
        _ => pose_only(case)?,
    };
    let mut reports = Vec::new();
    let mut seen = Vec::new();
    for (name, got) in &out.stages {
        let Some(tol) = case.tolerance(name) else {
            continue;
        };
        seen.push(name.clone());
        if !opts.selects(name) {
            continue;
        }
        reports.push(match case.tensors.get(name) {
            Some(expected) => compare(name, got, expected, &tol)?,
            None => StageReport::failed_with(name, &tol, "no expected tensor in the case".into()),
        });
    }
    for (name, why) in &out.errors {
        if let Some(tol) = case.tolerance(name)
            && opts.selects(name)
        {
            seen.push(name.clone());
            match reports.iter_mut().find(|r| &r.stage == name) {
                Some(r) => r.error = Some(why.clone()),
                None => reports.push(StageReport::failed_with(name, &tol, why.clone())),
            }
        }
    }
    for name in case.spec.tolerances.keys() {
        if !seen.contains(name)
            && opts.selects(name)
            && let Some(tol) = case.tolerance(name)
        {
            reports.push(StageReport::failed_with(
                name,
                &tol,
                format!("the {} runner produces no stage {name}", case.spec.kind),
            ));
        }
    }
    // Measured against the f32 bound, and failed: a bf16 run needs declared tolerances.
    for r in &mut reports {
        if r.error.is_none()
            && let Some(why) = case.bf16_undeclared(&r.stage)
        {
            r.error = Some(format!("{why}; max_rel {:.3e}", r.max_rel));
        }
    }
    Ok(reports)
}

// ----------------------------------------------------------------------------- frames

/// The case's frame and mask: from its recorded files (`case.json` `frame`), or from the
/// `input.image` / `input.depth` / `input.mask` tensors with `params.intrinsics`.
fn case_frame(case: &Case) -> Result<Option<(Frame, Mask)>> {
    if let Some(f) = &case.spec.frame {
        let p = |name: &str| case.dir.join(name);
        let frame = Frame::load(
            p(&f.rgb),
            p(&f.depth),
            f.depth_scale,
            p(&f.intrinsics),
            f.image_id,
        )?;
        let mask = load_mask(p(&f.mask))?;
        return Ok(Some((frame, mask)));
    }
    let (Some(img), Some(depth), Some(mask)) = (
        case.tensors.get("input.image"),
        case.tensors.get("input.depth"),
        case.tensors.get("input.mask"),
    ) else {
        return Ok(None);
    };
    let dims = img.dims();
    if dims.len() != 3 || dims[2] != 3 {
        return Err(case.bad(format!(
            "input.image has shape {dims:?}, expected [H, W, 3]"
        )));
    }
    let (h, w) = (dims[0], dims[1]);
    let k = &case.spec.params["intrinsics"];
    let kv = |n: &str| {
        k[n].as_f64()
            .ok_or_else(|| case.bad(format!("params.intrinsics.{n} missing")))
    };
    let intr = Intrinsics::new(kv("fx")?, kv("fy")?, kv("cx")?, kv("cy")?)?;
    let rgb: Vec<u8> = img.flatten_all()?.to_vec1()?;
    let m: Vec<u8> = mask.to_dtype(DType::U8)?.flatten_all()?.to_vec1()?;
    let frame = Frame::new(
        RgbImage::from_raw(w, h, rgb)?,
        DepthMap::from_raw(w, h, f32s(depth)?)?,
        intr,
    )?;
    let mask = Mask::from_raw(w, h, m.into_iter().map(|v| v != 0).collect())?;
    Ok(Some((frame, mask)))
}

fn preprocess_config(case: &Case) -> PreprocessConfig {
    let p = &case.spec.params;
    let mut cfg = PreprocessConfig::default();
    if let Some(n) = p["n_points"].as_u64() {
        cfg.num_points = n as usize;
    }
    if let Some(d) = p["max_depth"].as_f64() {
        cfg.max_depth = d as f32;
    }
    if let Some(s) = p["image_size"].as_u64() {
        cfg.image_size = s as usize;
    } else if let Some(m) = &case.spec.model_config {
        cfg.image_size = m.image_size;
    }
    cfg
}

/// Preprocesses the case's frame with its recorded point draws (`draw.point_indices`) and adds
/// the `preprocess.*` stages. `None` when the case carries no frame.
fn preprocess_frame(case: &Case, out: &mut Outputs) -> Result<Option<Preprocessed>> {
    let Some((frame, mask)) = case_frame(case)? else {
        return Ok(None);
    };
    let idx = indices(
        case,
        case.tensor("draw.point_indices")?,
        "draw.point_indices",
    )?;
    let prep = preprocess::preprocess_with_indices(&frame, &mask, &preprocess_config(case), &idx)?;
    let n = prep.points.len();
    let s = prep.image_size;
    out.push(
        "preprocess.valid_count",
        i64_tensor(vec![prep.num_valid as i64], &[1])?,
    );
    out.push(
        "preprocess.uv",
        f32_tensor(prep.uv.as_flattened().to_vec(), &[n, 2])?,
    );
    out.push(
        "preprocess.points",
        f32_tensor(prep.points.as_flattened().to_vec(), &[n, 3])?,
    );
    let roi = Roi {
        x0: prep.x0,
        y0: prep.y0,
        side: prep.side,
    };
    let square = preprocess::crop_resized(&frame.rgb, &mask, roi, prep.side)?;
    out.push(
        "preprocess.roi",
        f32_tensor(square, &[3, prep.side, prep.side])?,
    );
    out.push(
        "preprocess.crop",
        f32_tensor(prep.crop.clone(), &[1, 3, s, s])?,
    );
    out.push("roi_scale", f32_tensor(vec![prep.roi_scale], &[1])?);
    let p = &case.spec.params;
    let want = (p["x0"].as_i64(), p["y0"].as_i64(), p["side"].as_i64());
    if let (Some(x0), Some(y0), Some(side)) = want
        && (x0, y0, side) != (prep.x0, prep.y0, prep.side as i64)
    {
        out.errors.push((
            "preprocess.roi".into(),
            format!(
                "ROI window (x0, y0, side) = ({}, {}, {}), expected ({x0}, {y0}, {side})",
                prep.x0, prep.y0, prep.side
            ),
        ));
    }
    Ok(Some(prep))
}

fn preprocess_only(case: &Case) -> Result<Outputs> {
    let mut out = Outputs::default();
    if preprocess_frame(case, &mut out)?.is_none() {
        return Err(case.bad("a preprocess case needs a frame (files or input.image)".into()));
    }
    Ok(out)
}

/// The preprocessed object: from the frame, or from the stored network inputs.
fn prepared(case: &Case, out: &mut Outputs) -> Result<Preprocessed> {
    if let Some(prep) = preprocess_frame(case, out)? {
        return Ok(prep);
    }
    let points: Vec<[f32; 3]> = rows(&f32s(case.tensor("input.points")?)?);
    let uv: Vec<[f32; 2]> = rows(&f32s(case.tensor("input.uv")?)?);
    let crop = case.tensor("input.crop")?;
    let image_size = *crop.dims().last().unwrap_or(&0);
    Ok(Preprocessed {
        crop: f32s(crop)?,
        image_size,
        roi_scale: preprocess::roi_scale(&points),
        point_indices: (0..points.len()).collect(),
        num_valid: points.len(),
        points,
        uv,
        x0: case.param("x0")? as i64,
        y0: case.param("y0")? as i64,
        side: case.param("side")? as usize,
    })
}

// ----------------------------------------------------------------------------- network

fn network_outputs(case: &Case) -> Result<Outputs> {
    let mut out = Outputs::default();
    let net = case.network()?;
    let pairs: Vec<[usize; 2]> = rows(&indices(case, case.tensor("input.pairs")?, "input.pairs")?);
    let inputs = if case.spec.frame.is_some() || case.tensors.contains_key("input.image") {
        let prep = prepared(case, &mut out)?;
        network_inputs(&prep, &pairs)?
    } else {
        let side = |n: &str| case.param(n).or_else(|_| case.param("side"));
        NetworkInputs {
            crop: case.tensor("input.crop")?.to_dtype(DType::F32)?,
            points: case.tensor("input.points")?.to_dtype(DType::F32)?,
            uv: case.tensor("input.uv")?.to_dtype(DType::F32)?,
            window: CropWindow {
                x0: case.param("x0")?,
                y0: case.param("y0")?,
                side_w: side("side_w")?,
                side_h: side("side_h")?,
            },
            pairs: case.tensor("input.pairs")?.clone(),
        }
    };
    let x_t = case.tensor("input.x_t")?.to_dtype(DType::F32)?;
    let t = f32s(case.tensor("input.t")?)?;
    let stages = net.forward_stages(&inputs, &x_t, &t)?;
    for (name, got) in stages.named()? {
        out.push(&name, got);
    }
    Ok(out)
}

// ----------------------------------------------------------------------------- pipeline, pose

/// `params.ransac` (the reference's names) over the paper config.
fn ransac_config(case: &Case) -> Result<RansacConfig> {
    let mut c = RansacConfig::paper();
    let r = &case.spec.params["ransac"];
    let u = |n: &str| r[n].as_u64().map(|v| v as usize);
    let f = |n: &str| r[n].as_f64();
    if let Some(v) = u("hops") {
        c.hops = v;
    }
    if let Some(v) = u("hypotheses") {
        c.hypotheses = v;
    }
    if let Some(v) = f("tau0_factor") {
        c.tau0_factor = v;
    }
    if let Some(v) = f("tau_factor") {
        c.tighten_factor = v;
    }
    if let Some(v) = f("tau_grow") {
        c.relax_factor = v;
    }
    if let Some(v) = f("min_inlier_ratio") {
        c.min_inlier_ratio = v;
    }
    if let Some(v) = f("min_nocs_dist") {
        c.min_nocs_distance = v;
    }
    c.validate()
        .map_err(|e| case.bad(format!("params.ransac: {e}")))?;
    Ok(c)
}

fn hypotheses(case: &Case, hops: usize) -> Result<Vec<Vec<[usize; 2]>>> {
    let t = case.tensor("draw.hypotheses")?;
    let d = t.dims();
    if d.len() != 3 || d[2] != 2 || d[0] != hops {
        return Err(case.bad(format!(
            "draw.hypotheses has shape {d:?}, expected [{hops}, H, 2]"
        )));
    }
    let flat = indices(case, t, "draw.hypotheses")?;
    Ok(flat.chunks_exact(2 * d[1]).map(rows).collect())
}

fn sampler_param(v: &Value, name: &str) -> Option<u64> {
    v["sampler"][name].as_u64()
}

fn pipeline_outputs(case: &Case) -> Result<Outputs> {
    let mut out = Outputs::default();
    let net = case.network()?;
    let p = &case.spec.params;
    let mut cfg = EstimatorConfig {
        precision: case.precision,
        kernels: case.kernel_config,
        ..EstimatorConfig::default()
    };
    let prep = prepared(case, &mut out)?;
    let pairs: Vec<[usize; 2]> = rows(&indices(case, case.tensor("input.pairs")?, "input.pairs")?);
    cfg.num_pairs = pairs.len();
    cfg.preprocess.num_points = prep.points.len();
    cfg.preprocess.image_size = prep.image_size;
    if let Some(v) = sampler_param(p, "steps") {
        cfg.sampler.num_steps = v as usize;
    }
    if let Some(v) = sampler_param(p, "substeps") {
        cfg.sampler.num_substeps = v as usize;
    }
    if let Some(v) = sampler_param(p, "order") {
        cfg.sampler.order = v as u8;
    }
    if let Some(v) = p["sampler"]["order2_ca"].as_f64() {
        cfg.sampler.order2_ca = v;
    }
    cfg.ransac = ransac_config(case)?;
    let hyps = hypotheses(case, cfg.ransac.hops)?;
    let est = Estimator::from_network(net, cfg.clone())?;
    let points = prep.points.clone();
    let draws = Draws {
        point_indices: Vec::new(),
        pairs: pairs.clone(),
        noise: f32s(case.tensor("draw.noise")?)?,
        hypotheses: hyps.clone(),
    };
    let (_, tr) = est
        .estimate_prepared(vec![prep], &[draws])?
        .remove(0)
        .map_err(|e| case.bad(format!("the estimator failed on the case: {e}")))?;
    let t = pairs.len();
    out.push(
        "box.size",
        f32_tensor(tr.box_size.as_flattened().to_vec(), &[t, 3])?,
    );
    let steps = tr.sampler_steps.len();
    let x: Vec<f32> = tr.sampler_steps.iter().flatten().copied().collect();
    out.push("sampler.x", f32_tensor(x, &[steps, t, 6])?);
    out.push(
        "sampler.nocs",
        f32_tensor(tr.nocs.as_flattened().to_vec(), &[t, 6])?,
    );
    pose_stages(
        &mut out,
        &PoseInputs {
            points: &points,
            pairs: &pairs,
            nocs: &tr.nocs,
            sizes: &tr.box_size,
            hypotheses: &hyps,
            ransac: &cfg.ransac,
        },
        Some(&tr.solution),
    )?;
    Ok(out)
}

fn pose_only(case: &Case) -> Result<Outputs> {
    let mut out = Outputs::default();
    let points: Vec<[f32; 3]> = rows(&f32s(case.tensor("input.points")?)?);
    let pairs: Vec<[usize; 2]> = rows(&indices(case, case.tensor("input.pairs")?, "input.pairs")?);
    let nocs: Vec<[f32; 6]> = rows(&f32s(case.tensor("input.nocs")?)?);
    let sizes: Vec<[f32; 3]> = rows(&f32s(case.tensor("input.sizes")?)?);
    if let Some(&[a, b]) = pairs
        .iter()
        .find(|p| p[0] >= points.len() || p[1] >= points.len())
    {
        return Err(case.bad(format!(
            "input.pairs: pair ({a}, {b}) is out of range for {} points",
            points.len()
        )));
    }
    let ransac = ransac_config(case)?;
    let hyps = hypotheses(case, ransac.hops)?;
    pose_stages(
        &mut out,
        &PoseInputs {
            points: &points,
            pairs: &pairs,
            nocs: &nocs,
            sizes: &sizes,
            hypotheses: &hyps,
            ransac: &ransac,
        },
        None,
    )?;
    Ok(out)
}

struct PoseInputs<'a> {
    points: &'a [[f32; 3]],
    pairs: &'a [[usize; 2]],
    nocs: &'a [[f32; 6]],
    sizes: &'a [[f32; 3]],
    hypotheses: &'a [Vec<[usize; 2]>],
    ransac: &'a RansacConfig,
}

/// The pose-recovery stages (`docs/CONVENTIONS.md §8`): calibration, per hop τ, winner, score
/// and its rigid transform, the kept inlier set and the final pose. `solution` is the
/// estimator's own (pipeline cases); without it `solve_pairs_replay` is run here.
fn pose_stages(
    out: &mut Outputs,
    p: &PoseInputs<'_>,
    solution: Option<&PoseSolution>,
) -> Result<()> {
    let p1: Vec<[f32; 3]> = p.pairs.iter().map(|q| p.points[q[0]]).collect();
    let p2: Vec<[f32; 3]> = p.pairs.iter().map(|q| p.points[q[1]]).collect();
    let n1: Vec<[f32; 3]> = p.nocs.iter().map(|c| [c[0], c[1], c[2]]).collect();
    let n2: Vec<[f32; 3]> = p.nocs.iter().map(|c| [c[3], c[4], c[5]]).collect();
    let input = PairInput {
        points_1: &p1,
        points_2: &p2,
        nocs_1: &n1,
        nocs_2: &n2,
        sizes: p.sizes,
    };
    let calib = calibrate_pairs(&input, p.ransac.min_nocs_distance)?;
    let own;
    let sol = match solution {
        Some(s) => s,
        None => {
            own = solve_pairs_replay(&input, p.ransac, p.hypotheses)?;
            &own
        }
    };
    let t = p.pairs.len();
    let m = calib.len();
    let mut keep = vec![0i64; t];
    let mut gamma = vec![0f32; t];
    let mut obj = Vec::with_capacity(m * 6);
    let mut cam = Vec::with_capacity(m * 6);
    for (k, &i) in calib.kept.iter().enumerate() {
        keep[i] = 1;
        gamma[i] = calib.gamma[k] as f32;
        for v in [calib.scaled_1[k], calib.scaled_2[k]] {
            obj.extend(v.to_array().map(|x| x as f32));
        }
        for v in [calib.points_1[k], calib.points_2[k]] {
            cam.extend(v.to_array().map(|x| x as f32));
        }
    }
    out.push("calib.keep", i64_tensor(keep, &[t])?);
    out.push("calib.gamma", f32_tensor(gamma, &[t])?);
    out.push("calib.obj", f32_tensor(obj, &[m, 2, 3])?);
    out.push("calib.cam", f32_tensor(cam, &[m, 2, 3])?);
    let hops = sol.hops.len();
    let mut rot = Vec::with_capacity(hops * 9);
    let mut trans = Vec::with_capacity(hops * 3);
    for (h, hop) in sol.hops.iter().enumerate() {
        let draw = p
            .hypotheses
            .get(h)
            .and_then(|d| d.get(hop.best_hypothesis))
            .copied()
            .ok_or_else(|| Error::invalid("draw.hypotheses", format!("hop {h} has no winner")))?;
        let rigid = fit_hypothesis(&calib, draw);
        rot.extend(row_major(&rigid.rotation));
        trans.extend(rigid.translation.to_array().map(|x| x as f32));
    }
    let hop_f = |f: &dyn Fn(usize) -> f32| (0..hops).map(f).collect::<Vec<f32>>();
    out.push(
        "ransac.tau",
        f32_tensor(hop_f(&|h| sol.hops[h].tau as f32), &[hops])?,
    );
    let best = sol.hops.iter().map(|h| h.best_hypothesis as i64).collect();
    out.push("ransac.best", i64_tensor(best, &[hops])?);
    let score = sol.hops.iter().map(|h| h.inliers as i64).collect();
    out.push("ransac.score", i64_tensor(score, &[hops])?);
    out.push("ransac.R", f32_tensor(rot, &[hops, 3, 3])?);
    out.push("ransac.t", f32_tensor(trans, &[hops, 3])?);
    let inl = calib
        .kept
        .iter()
        .map(|&i| i64::from(sol.inlier_mask.get(i).copied().unwrap_or(false)))
        .collect();
    out.push("ransac.inliers", i64_tensor(inl, &[m])?);
    let pose = &sol.camera_from_object;
    out.push("pose.R", f32_tensor(row_major(&pose.rotation), &[3, 3])?);
    out.push(
        "pose.t",
        f32_tensor(pose.translation.to_array().map(|x| x as f32).to_vec(), &[3])?,
    );
    out.push(
        "pose.size",
        f32_tensor(pose.size.to_array().map(|x| x as f32).to_vec(), &[3])?,
    );
    out.push(
        "pose.inlier_ratio",
        f32_tensor(vec![sol.inlier_ratio as f32], &[1])?,
    );
    Ok(())
}

fn row_major(r: &glam::DMat3) -> Vec<f32> {
    r.transpose().to_cols_array().map(|x| x as f32).to_vec()
}
