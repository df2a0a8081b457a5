//! `unipose9d estimate`: 9D poses of the masked objects of one RGB-D frame (the
//! library API is [`unipose9d::estimator`]). Output schema: `docs/CLI.md` ("estimate").
//!
//! Exit status: 0 when every object got a pose; 1 when any object failed (the JSON is still
//! written, with an `error` for that object) or an input file is missing or bad (nothing written).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, anyhow, bail};
use serde::Serialize;
use unipose9d::estimator::{EstimatorConfig, ObjectRecord};
use unipose9d::geometry::Pose9D;
use unipose9d::io::{self, Frame, Intrinsics, Mask};
use unipose9d::tools::eval::GtRecord;
use unipose9d::tools::eval::truth::{self, GroundTruth, TruthComparison};

/// Version of the output JSON layout (`docs/CLI.md`). 2: each estimate has `hypotheses`.
pub const SCHEMA_VERSION: u32 = 2;

#[derive(clap::Args, Debug)]
pub struct EstimateArgs {
    /// A frame of a BOP dataset instead of separate files: a scene folder (or a split folder with
    /// --scene-id); the frame is --image-id (default: the first). RGB, depth, intrinsics and every
    /// object's mask come from the dataset, and the poses are compared with its ground truth.
    #[arg(long, conflicts_with_all = ["rgb", "depth", "intrinsics", "mask", "mask_ids", "truth"])]
    pub frame: Option<PathBuf>,
    /// Scene id: with --frame, the scene to take (when it is a split folder; default: the first
    /// scene); with separate files, the scene the frame belongs to (picks its --detections and
    /// enters the per-object seeds, as in `batch`; default 0).
    #[arg(long)]
    pub scene_id: Option<u64>,
    /// RGB image (PNG or JPEG, 8-bit).
    #[arg(long, required_unless_present = "frame")]
    pub rgb: Option<PathBuf>,
    /// Depth map: 16-bit PNG (× --depth-scale mm) or float32 .npy in metres.
    #[arg(long, required_unless_present = "frame")]
    pub depth: Option<PathBuf>,
    /// Millimetres per depth PNG unit (BOP `depth_scale`).
    #[arg(long, default_value_t = 1.0)]
    pub depth_scale: f64,
    /// Instance mask PNG (nonzero = object); repeat for several objects.
    #[arg(long)]
    pub mask: Vec<PathBuf>,
    /// Detections file (JSONL or JSON array, the format `batch --detections` takes: PNG mask,
    /// instance-id PNG, COCO RLE or bbox per detection; docs/DATASETS.md, docs/MASKS.md): the
    /// objects are this frame's detections, in file order.
    #[arg(long, conflicts_with_all = ["mask", "mask_ids"])]
    pub detections: Option<PathBuf>,
    /// Instance-id PNG; objects are the ids given with --ids.
    #[arg(long, requires = "ids")]
    pub mask_ids: Option<PathBuf>,
    /// Instance ids in --mask-ids (comma separated).
    #[arg(long, value_delimiter = ',', requires = "mask_ids")]
    pub ids: Vec<u16>,
    /// Intrinsics JSON: fx, fy, cx, cy; a 3×3 K; or a BOP scene_camera.json (with --image-id).
    #[arg(long, required_unless_present = "frame")]
    pub intrinsics: Option<PathBuf>,
    /// Image id: the entry of a BOP scene_camera.json, the frame of --frame, the frame of
    /// --detections and of --truth, and part of the per-object seeds (default 0).
    #[arg(long)]
    pub image_id: Option<u64>,
    /// Weights (safetensors with the model config in its metadata; docs/WEIGHTS.md). Default: the
    /// model compiled into the binary (weights/unipose9d.safetensors).
    #[arg(long, env = "UNIPOSE9D_WEIGHTS")]
    pub weights: Option<PathBuf>,
    /// Base seed: object (scene, image, instance) draws from object_seed(seed, key), the same rule
    /// as `batch` (docs/BATCH.md "Determinism"). Default: the config's seed (0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Estimator preset: paper or fast.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// EstimatorConfig JSON (missing fields take the defaults); overrides --preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Up to this many distinct, ranked pose hypotheses per object, each with a weight (the
    /// estimate's `hypotheses`; the overlay draws them fading). Overrides the config.
    #[arg(long)]
    pub hypotheses: Option<usize>,
    /// The depth is a prediction (e.g. a monocular metric-depth network); recorded in the output.
    #[arg(long)]
    pub depth_predicted: bool,
    /// Accept implausible intrinsics (principal point far outside the image, absurd focal length)
    /// and implausible object depths (median depth in a mask outside 1 cm–100 m).
    #[arg(long)]
    pub force: bool,
    /// Output pose JSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the RGB image with each object's box and axes (red x, green y, blue z).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Also write a rerun recording (.rrd): camera, RGB, depth, each object's points, box and axes
    /// (entities: docs/CLI.md). Needs a build with the `viz` feature (`--features cli,viz`).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
    /// Ground truth to compare with: a BOP dataset folder (scene folders + models_info.json, as
    /// written by `unipose9d synth`). Prints each estimate next to its ground truth with the
    /// symmetry-aware rotation error, the translation error and the box IoU, and adds them to the
    /// JSON (`truth`).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Scene of --truth (default: its only/first scene).
    #[arg(long, requires = "truth")]
    pub truth_scene: Option<u64>,
    /// Ground-truth instance (index in scene_gt.json) of each object, in --mask order, comma
    /// separated (default: 0, 1, 2, …).
    #[arg(long, value_delimiter = ',', requires = "truth")]
    pub truth_inst: Vec<u64>,
    #[command(flatten)]
    pub kernels: super::kernels::KernelArgs,
}

#[derive(Serialize)]
struct Output {
    schema: &'static str,
    schema_version: u32,
    unipose9d_version: &'static str,
    inputs: Inputs,
    config: EstimatorConfig,
    /// What the network ran on (precision, bf16 path: amx / avx512-bf16 / f32 fallback).
    kernels: unipose9d::model::kernels::select::KernelReport,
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

/// One object: the library's record (shared with the Python binding's `to_dict()`) and, with
/// ground truth, the comparison.
#[derive(Serialize)]
struct ObjectOut {
    #[serde(flatten)]
    record: ObjectRecord,
    /// The seed this object drew from: object_seed(config seed, (scene, image, instance)).
    seed: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<TruthComparison>,
}

/// Ground-truth records for the masks, in mask order (`--truth`, `--truth-scene`,
/// `--truth-inst`). The ground-truth frame must be the input frame
/// ([`truth::check_input_frame`]); otherwise it is an error (never a comparison with another
/// scene).
fn load_truth(
    args: &EstimateArgs,
    frame: &Frame,
    rgb: &Path,
    n: usize,
) -> anyhow::Result<Option<Vec<GtRecord>>> {
    let Some(dir) = &args.truth else {
        return Ok(None);
    };
    let gt = GroundTruth::open(dir)?;
    let scene = match args.truth_scene {
        Some(s) => s.to_string(),
        None => gt.first_scene()?,
    };
    let im = args.image_id.unwrap_or(0);
    if let Some(rec) = gt.frame_of(&scene, im) {
        truth::check_input_frame(dir, rec, frame, rgb).map_err(|e| anyhow!("--truth {e}"))?;
    }
    let insts: Vec<u64> = if args.truth_inst.is_empty() {
        (0..n as u64).collect()
    } else if args.truth_inst.len() == n {
        args.truth_inst.clone()
    } else {
        bail!(
            "--truth-inst has {} entries for {n} objects",
            args.truth_inst.len()
        );
    };
    Ok(Some(gt.instances(&scene, im, &insts)?))
}

fn print_comparison(objects: &[ObjectOut]) -> anyhow::Result<()> {
    let v3 = |v: [f64; 3], k: f64| format!("({:7.3} {:7.3} {:7.3})", v[0] * k, v[1] * k, v[2] * k);
    for o in objects {
        let Some(t) = &o.truth else { continue };
        outln!(
            "object {} ({}, {}):",
            o.record.index,
            t.class_name,
            o.record.mask
        );
        match &o.record.camera_from_object {
            Some(p) => {
                outln!(
                    "  estimate      t = {} m  size = {} cm",
                    v3(p.translation.to_array(), 1.0),
                    v3(p.size.to_array(), 100.0)
                );
                outln!(
                    "  ground truth  t = {} m  size = {} cm",
                    v3(t.translation, 1.0),
                    v3(t.size, 100.0)
                );
                outln!(
                    "  errors: rotation {:.1}° (symmetry-aware), translation {:.2} cm, size {:.2} cm, IoU {:.2}",
                    t.rotation_error_deg.unwrap_or(f64::NAN),
                    t.translation_error_cm.unwrap_or(f64::NAN),
                    t.size_error_cm.unwrap_or(f64::NAN),
                    t.iou.unwrap_or(f64::NAN)
                );
            }
            None => outln!(
                "  no estimate; ground truth t = {} m  size = {} cm",
                v3(t.translation, 1.0),
                v3(t.size, 100.0)
            ),
        }
    }
    Ok(())
}

fn load_masks(args: &EstimateArgs, frame: &Frame) -> anyhow::Result<Vec<Mask>> {
    let (w, h) = (frame.width(), frame.height());
    let mut masks = Vec::new();
    for p in &args.mask {
        masks.push(io::load_mask_sized(p, w, h)?);
    }
    if let Some(p) = &args.mask_ids {
        for &id in &args.ids {
            masks.push(io::load_mask_id_sized(p, id, w, h)?);
        }
    }
    if masks.is_empty() {
        bail!("no objects: give --mask (repeatable) or --mask-ids with --ids");
    }
    Ok(masks)
}

/// The masks of one frame's detections (`--detections`), in file order; `scene`/`im` pick the
/// frame (`None`: the file must hold one frame only). Returns the masks and the frame's ids.
fn detection_masks(
    path: &Path,
    scene: Option<u64>,
    im: Option<u64>,
    frame: &Frame,
) -> anyhow::Result<(Vec<Mask>, u64, u64)> {
    use unipose9d::tools::dataset::detections::{by_frame, load_detections};
    let by = by_frame(load_detections(path)?);
    let picked: Vec<_> = by
        .iter()
        .filter(|((s, i), _)| scene.is_none_or(|x| x == *s) && im.is_none_or(|x| x == *i))
        .collect();
    let ((s, i), dets) = match picked.as_slice() {
        [one] => *one,
        [] => bail!(
            "{}: no detections for scene {} image {}",
            path.display(),
            scene.map_or("(any)".into(), |s| s.to_string()),
            im.map_or("(any)".into(), |i| i.to_string())
        ),
        many => bail!(
            "{}: detections for {} frames; pick one with --scene-id and --image-id",
            path.display(),
            many.len()
        ),
    };
    let masks = dets
        .iter()
        .enumerate()
        .map(|(k, d)| {
            let m = d
                .mask
                .load(frame.width(), frame.height())
                .with_context(|| {
                    format!("{}: detection {k} of scene {s} image {i}", path.display())
                })?;
            Ok(match &d.mask {
                unipose9d::tools::dataset::MaskSource::File(_)
                | unipose9d::tools::dataset::MaskSource::InstanceId { .. } => m,
                _ => m.with_source(format!("{}[{k}]", path.display())),
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok((masks, *s, *i))
}

/// The estimator settings of `--config` (or the preset), checked against the weights' model
/// config before any work: a `preprocess.image_size` given in the file must be the weights'
/// (the network only runs at its own size). Shared by `estimate` and `batch`.
pub fn load_config(
    config: Option<&Path>,
    preset: &str,
    weights: Option<&Path>,
) -> anyhow::Result<EstimatorConfig> {
    let Some(p) = config else {
        return Ok(EstimatorConfig::preset(preset)?);
    };
    let cfg = EstimatorConfig::from_json_file(p)?;
    let given = std::fs::read_to_string(p)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.pointer("/preprocess/image_size").and_then(|x| x.as_u64()));
    if let Some(size) = given {
        let name = super::weights::describe(weights);
        let header = match weights {
            Some(w) => unipose9d::model::loader::read_header(w)?,
            None => super::weights::embedded_header()?,
        };
        if let Some(model) = header.config(Path::new(&name))?
            && size != model.image_size as u64
        {
            bail!(
                "{}: preprocess.image_size = {size} conflicts with the weights {} (image_size {}); \
                 drop it from the config (the weights' size is used)",
                p.display(),
                name,
                model.image_size
            );
        }
    }
    Ok(cfg)
}

fn config(args: &EstimateArgs) -> anyhow::Result<EstimatorConfig> {
    let mut cfg = load_config(
        args.config.as_deref(),
        &args.preset,
        args.weights.as_deref(),
    )?;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(m) = args.hypotheses {
        cfg.hypotheses = m;
    }
    args.kernels.apply(&mut cfg.precision, &mut cfg.kernels);
    Ok(cfg)
}

/// Encodes an RGB image as PNG into memory (written atomically by the caller).
pub fn png_bytes(img: &unipose9d::io::RgbImage) -> anyhow::Result<Vec<u8>> {
    let buf = image::RgbImage::from_raw(img.width as u32, img.height as u32, img.data.clone())
        .context("image buffer")?;
    let mut out = std::io::Cursor::new(Vec::new());
    buf.write_to(&mut out, image::ImageFormat::Png)
        .context("PNG encoding")?;
    Ok(out.into_inner())
}

fn write_overlay(path: &Path, frame: &Frame, objects: &[ObjectOut]) -> anyhow::Result<()> {
    use unipose9d::tools::overlay::{OverlayObject, draw_overlay, label};
    let items: Vec<OverlayObject> = objects
        .iter()
        .map(|o| OverlayObject {
            pose: o.record.camera_from_object,
            truth: o.truth.as_ref().map(TruthComparison::pose),
            label: label(
                o.record.index,
                o.truth.as_ref().map(|t| t.class_name.as_str()),
                o.record.estimate.as_ref().map(|e| e.inlier_ratio),
            ),
            alternatives: o.record.estimate.as_ref().map_or_else(Vec::new, |e| {
                e.hypotheses
                    .iter()
                    .skip(1)
                    .map(|h| h.camera_from_object)
                    .collect()
            }),
        })
        .collect();
    let img = draw_overlay(&frame.rgb, &frame.intrinsics, &items);
    io::write_atomic(path, &png_bytes(&img)?)
        .with_context(|| format!("cannot write overlay {}", path.display()))
}

/// Refuses implausible intrinsics and object depths unless `--force` (then they only warn).
fn check_plausible(force: bool, frame: &Frame, masks: &[Mask]) -> anyhow::Result<()> {
    let mut problems = Vec::new();
    if let Err(e) = frame.check_plausible() {
        problems.push(e.to_string());
    }
    for m in masks {
        if let Err(e) = frame.check_depth_plausible(m) {
            problems.push(e.to_string());
        }
    }
    if problems.is_empty() {
        return Ok(());
    }
    if force {
        for p in &problems {
            eprintln!("warning (--force): {p}");
        }
        return Ok(());
    }
    bail!("{}\n(pass --force to estimate anyway)", problems.join("\n"))
}

/// Writes the rerun recording of `--rrd` (entities: `unipose9d::tools::viz`).
#[cfg(feature = "viz")]
fn write_rrd(
    path: &Path,
    frame: &Frame,
    masks: &[Mask],
    objects: &[ObjectOut],
    opts: &unipose9d::tools::viz::RrdOptions,
) -> anyhow::Result<()> {
    let objs: Vec<unipose9d::tools::viz::VizObject> = masks
        .iter()
        .zip(objects)
        .map(|(mask, o)| unipose9d::tools::viz::VizObject {
            mask,
            camera_from_object: o.record.camera_from_object,
            class: o.truth.as_ref().map(|t| t.class_name.clone()),
        })
        .collect();
    unipose9d::tools::viz::write_rrd(path, frame, &objs, opts)
        .with_context(|| format!("cannot write rerun recording {}", path.display()))
}

/// Without the `viz` feature `--rrd` is refused before any work (never silently ignored).
#[cfg(not(feature = "viz"))]
fn check_rrd(args: &EstimateArgs) -> anyhow::Result<()> {
    if let Some(p) = &args.rrd {
        bail!(
            "--rrd {}: this unipose9d was built without the viz feature; rebuild with --features cli,viz",
            p.display()
        );
    }
    Ok(())
}

#[cfg(feature = "viz")]
fn check_rrd(_: &EstimateArgs) -> anyhow::Result<()> {
    Ok(())
}

/// What one run estimates: the frame, its masks, the ground truth to compare with (if any), and
/// the file names for the output.
struct Job {
    frame: Frame,
    masks: Vec<Mask>,
    /// Each object's key `(scene, image, instance)`, as `batch` forms it; its seed is
    /// `object_seed(seed, key)`.
    keys: Vec<unipose9d::tools::batch::RecordKey>,
    truth: Option<Vec<GtRecord>>,
    rgb: PathBuf,
    depth: PathBuf,
    depth_scale: f64,
    /// Image id of the frame (BOP `im_id`, or --image-id; 0 when unknown).
    image_id: u64,
}

/// `--frame`: one frame of a BOP dataset, all its objects (the objects, keys and so seeds of a
/// `batch` run over it), its ground truth.
fn bop_job(args: &EstimateArgs, dir: &Path) -> anyhow::Result<Job> {
    let gt = GroundTruth::open(dir)?;
    let rec = gt.frame(args.scene_id, args.image_id)?;
    let frame = rec.load()?.with_depth_predicted(args.depth_predicted);
    if rec.objects.is_empty() {
        bail!(
            "{}: scene {} image {} has no objects",
            dir.display(),
            rec.scene_id,
            rec.im_id
        );
    }
    let job = unipose9d::tools::batch::frame_job(&gt.dataset, rec);
    let (masks, keys, truth) = match &args.detections {
        // Detections replace the ground-truth masks; instance k = the k-th detection of the frame
        // (as in `batch`), so there is no ground truth to pair them with.
        Some(p) => {
            let (masks, _, _) = detection_masks(p, Some(rec.scene_id), Some(rec.im_id), &frame)?;
            let (scene, im, _) = job.frame_key();
            let keys = (0..masks.len() as u64)
                .map(|k| (scene.clone(), im, Some(k)))
                .collect();
            (masks, keys, None)
        }
        None => {
            let masks = job
                .objects
                .iter()
                .map(|o| o.mask.load(frame.width(), frame.height()))
                .collect::<Result<Vec<_>, _>>()?;
            let keys = job.keys();
            let truth = gt.for_keys(&keys);
            (masks, keys, truth)
        }
    };
    Ok(Job {
        frame,
        masks,
        keys,
        truth,
        rgb: rec.rgb_path.clone(),
        depth: rec.depth_path.clone(),
        depth_scale: rec.camera.map_or(1.0, |c| c.depth_scale),
        image_id: rec.im_id,
    })
}

/// Separate files (--rgb, --depth, --intrinsics, --mask…, optional --truth).
fn file_job(args: &EstimateArgs) -> anyhow::Result<Job> {
    let (Some(rgb), Some(depth), Some(intrinsics)) = (&args.rgb, &args.depth, &args.intrinsics)
    else {
        bail!("give --rgb, --depth and --intrinsics, or --frame");
    };
    let frame = Frame::load(rgb, depth, args.depth_scale, intrinsics, args.image_id)?
        .with_depth_predicted(args.depth_predicted);
    let (masks, scene, im) = match &args.detections {
        Some(p) => {
            let (m, s, i) = detection_masks(p, args.scene_id, args.image_id, &frame)?;
            (m, s, i)
        }
        None => (
            load_masks(args, &frame)?,
            args.scene_id.unwrap_or(0),
            args.image_id.unwrap_or(0),
        ),
    };
    let truth = load_truth(args, &frame, rgb, masks.len())?;
    // The instance of object k: its --truth-inst entry when given, else k.
    let scene = unipose9d::tools::eval::record::canonical_scene_id(&scene.to_string());
    let keys = (0..masks.len())
        .map(|k| {
            let inst = args.truth_inst.get(k).copied().unwrap_or(k as u64);
            (scene.clone(), im, Some(inst))
        })
        .collect();
    Ok(Job {
        frame,
        masks,
        keys,
        truth,
        rgb: rgb.clone(),
        depth: depth.clone(),
        depth_scale: args.depth_scale,
        image_id: im,
    })
}

pub fn run(args: EstimateArgs) -> anyhow::Result<()> {
    check_rrd(&args)?;
    let cfg = config(&args)?;
    let job = match &args.frame {
        Some(dir) => bop_job(&args, dir)?,
        None => file_job(&args)?,
    };
    let Job {
        frame,
        masks,
        keys,
        truth,
        rgb,
        depth,
        depth_scale,
        image_id,
    } = job;
    // Outputs are checked before the work: none may be an input or another output.
    let mut inputs: Vec<&Path> = vec![rgb.as_path(), depth.as_path()];
    inputs.extend(args.weights.as_deref());
    inputs.extend(args.detections.as_deref());
    inputs.extend(args.intrinsics.as_deref());
    inputs.extend(args.config.as_deref());
    inputs.extend(args.mask.iter().map(PathBuf::as_path));
    inputs.extend(args.mask_ids.as_deref());
    let mut outputs: Vec<(&str, &Path)> = vec![("--out", args.out.as_path())];
    if let Some(p) = &args.overlay {
        outputs.push(("--overlay", p.as_path()));
    }
    if let Some(p) = &args.rrd {
        outputs.push(("--rrd", p.as_path()));
    }
    io::check_output_paths(&inputs, &outputs)?;
    check_plausible(args.force, &frame, &masks)?;
    let t0 = Instant::now();
    let est = super::weights::load_estimator(args.weights.as_ref(), cfg)?;
    let load_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let seed = est.config().seed;
    let seeds: Vec<u64> = keys
        .iter()
        .map(|k| unipose9d::tools::batch::object_seed(seed, k))
        .collect();
    let results = est.estimate_with_seeds(&frame, &masks, &seeds)?;
    let estimate_s = t1.elapsed().as_secs_f64();

    let mut poses = Vec::new();
    let mut failures = Vec::new();
    let gt_of = |i: usize, p: Option<&Pose9D>| {
        truth
            .as_ref()
            .and_then(|t| t.get(i))
            .map(|g| TruthComparison::new(g, p))
    };
    let objects: Vec<ObjectOut> = results
        .into_iter()
        .zip(&masks)
        .enumerate()
        .map(|(index, (r, m))| {
            let record = ObjectRecord::new(index, &m.source, &r);
            match &r {
                Ok(e) => poses.push(
                    std::iter::once(e.camera_from_object)
                        .chain(e.hypotheses.iter().skip(1).map(|h| h.camera_from_object))
                        .collect::<Vec<_>>(),
                ),
                Err(e) => failures.push(format!("object {index} (mask {}): {e}", m.source)),
            }
            ObjectOut {
                truth: gt_of(index, record.camera_from_object.as_ref()),
                record,
                seed: seeds[index],
            }
        })
        .collect();
    let out = Output {
        schema: "unipose9d.estimate",
        schema_version: SCHEMA_VERSION,
        unipose9d_version: env!("CARGO_PKG_VERSION"),
        inputs: Inputs {
            rgb: rgb.display().to_string(),
            depth: depth.display().to_string(),
            depth_scale,
            depth_predicted: frame.depth_predicted,
            intrinsics: frame.intrinsics,
            weights: super::weights::describe(args.weights.as_deref()),
            width: frame.width(),
            height: frame.height(),
        },
        config: est.config().clone(),
        kernels: est.kernels().report(),
        objects,
        load_s,
        estimate_s,
    };
    print_comparison(&out.objects)?;
    let json = serde_json::to_string_pretty(&out)? + "\n";
    io::write_atomic(&args.out, json.as_bytes())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if let Some(p) = &args.overlay {
        write_overlay(p, &frame, &out.objects)?;
    }
    #[cfg(feature = "viz")]
    if let Some(p) = &args.rrd {
        let opts = unipose9d::tools::viz::RrdOptions {
            frame_index: i64::try_from(image_id).unwrap_or(i64::MAX),
            max_depth: est.config().preprocess.max_depth,
        };
        write_rrd(p, &frame, &masks, &out.objects, &opts)?;
    }
    #[cfg(not(feature = "viz"))]
    let _ = image_id;
    outln!(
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
