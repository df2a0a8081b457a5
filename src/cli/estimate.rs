//! `unipose9d estimate`: 9D poses of the masked objects of one RGB-D frame (issue 4 item 4;
//! library API [`unipose9d::estimator`]). Output schema: `docs/CLI.md` ("estimate").
//!
//! Exit status: 0 when every object got a pose; 1 when any object failed (the JSON is still
//! written, with an `error` for that object) or an input file is missing or bad (nothing written).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;
use unipose9d::estimator::{Estimate, Estimator, EstimatorConfig};
use unipose9d::geometry::Pose9D;
use unipose9d::io::{self, Frame, Intrinsics, Mask};

/// Version of the output JSON layout (`docs/CLI.md`).
pub const SCHEMA_VERSION: u32 = 1;

#[derive(clap::Args, Debug)]
pub struct EstimateArgs {
    /// RGB image (PNG or JPEG, 8-bit).
    #[arg(long)]
    pub rgb: PathBuf,
    /// Depth map: 16-bit PNG (× --depth-scale mm) or float32 .npy in metres.
    #[arg(long)]
    pub depth: PathBuf,
    /// Millimetres per depth PNG unit (BOP `depth_scale`).
    #[arg(long, default_value_t = 1.0)]
    pub depth_scale: f64,
    /// Instance mask PNG (nonzero = object); repeat for several objects.
    #[arg(long)]
    pub mask: Vec<PathBuf>,
    /// Instance-id PNG; objects are the ids given with --ids.
    #[arg(long, requires = "ids")]
    pub mask_ids: Option<PathBuf>,
    /// Instance ids in --mask-ids (comma separated).
    #[arg(long, value_delimiter = ',', requires = "mask_ids")]
    pub ids: Vec<u16>,
    /// Intrinsics JSON: fx, fy, cx, cy; a 3×3 K; or a BOP scene_camera.json (with --image-id).
    #[arg(long)]
    pub intrinsics: PathBuf,
    /// Image id selecting the entry of a BOP scene_camera.json.
    #[arg(long)]
    pub image_id: Option<u64>,
    /// Weights (safetensors with the model config in its metadata; docs/WEIGHTS.md).
    #[arg(long, default_value = "weights/unipose9d.safetensors")]
    pub weights: PathBuf,
    /// Seed of the per-object generators (point sample, pairs, noise, RANSAC).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Estimator preset: paper or fast.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// EstimatorConfig JSON (missing fields take the defaults); overrides --preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The depth is a prediction (e.g. a monocular metric-depth network); recorded in the output.
    #[arg(long)]
    pub depth_predicted: bool,
    /// Output pose JSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the RGB image with each object's box and axes (red x, green y, blue z).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
}

#[derive(Serialize)]
struct Output {
    schema: &'static str,
    schema_version: u32,
    unipose9d_version: &'static str,
    inputs: Inputs,
    config: EstimatorConfig,
    objects: Vec<ObjectOut>,
    load_s: f64,
    estimate_s: f64,
}

#[derive(Serialize)]
struct Inputs {
    rgb: String,
    depth: String,
    depth_scale: f64,
    depth_predicted: bool,
    intrinsics: Intrinsics,
    weights: String,
    width: usize,
    height: usize,
}

#[derive(Serialize)]
struct ObjectOut {
    index: usize,
    mask: String,
    ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    camera_from_object: Option<Pose9D>,
    #[serde(skip_serializing_if = "Option::is_none")]
    matrix4: Option<[[f64; 4]; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    quaternion_wxyz: Option<[f64; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    estimate: Option<Estimate>,
}

fn load_masks(args: &EstimateArgs) -> anyhow::Result<Vec<Mask>> {
    let mut masks = Vec::new();
    for p in &args.mask {
        masks.push(io::load_mask(p)?);
    }
    if let Some(p) = &args.mask_ids {
        for &id in &args.ids {
            masks.push(io::load_mask_id(p, id)?);
        }
    }
    if masks.is_empty() {
        bail!("no objects: give --mask (repeatable) or --mask-ids with --ids");
    }
    Ok(masks)
}

fn config(args: &EstimateArgs) -> anyhow::Result<EstimatorConfig> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read estimator config {}", p.display()))?;
            serde_json::from_str(&text)
                .with_context(|| format!("{}: not a valid estimator config", p.display()))?
        }
        None => EstimatorConfig::preset(&args.preset)?,
    };
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    Ok(cfg)
}

fn write_overlay(path: &Path, frame: &Frame, poses: &[Pose9D]) -> anyhow::Result<()> {
    let img = unipose9d::overlay::draw_poses(&frame.rgb, &frame.intrinsics, poses);
    let buf = image::RgbImage::from_raw(img.width as u32, img.height as u32, img.data)
        .context("overlay buffer")?;
    buf.save(path)
        .with_context(|| format!("cannot write overlay {}", path.display()))
}

pub fn run(args: EstimateArgs) -> anyhow::Result<()> {
    let cfg = config(&args)?;
    let frame = Frame::load(
        &args.rgb,
        &args.depth,
        args.depth_scale,
        &args.intrinsics,
        args.image_id,
    )?
    .with_depth_predicted(args.depth_predicted);
    let masks = load_masks(&args)?;
    let t0 = Instant::now();
    let est = Estimator::load(&args.weights, cfg)?;
    let load_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let results = est.estimate(&frame, &masks);
    let estimate_s = t1.elapsed().as_secs_f64();

    let mut poses = Vec::new();
    let mut failures = Vec::new();
    let objects = results
        .into_iter()
        .zip(&masks)
        .enumerate()
        .map(|(index, (r, m))| match r {
            Ok(e) => {
                let p = e.camera_from_object;
                poses.push(p);
                ObjectOut {
                    index,
                    mask: m.source.clone(),
                    ok: true,
                    error: None,
                    camera_from_object: Some(p),
                    matrix4: Some(p.matrix4_rows()),
                    quaternion_wxyz: Some(p.quaternion_wxyz()),
                    estimate: Some(e),
                }
            }
            Err(e) => {
                failures.push(format!("object {index} (mask {}): {e}", m.source));
                ObjectOut {
                    index,
                    mask: m.source.clone(),
                    ok: false,
                    error: Some(e.to_string()),
                    camera_from_object: None,
                    matrix4: None,
                    quaternion_wxyz: None,
                    estimate: None,
                }
            }
        })
        .collect();
    let out = Output {
        schema: "unipose9d.estimate",
        schema_version: SCHEMA_VERSION,
        unipose9d_version: env!("CARGO_PKG_VERSION"),
        inputs: Inputs {
            rgb: args.rgb.display().to_string(),
            depth: args.depth.display().to_string(),
            depth_scale: args.depth_scale,
            depth_predicted: frame.depth_predicted,
            intrinsics: frame.intrinsics,
            weights: args.weights.display().to_string(),
            width: frame.width(),
            height: frame.height(),
        },
        config: est.config().clone(),
        objects,
        load_s,
        estimate_s,
    };
    let json = serde_json::to_string_pretty(&out)?;
    std::fs::write(&args.out, json + "\n")
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if let Some(p) = &args.overlay {
        write_overlay(p, &frame, &poses)?;
    }
    println!(
        "{} of {} objects estimated in {:.2} s (weights loaded in {:.2} s) → {}",
        poses.len(),
        masks.len(),
        estimate_s,
        load_s,
        args.out.display()
    );
    if !failures.is_empty() {
        bail!("{}", failures.join("\n"));
    }
    Ok(())
}
