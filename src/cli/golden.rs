//! `unipose9d golden DIR`: runs every golden conformance case under DIR (or the case DIR itself)
//! and prints, per stage, the max abs and max relative error against its tolerance and, on
//! failure, the first bad element. Exits non-zero when any case fails or is skipped.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use unipose9d::tools::conformance::{case_dirs, run_case_with};

use super::kernels::KernelArgs;

#[derive(Args)]
pub struct GoldenArgs {
    /// A golden case folder (with case.json) or a folder of cases (e.g. conformance/cases).
    pub dir: PathBuf,
    /// Do not fail on cases whose kind this runner does not handle (they are still listed).
    #[arg(long)]
    pub allow_skipped: bool,
    /// Use this safetensors weights file instead of each case's own weights.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// `--precision bf16` compares every stage under the case's bf16 tolerances.
    #[command(flatten)]
    pub kernels: KernelArgs,
}

/// Peak resident set size of this process (Linux `VmHWM`), in bytes.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

pub fn run(args: GoldenArgs) -> anyhow::Result<()> {
    let dirs = case_dirs(&args.dir)?;
    if dirs.is_empty() {
        bail!(
            "{}: no golden cases (no case.json found)",
            args.dir.display()
        );
    }
    let (mut failed, mut skipped, mut passed) = (Vec::new(), Vec::new(), 0usize);
    let kernels = args.kernels.kernels();
    for dir in &dirs {
        let rep = run_case_with(dir, args.weights.as_deref(), &kernels)
            .with_context(|| format!("case {}", dir.display()))?;
        println!(
            "case {} ({}, {:?} on {}) — {}",
            rep.name,
            rep.kind,
            rep.precision,
            rep.path.name(),
            dir.display()
        );
        if let Some(why) = &rep.skipped {
            println!("  SKIPPED: {why}");
            skipped.push(rep.name.clone());
            continue;
        }
        for s in &rep.stages {
            for line in s.to_string().lines() {
                println!("  {line}");
            }
        }
        if rep.passed() {
            passed += 1;
        } else {
            failed.push(rep.name.clone());
        }
    }
    println!(
        "{passed} passed, {} failed, {} skipped",
        failed.len(),
        skipped.len()
    );
    if let Some(rss) = peak_rss_bytes() {
        println!("peak RSS {:.1} MB", rss as f64 / 1e6);
    }
    if !failed.is_empty() {
        bail!("golden cases failed: {}", failed.join(", "));
    }
    if !skipped.is_empty() && !args.allow_skipped {
        bail!(
            "golden cases skipped (kind not handled): {} (pass --allow-skipped to accept)",
            skipped.join(", ")
        );
    }
    Ok(())
}
