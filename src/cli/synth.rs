//! `unipose9d synth`: synthetic RGB-D scenes with exact 9D ground truth in BOP layout
//! (see `docs/SYNTH.md`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use unipose9d::tools::synth::{NocsFormat, RgbFormat, SynthConfig, generate};

#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    /// Output dataset folder (created; scene folders `000000/`, … and `models_info.json`).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of scenes.
    #[arg(long, default_value_t = 10)]
    pub scenes: usize,
    /// Seed; scene i is drawn from (seed, i), so the output does not depend on the thread count.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Preset: default (realistic sensor noise), clean (no noise, 0.1 mm depth unit), small (320×240),
    /// d4xx (RealSense D4xx-like stereo depth noise).
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// JSON config file (a `SynthConfig`; missing fields take the defaults). Overrides --preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Image width (overrides the preset).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height (overrides the preset).
    #[arg(long)]
    pub height: Option<u32>,
    /// Views per scene (overrides the preset).
    #[arg(long)]
    pub views: Option<usize>,
    /// Disable all sensor noise (exact depth and colour).
    #[arg(long)]
    pub no_noise: bool,
    /// Store NOCS maps as float32 .npy instead of 16-bit PNG.
    #[arg(long)]
    pub nocs_npy: bool,
    /// Store colour images as JPEG (quality 95) instead of PNG.
    #[arg(long)]
    pub rgb_jpg: bool,
    /// Also write preview/ mosaics (colour, depth, NOCS, instances).
    #[arg(long)]
    pub preview: bool,
    /// Worker threads (default: rayon's choice, RAYON_NUM_THREADS or the core count).
    #[arg(long)]
    pub threads: Option<usize>,
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let mut cfg = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read synth config {}", path.display()))?;
            serde_json::from_str::<SynthConfig>(&text)
                .with_context(|| format!("{}: not a valid synth config", path.display()))?
        }
        None => SynthConfig::preset(&args.preset)?,
    };
    if let Some(w) = args.width {
        cfg.width = w;
    }
    if let Some(h) = args.height {
        cfg.height = h;
    }
    if let Some(v) = args.views {
        cfg.views_per_scene = v;
    }
    if args.no_noise {
        cfg.noise.enabled = false;
    }
    if args.nocs_npy {
        cfg.nocs_format = NocsFormat::Npy;
    }
    if args.rgb_jpg {
        cfg.rgb_format = RgbFormat::Jpg;
    }
    if args.preview {
        cfg.write_preview = true;
    }
    cfg.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .context("cannot start the worker threads")?;
    let start = Instant::now();
    let summary = pool.install(|| generate(&args.out, args.scenes, args.seed, &cfg))?;
    let secs = start.elapsed().as_secs_f64();
    outln!(
        "wrote {} scenes ({} images, {} objects) at {}×{} to {} in {:.2} s: {:.2} scenes/s on {} threads",
        summary.scenes,
        summary.images,
        summary.objects,
        cfg.width,
        cfg.height,
        args.out.display(),
        secs,
        summary.scenes as f64 / secs.max(1e-9),
        pool.current_num_threads()
    );
    let per: Vec<String> = summary
        .per_category
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    outln!("objects per category: {}", per.join(", "));
    Ok(())
}
