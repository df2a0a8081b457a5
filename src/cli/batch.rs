//! `unipose9d batch`: estimate every object of a dataset (or of one shard of it) into a results
//! JSONL, resumable; `unipose9d merge`: join shard outputs sorted by key (`docs/BATCH.md`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use unipose9d::tools::batch::{self, BatchOptions, ResultsFile, Shard};
use unipose9d::tools::dataset::{Dataset, DatasetOptions, Format};

#[derive(clap::Args, Debug)]
pub struct BatchArgs {
    /// Dataset folder (BOP split or scene folder; NOCS folder of scenes or one scene).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Dataset layout: bop or nocs.
    #[arg(long, default_value = "bop")]
    pub format: String,
    /// Results JSONL (appended to; objects already in it are skipped).
    #[arg(long)]
    pub out: PathBuf,
    /// Weights (safetensors, docs/WEIGHTS.md). Default: the model compiled into the binary
    /// (weights/unipose9d.safetensors).
    #[arg(long, env = "UNIPOSE9D_WEIGHTS")]
    pub weights: Option<PathBuf>,
    /// Detections file (JSONL or JSON array) giving the masks instead of the dataset's ground truth.
    #[arg(long)]
    pub detections: Option<PathBuf>,
    /// This run's shard `K/N` (0-based). Default: from SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT,
    /// or JOB_COMPLETION_INDEX with UNIPOSE9D_SHARD_COUNT, else 0/1.
    #[arg(long)]
    pub shard: Option<String>,
    /// Base seed of the per-object seeds.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Estimator preset: paper or fast.
    #[arg(long, default_value = "paper")]
    pub preset: String,
    /// Pairs per object (overrides the preset and --config).
    #[arg(long)]
    pub pairs: Option<usize>,
    /// Up to this many ranked pose hypotheses per object in each record (`hypotheses`; overrides
    /// the preset and --config).
    #[arg(long)]
    pub hypotheses: Option<usize>,
    /// EstimatorConfig JSON (missing fields take the defaults); overrides --preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dataset name written in the records (default: the dataset folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Worker threads (default: all cores, or RAYON_NUM_THREADS).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar (per-object errors are still printed on stderr).
    #[arg(long)]
    pub quiet: bool,
    /// Exit 0 even when records failed or scenes could not be read (the failure summary is still
    /// printed).
    #[arg(long)]
    pub allow_failures: bool,
    /// Accept implausible intrinsics and object depths (else those objects get error records).
    #[arg(long)]
    pub force: bool,
    /// Leave `timings_ms` out of the records: two runs then write byte-identical lines.
    #[arg(long)]
    pub no_timings: bool,
    #[command(flatten)]
    pub kernels: super::kernels::KernelArgs,
}

#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// Merged output JSONL (sorted by scene, image, instance).
    pub out: PathBuf,
    /// Shard results files; on duplicate keys the last record wins.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
}

pub fn run(args: BatchArgs) -> anyhow::Result<()> {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("thread pool")?;
    }
    let format: Format = args.format.parse()?;
    let shard = match &args.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env(None)?.unwrap_or_default(),
    };
    // The output is checked before the work: not an input, in a writable folder.
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut inputs: Vec<&Path> = args.weights.iter().map(|p| p.as_path()).collect();
    inputs.extend(args.detections.as_deref());
    inputs.extend(args.config.as_deref());
    unipose9d::io::check_output_paths(&inputs, &[("--out", args.out.as_path())])?;
    let mut cfg = super::estimate::load_config(
        args.config.as_deref(),
        &args.preset,
        args.weights.as_deref(),
    )?;
    if let Some(p) = args.pairs {
        cfg.num_pairs = p;
    }
    if let Some(m) = args.hypotheses {
        cfg.hypotheses = m;
    }
    cfg.seed = args.seed;
    args.kernels.apply(&mut cfg.precision, &mut cfg.kernels);
    let ds = Dataset::open(&args.dataset, format, &DatasetOptions::default())?;
    let name = args.name.clone().unwrap_or_else(|| {
        args.dataset
            .canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_default()
    });
    let opts = BatchOptions {
        dataset_name: name,
        seed: args.seed,
        shard,
        detections: args.detections.clone(),
        force: args.force,
        no_timings: args.no_timings,
    };
    let plan = batch::plan(&ds, &opts)?;
    for p in &plan.problems {
        eprintln!("warning: {p}");
    }
    let est = super::weights::load_estimator(args.weights.as_ref(), cfg)?;
    let k = est.kernels().report();
    eprintln!(
        "precision {}: large matrix products on {}, f32 kernels on {}",
        k.precision,
        k.matmul.name(),
        k.isa
    );
    let out = ResultsFile::open(&args.out)?;
    let pending = plan.num_pending(&out.done());
    eprintln!(
        "shard {shard}: {} frames, {} objects, {} already in {}, {pending} to do",
        plan.jobs.len(),
        plan.num_objects(),
        plan.num_objects() - pending,
        args.out.display()
    );
    let pb = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(pending as u64)
    };
    pb.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} objects  {per_sec}  ETA {eta}  {msg}")
            .context("progress template")?,
    );
    pb.enable_steady_tick(Duration::from_millis(500));
    let summary = batch::run(&est, &plan, &out, &|r| {
        pb.inc(1);
        if let Some(e) = &r.error {
            // Printed also when the bar is hidden (--quiet, stderr not a terminal).
            let what = match r.inst_id {
                Some(i) => format!("object {i}"),
                None => "frame".to_string(),
            };
            pb.suspend(|| eprintln!("error: scene {} image {} {what}: {e}", r.scene_id, r.im_id));
        }
    })?;
    pb.finish_and_clear();
    eprintln!(
        "wrote {} records ({} errors), skipped {} already done → {}",
        summary.written,
        summary.failed,
        summary.skipped,
        args.out.display()
    );
    failure_summary(&args, &plan, &out)
}

/// Prints the failed records of this shard (new and already in the file) and the unreadable
/// scenes; an error (exit 1) when there are any, unless `--allow-failures`.
fn failure_summary(args: &BatchArgs, plan: &batch::Plan, out: &ResultsFile) -> anyhow::Result<()> {
    let keys: std::collections::BTreeSet<batch::RecordKey> = plan
        .jobs
        .iter()
        .flat_map(|j| {
            let frame = std::iter::once(j.frame_key()).filter(|_| j.objects.is_empty());
            frame.chain(j.objects.iter().map(|o| j.key(o)))
        })
        .collect();
    let mut failed: Vec<(batch::RecordKey, String)> = batch::read_results(out.path())?
        .into_iter()
        .filter(|r| keys.contains(&r.key()))
        .filter_map(|r| r.error.clone().map(|e| (r.key(), e)))
        .collect();
    failed.sort();
    failed.dedup_by(|a, b| a.0 == b.0);
    if failed.is_empty() && plan.problems.is_empty() {
        return Ok(());
    }
    eprintln!(
        "{} of {} records in {} failed; {} scene problem(s):",
        failed.len(),
        keys.len(),
        args.out.display(),
        plan.problems.len()
    );
    for p in &plan.problems {
        eprintln!("  {p}");
    }
    const SHOWN: usize = 20;
    for ((scene, im, inst), e) in failed.iter().take(SHOWN) {
        let inst = inst.map_or("-".to_string(), |i| i.to_string());
        eprintln!("  scene {scene} image {im} inst {inst}: {e}");
    }
    if failed.len() > SHOWN {
        eprintln!("  … and {} more", failed.len() - SHOWN);
    }
    if args.allow_failures {
        return Ok(());
    }
    bail!(
        "{} failed record(s) and {} scene problem(s) (--allow-failures accepts them)",
        failed.len(),
        plan.problems.len()
    )
}

pub fn merge(args: MergeArgs) -> anyhow::Result<()> {
    let inputs: Vec<&Path> = args.inputs.iter().map(PathBuf::as_path).collect();
    unipose9d::io::check_output_paths(&inputs, &[("merge output", args.out.as_path())])?;
    let n = batch::merge(&args.out, &args.inputs)?;
    eprintln!(
        "merged {} files → {} records in {}",
        args.inputs.len(),
        n,
        args.out.display()
    );
    Ok(())
}
