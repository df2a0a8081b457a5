//! `unipose9d eval`: score a results JSONL against a dataset's ground truth under one benchmark
//! protocol; writes `report.json`, `report.md` and PNG plots (see `docs/EVAL.md`).

use std::path::PathBuf;

use anyhow::{Context, bail};
use unipose9d::tools::dataset::{Dataset, DatasetOptions, Format};
use unipose9d::tools::eval::dataset_gt::{gt_records, load_class_map};
use unipose9d::tools::eval::protocols::{Compat, EvalConfig, Protocol, evaluate};
use unipose9d::tools::eval::record::{
    GtRecord, PredictionRecord, SCHEMA_VERSION, canonical_scene_id, read_jsonl,
};
use unipose9d::tools::eval::{IouMode, plot};

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum ProtocolArg {
    /// NOCS REAL275 / HouseCat6D: IoU25/50/75 and 5°2cm … 10°5cm mAP.
    Nocs,
    /// PACE: IoU25/50, AP@0:20°, 0:60°, 0:5 cm, 0:15 cm and the joint sweeps.
    Pace,
    /// Omni6DPose: AUC@IoU25/50/75 and VUS at 5°2cm … 10°5cm.
    Omni6d,
    /// YCB-Video / HOPE: median rotation error, Acc@5°, Acc@2 cm.
    Xdomain,
    /// Per-object accuracy per class: median rotation/translation error, IoU25/50, 5°2cm, 10°5cm.
    Accuracy,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum IouArg {
    /// True oriented-box IoU (default).
    Exact,
    /// The official NOCS evaluation code (not a box IoU; the published REAL275 numbers use it).
    Nocs,
    /// IoU of the camera-frame axis-aligned bounding boxes.
    Aabb,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum CompatArg {
    /// Our conventions (exact symmetric rotation errors, ties in input order).
    Ours,
    /// Each benchmark's own evaluation code (Omni6DPose 3.6° calibration, PACE 10° symmetry
    /// steps, `argsort[::-1]` tie order); docs/EVAL.md.
    Official,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Results JSONL: one prediction record per line (schema in docs/EVAL.md).
    #[arg(long)]
    pub results: PathBuf,
    /// Ground truth: a BOP split folder (scene folders with scene_gt.json) or a ground-truth JSONL
    /// file (one GtRecord per line).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Benchmark protocol.
    #[arg(long, value_enum)]
    pub protocol: ProtocolArg,
    /// Use the official NOCS IoU (as in published REAL275/HouseCat6D tables).
    #[arg(long)]
    pub nocs_iou: bool,
    /// IoU definition (overrides --nocs-iou).
    #[arg(long, value_enum)]
    pub iou: Option<IouArg>,
    /// Dataset layout (default: bop when a subfolder has scene_camera.json, else nocs).
    #[arg(long)]
    pub format: Option<String>,
    /// JSON map {obj_id: class name} for BOP datasets (default: models_info "category", else
    /// obj_<id>). Predictions are scored under the class of their obj_id in this map, else under
    /// their ground truth's class (never under the record's own class_name when a ground truth
    /// matches).
    #[arg(long)]
    pub classes: Option<PathBuf>,
    /// Conventions: ours, or official (each benchmark's own code, for comparison with published
    /// tables; docs/EVAL.md "Deliberate differences").
    #[arg(long, value_enum, default_value = "ours")]
    pub compat: CompatArg,
    /// Method name in the tables.
    #[arg(long, default_value = "Ours")]
    pub method: String,
    /// Dataset name in the reports (default: the dataset folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Output folder (created): report.json, report.md, *.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Drop ground truths whose visible fraction (BOP scene_gt_info `visib_fract`) is below this
    /// (BOP's targets use 0.1); their predictions are ignored. Default: keep all.
    #[arg(long)]
    pub min_visib: Option<f64>,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let mut preds: Vec<PredictionRecord> = read_jsonl(&args.results)?;
    if let Some(p) = preds.iter().find(|p| p.schema_version > SCHEMA_VERSION) {
        bail!(
            "{}: schema_version {} is newer than this build understands ({SCHEMA_VERSION})",
            args.results.display(),
            p.schema_version
        );
    }
    let name = args.name.clone().unwrap_or_else(|| {
        args.dataset
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    let classes = args.classes.as_deref().map(load_class_map).transpose()?;
    let (mut gts, gt_problems) = load_ground_truth(
        &args.dataset,
        args.format.as_deref(),
        classes.as_ref(),
        &name,
    )?;
    let mut dropped_gt = Vec::new();
    if let Some(t) = args.min_visib {
        let before = gts.len();
        gts.retain(|g| g.visib_fract.is_none_or(|v| v >= t));
        let dropped = before - gts.len();
        dropped_gt.push(format!(
            "{dropped} of {before} ground-truth objects dropped by --min-visib {t}"
        ));
        eprintln!("{}", dropped_gt[0]);
        // Their predictions must not count as false positives either.
        let keep: std::collections::HashSet<(String, u64, u64)> = gts
            .iter()
            .map(|g| (canonical_scene_id(&g.scene_id), g.im_id, g.inst_id))
            .collect();
        let frames: std::collections::HashSet<(String, u64)> =
            keep.iter().map(|(s, i, _)| (s.clone(), *i)).collect();
        preds.retain(|p| match p.inst_id {
            Some(i) => keep.contains(&(canonical_scene_id(&p.scene_id), p.im_id, i)),
            None => frames.contains(&(canonical_scene_id(&p.scene_id), p.im_id)),
        });
    }
    if gts.is_empty() {
        bail!(
            "{}: no usable ground-truth objects{}",
            args.dataset.display(),
            if gt_problems.is_empty() {
                String::new()
            } else {
                format!(":\n{}", gt_problems.join("\n"))
            }
        );
    }
    let iou_mode = match (args.iou, args.nocs_iou) {
        (Some(IouArg::Exact), _) => IouMode::Exact,
        (Some(IouArg::Nocs), _) | (None, true) => IouMode::NocsOfficial,
        (Some(IouArg::Aabb), _) => IouMode::CameraAabb,
        (None, false) => IouMode::Exact,
    };
    let cfg = EvalConfig {
        iou_mode,
        method: args.method.clone(),
        dataset: name,
        compat: match args.compat {
            CompatArg::Ours => Compat::Ours,
            CompatArg::Official => Compat::Official,
        },
        class_map: classes.unwrap_or_default(),
        ..EvalConfig::default()
    };
    let protocol = match args.protocol {
        ProtocolArg::Nocs => Protocol::Nocs,
        ProtocolArg::Pace => Protocol::Pace,
        ProtocolArg::Omni6d => Protocol::Omni6d,
        ProtocolArg::Xdomain => Protocol::Xdomain,
        ProtocolArg::Accuracy => Protocol::Accuracy,
    };
    let mut report = evaluate(protocol, &cfg, &gts, &preds);
    report.input_mut().gt_problems = gt_problems.into_iter().chain(dropped_gt).collect();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let json_path = args.out.join("report.json");
    let mut json = serde_json::to_string_pretty(&report)?;
    json.push('\n');
    unipose9d::io::write_atomic(&json_path, json.as_bytes())?;
    let md = report.markdown();
    let md_path = args.out.join("report.md");
    unipose9d::io::write_atomic(&md_path, md.as_bytes())?;
    let mut written = vec![
        json_path.display().to_string(),
        md_path.display().to_string(),
    ];
    if !args.no_plots {
        for p in report.plots() {
            let path = args.out.join(&p.file);
            plot::write_png(&p, &path)?;
            written.push(path.display().to_string());
            let svg = path.with_extension("svg");
            plot::write_svg(&p, &svg)?;
            written.push(svg.display().to_string());
        }
    }
    // The headline table (up to the per-class section) on stdout.
    let head = md.split("\n## ").next().unwrap_or(&md);
    outln!("{head}");
    eprintln!("wrote {}", written.join(", "));
    Ok(())
}

/// The ground truth of `dataset` (a GT JSONL file, or a BOP/NOCS folder of layout `format`,
/// detected when `None`) and the problems met reading it (also printed as warnings).
pub fn load_ground_truth(
    dataset: &std::path::Path,
    format: Option<&str>,
    classes: Option<&std::collections::BTreeMap<u64, String>>,
    name: &str,
) -> anyhow::Result<(Vec<GtRecord>, Vec<String>)> {
    if dataset.is_file() {
        return Ok((read_jsonl(dataset)?, Vec::new()));
    }
    let format: Format = match format {
        Some(f) => f.parse()?,
        None => detect_format(dataset),
    };
    let ds = Dataset::open(dataset, format, &DatasetOptions::default())?;
    let (gts, problems) = gt_records(&ds, name, classes);
    for p in &problems {
        eprintln!("warning: {p}");
    }
    Ok((gts, problems))
}

/// BOP when the folder (or a subfolder) has `scene_camera.json`, else NOCS.
fn detect_format(dir: &std::path::Path) -> Format {
    if dir.join("scene_camera.json").is_file() {
        return Format::Bop;
    }
    let bop = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .any(|e| e.path().join("scene_camera.json").is_file())
        })
        .unwrap_or(false);
    if bop { Format::Bop } else { Format::Nocs }
}
