//! `unipose9d solve --input pairs.json [--seed S] [--out pose.json]`: the pose solver alone
//! (CONVENTIONS §8, `geometry::solve_pairs`), for debugging and for users with their own NOCS predictor.
//!
//! Input: a JSON object with equal-length arrays `points_1`, `points_2` (observed camera-frame
//! points of each pair, metres), `nocs_1`, `nocs_2` (predicted NOCS) and `sizes` (predicted metric
//! box size per pair), each element `[x, y, z]`; optional `config` (any `RansacConfig` field:
//! `hypotheses`, `hops`, `tau0`, `tau0_factor`, …) and optional `draws` (replay: `[hop][h] = [a, b]`
//! kept-pair indices, which replaces the seeded draws). Output: [`SolveOutput`] as JSON, printed
//! to stdout, or written to `--out` (then stdout gets a one-line summary).

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use unipose9d::Error;
use unipose9d::geometry::{HopReport, PairInput, RansacConfig, solve_pairs, solve_pairs_replay};

/// Version of the output JSON layout.
pub const SCHEMA_VERSION: u32 = 1;

#[derive(clap::Args, Debug)]
pub struct SolveArgs {
    /// Pairs JSON (points_1, points_2, nocs_1, nocs_2, sizes; optional config, draws).
    #[arg(long)]
    pub input: PathBuf,
    /// Seed of the RANSAC hypothesis draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the pose JSON here instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SolveInput {
    points_1: Vec<[f64; 3]>,
    points_2: Vec<[f64; 3]>,
    nocs_1: Vec<[f64; 3]>,
    nocs_2: Vec<[f64; 3]>,
    sizes: Vec<[f64; 3]>,
    #[serde(default)]
    config: RansacConfig,
    #[serde(default)]
    draws: Option<Vec<Vec<[usize; 2]>>>,
    /// Free-form provenance (ignored by the solver; `samples/pairs.json` documents itself here).
    #[serde(default, rename = "_comment")]
    _comment: Option<serde_json::Value>,
}

/// The `solve` output (schema version [`SCHEMA_VERSION`]).
#[derive(Serialize, Deserialize, Debug)]
pub struct SolveOutput {
    pub schema_version: u32,
    /// Row-major 3×3 rotation, object → camera.
    pub rotation: [[f64; 3]; 3],
    /// Metres.
    pub translation: [f64; 3],
    /// Metric box size, metres.
    pub size: [f64; 3],
    /// The rotation as `[w, x, y, z]`.
    pub quaternion_wxyz: [f64; 4],
    pub inlier_ratio: f64,
    pub inliers: usize,
    pub weak: bool,
    pub kept_pairs: usize,
    pub dropped_pairs: usize,
    pub tau0: f64,
    pub hops: Vec<HopReport>,
    pub best_hop: Option<usize>,
    /// None when replayed draws were used.
    pub seed: Option<u64>,
    /// Inlier mask over the input pairs as a string of `0`/`1`, one character per pair.
    pub inlier_mask: String,
}

/// Largest number of pairs `solve` accepts.
const MAX_PAIRS: usize = 1 << 20;

fn read_input(path: &Path) -> Result<SolveInput, Error> {
    let bytes = unipose9d::io::read_file(path)?;
    let input: SolveInput = serde_json::from_slice(&bytes)
        .map_err(|e| Error::bad_file(path, format!("not a pairs JSON: {e}")))?;
    if input.sizes.len() > MAX_PAIRS {
        return Err(Error::bad_file(
            path,
            format!("{} pairs, over the limit of {MAX_PAIRS}", input.sizes.len()),
        ));
    }
    for (name, v) in [
        ("points_1", &input.points_1),
        ("points_2", &input.points_2),
        ("nocs_1", &input.nocs_1),
        ("nocs_2", &input.nocs_2),
    ] {
        if let Some(i) = v.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
            return Err(Error::bad_file(
                path,
                format!("{name}[{i}] = {:?} is not finite", v[i]),
            ));
        }
    }
    if let Some(i) = input
        .sizes
        .iter()
        .position(|s| s.iter().any(|x| !(x.is_finite() && *x > 0.0)))
    {
        return Err(Error::bad_file(
            path,
            format!(
                "sizes[{i}] = {:?}: a box size must be finite and positive (metres)",
                input.sizes[i]
            ),
        ));
    }
    input
        .config
        .validate()
        .map_err(|e| Error::bad_file(path, format!("config: {e}")))?;
    Ok(input)
}

pub fn run(args: SolveArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        unipose9d::io::check_output_paths(&[args.input.as_path()], &[("--out", out.as_path())])?;
    }
    let input = read_input(&args.input)?;
    let pairs = PairInput {
        points_1: &input.points_1,
        points_2: &input.points_2,
        nocs_1: &input.nocs_1,
        nocs_2: &input.nocs_2,
        sizes: &input.sizes,
    };
    let (solution, seed) = match &input.draws {
        Some(draws) => (solve_pairs_replay(&pairs, &input.config, draws), None),
        None => {
            let mut rng = unipose9d::rng::seeded(args.seed);
            (
                solve_pairs(&pairs, &input.config, &mut rng),
                Some(args.seed),
            )
        }
    };
    let s = solution.with_context(|| format!("{}: cannot solve the pose", args.input.display()))?;
    let pose = s.camera_from_object;
    let out = SolveOutput {
        schema_version: SCHEMA_VERSION,
        rotation: pose.rotation_rows(),
        translation: pose.translation.to_array(),
        size: pose.size.to_array(),
        quaternion_wxyz: pose.quaternion_wxyz(),
        inlier_ratio: s.inlier_ratio,
        inliers: s.inliers,
        weak: s.weak,
        kept_pairs: s.kept_pairs,
        dropped_pairs: s.dropped_pairs,
        tau0: s.tau0,
        hops: s.hops,
        best_hop: s.best_hop,
        seed,
        inlier_mask: s
            .inlier_mask
            .iter()
            .map(|&m| if m { '1' } else { '0' })
            .collect(),
    };
    let json = serde_json::to_string_pretty(&out)?;
    match &args.out {
        Some(path) => {
            unipose9d::io::write_atomic(path, (json + "\n").as_bytes())?;
            outln!(
                "translation {:?} m, size {:?} m, inlier ratio {:.3}{} -> {}",
                out.translation,
                out.size,
                out.inlier_ratio,
                if out.weak { " (WEAK)" } else { "" },
                path.display()
            );
        }
        None => outln!("{json}"),
    }
    if out.weak {
        eprintln!(
            "warning: weak solution: inlier ratio {:.3} is under {}",
            out.inlier_ratio, input.config.weak_ratio
        );
    }
    Ok(())
}
