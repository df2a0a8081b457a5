//! `unipose9d calibrate`: fit the per-object confidence model (`unipose9d::geometry::confidence`)
//! on a calibration split and write a copy of the weights with it in the safetensors metadata
//! (`unipose9d.confidence`; tensors unchanged). The records are `batch` results written with
//! the same weights (they carry the `signals`); each is labelled within 10° 5 cm against the
//! ground truth exactly as `eval --protocol accuracy` scores it (`docs/EVAL.md` "Confidence",
//! `weights/README.md` "Confidence").

use std::path::PathBuf;

use anyhow::{Context, bail};
use unipose9d::geometry::confidence::{
    ConfidenceModel, FEATURE_NAMES, META_CONFIDENCE, expected_calibration_error,
};
use unipose9d::tools::eval::dataset_gt::load_class_map;
use unipose9d::tools::eval::protocols::EvalConfig;
use unipose9d::tools::eval::protocols::confidence::labelled;
use unipose9d::tools::eval::record::{PredictionRecord, SCHEMA_VERSION, read_jsonl};

#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// Results JSONL of the calibration split from `batch` with the weights being calibrated (the
    /// records carry `signals`).
    #[arg(long)]
    pub results: PathBuf,
    /// Ground truth of the calibration split: a BOP split folder or a ground-truth JSONL file (as
    /// eval --dataset).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Dataset layout (default: bop when a subfolder has scene_camera.json, else nocs).
    #[arg(long)]
    pub format: Option<String>,
    /// JSON map {obj_id: class name} for BOP datasets (as eval --classes).
    #[arg(long)]
    pub classes: Option<PathBuf>,
    /// Weights to copy (safetensors). Default: the model compiled into the binary.
    #[arg(long, env = "UNIPOSE9D_WEIGHTS")]
    pub weights: Option<PathBuf>,
    /// Output weights: a copy of --weights with the fitted model in its metadata.
    #[arg(long)]
    pub out: PathBuf,
    /// L2 penalty on the standardized coefficients.
    #[arg(long, default_value_t = 1.0)]
    pub l2: f64,
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let preds: Vec<PredictionRecord> = read_jsonl(&args.results)?;
    if let Some(p) = preds.iter().find(|p| p.schema_version > SCHEMA_VERSION) {
        bail!(
            "{}: schema_version {} is newer than this build understands ({SCHEMA_VERSION})",
            args.results.display(),
            p.schema_version
        );
    }
    let name = args
        .dataset
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let classes = args.classes.as_deref().map(load_class_map).transpose()?;
    let (gts, _) = super::eval::load_ground_truth(
        &args.dataset,
        args.format.as_deref(),
        classes.as_ref(),
        &name,
    )?;
    let cfg = EvalConfig {
        class_map: classes.unwrap_or_default(),
        ..EvalConfig::default()
    };
    let pairs = labelled(&cfg, &gts, &preds);
    let (signals, hits): (Vec<_>, Vec<bool>) = pairs
        .iter()
        .filter_map(|l| l.signals.map(|s| (s, l.hit)))
        .unzip();
    if signals.is_empty() {
        bail!(
            "{}: none of the {} objects paired with a ground truth of {} carries `signals`; run \
             `unipose9d batch` with this build to write them",
            args.results.display(),
            pairs.len(),
            args.dataset.display()
        );
    }
    if signals.len() < pairs.len() {
        eprintln!(
            "warning: {} of {} paired objects have no signals and are left out",
            pairs.len() - signals.len(),
            pairs.len()
        );
    }
    let positives = hits.iter().filter(|h| **h).count();
    if positives == 0 || positives == hits.len() {
        eprintln!(
            "warning: all {} objects are {} 10° 5 cm; the model can only learn that rate",
            hits.len(),
            if positives == 0 { "outside" } else { "within" }
        );
    }
    let model = ConfidenceModel::fit(&signals, &hits, args.l2).context("fitting the confidence")?;

    let (bytes, source): (std::borrow::Cow<'static, [u8]>, String) = match &args.weights {
        Some(p) => (
            std::fs::read(p)
                .with_context(|| format!("reading weights {}", p.display()))?
                .into(),
            p.display().to_string(),
        ),
        None => (embedded_bytes()?.into(), super::weights::describe(None)),
    };
    let src = std::path::Path::new(&source);
    // The input must be loadable weights (config and tensors), not just a safetensors file.
    unipose9d::model::loader::header_from_bytes(&bytes, src)?
        .config(src)?
        .with_context(|| format!("{source}: no model config in the metadata"))?;
    let out = unipose9d::model::loader::with_metadata(
        &bytes,
        src,
        &[(META_CONFIDENCE, model.to_json()?)],
    )?;
    // What a load will read back.
    let back = unipose9d::model::loader::header_from_bytes(&out, &args.out)?;
    ConfidenceModel::from_metadata(&back.metadata, &args.out)?;
    unipose9d::io::write_atomic(&args.out, &out)?;

    let p: Vec<f64> = signals.iter().map(|s| model.predict(s)).collect();
    let ece = expected_calibration_error(&p, &hits);
    outln!(
        "fitted the confidence on {} objects of {} ({} within 10° 5 cm, {:.1} %), {} Newton iterations, l2 {}",
        hits.len(),
        args.dataset.display(),
        positives,
        100.0 * positives as f64 / hits.len() as f64,
        model.fit.iterations,
        args.l2
    );
    outln!("| feature | mean | scale | coefficient |\n|---|---|---|---|");
    for (j, f) in FEATURE_NAMES.iter().enumerate() {
        outln!(
            "| {f} | {:.4} | {:.4} | {:+.4} |",
            model.mean[j],
            model.scale[j],
            model.coef[j]
        );
    }
    outln!("| intercept | | | {:+.4} |", model.intercept);
    outln!("ECE on the calibration data: {ece:.4}");
    outln!(
        "wrote {} ({source} with metadata {META_CONFIDENCE})",
        args.out.display()
    );
    Ok(())
}

#[cfg(feature = "embedded-weights")]
fn embedded_bytes() -> anyhow::Result<&'static [u8]> {
    Ok(unipose9d::model::embedded::DEFAULT_WEIGHTS)
}

#[cfg(not(feature = "embedded-weights"))]
fn embedded_bytes() -> anyhow::Result<&'static [u8]> {
    bail!("no weights: give --weights FILE or set UNIPOSE9D_WEIGHTS")
}
