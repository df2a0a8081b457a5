//! `unipose9d golden DIR...`: runs every golden conformance case under each DIR (or the case DIR
//! itself) — network, preprocess, pipeline and pose cases — and prints, per stage, the max abs
//! and relative error against its tolerance, the margin and, on failure, the first bad element
//! (`unipose9d::tools::conformance`, `conformance/README.md`). `--junit` and `--json` write the same
//! result for CI.
//!
//! Exit status: 0 only when every selected stage of every case passed; 1 when any stage failed
//! or a case did not run (refused weights, a changed frame file, a case that cannot be loaded);
//! 2 for bad arguments. Errors are one line on stderr, never a backtrace.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use unipose9d::tools::conformance::report::{Summary, to_json, to_junit};
use unipose9d::tools::conformance::{
    CaseReport, RunOptions, case_dirs, run_case_reported, stage_matches,
};

use super::kernels::KernelArgs;

#[derive(Args)]
pub struct GoldenArgs {
    /// Golden case folders (with case.json) or folders of cases (e.g. conformance/cases).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Use these weights (safetensors from `unipose9d convert`, or the .pth/.ckpt itself)
    /// instead of each case's own; a case made from other weights is refused (see --any-weights).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Run cases with --weights even when they were made from other weights.
    #[arg(long)]
    pub any_weights: bool,
    /// Only these stages (comma separated): a full name (pose.R), a prefix before a dot (pose,
    /// dino) or a prefix ending in * (pointnet.radius*).
    #[arg(long, value_delimiter = ',')]
    pub stages: Vec<String>,
    /// Also write a JUnit XML report (one testcase per case × stage) to this file.
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Print a JSON report on stdout instead of the text report.
    #[arg(long)]
    pub json: bool,
    /// `--precision bf16` compares every network stage under the case's bf16 tolerances.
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

fn print_case(rep: &CaseReport) -> anyhow::Result<()> {
    outln!(
        "case {} ({}) — {} [precision {}, matrix products on {}]",
        rep.name,
        rep.kind,
        rep.dir.display(),
        rep.precision,
        rep.path.name()
    );
    if let Some(why) = &rep.skipped {
        outln!("  NOT RUN: {why}");
        return Ok(());
    }
    if rep.stages.is_empty() {
        outln!("  (no selected stage)");
    }
    for s in &rep.stages {
        for line in s.to_string().lines() {
            outln!("  {line}");
        }
    }
    if let Some(bad) = rep.first_bad_stage() {
        outln!("  first bad stage: {}", bad.stage);
    }
    Ok(())
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "localhost".to_string())
}

/// Runs the command; `Ok(false)` when a case failed (exit 1).
pub fn run(args: GoldenArgs) -> anyhow::Result<bool> {
    let mut dirs = Vec::new();
    for d in &args.dirs {
        let found = case_dirs(d).with_context(|| format!("{}", d.display()))?;
        if found.is_empty() {
            bail!("{}: no golden cases (no case.json found)", d.display());
        }
        dirs.extend(found);
    }
    if let Some(w) = &args.weights
        && !w.is_file()
    {
        bail!("--weights {}: no such file", w.display());
    }
    let mut opts = RunOptions {
        weights: args.weights.clone(),
        any_weights: args.any_weights,
        stages: args.stages.clone(),
        ..RunOptions::default()
    };
    args.kernels.apply(&mut opts.precision, &mut opts.kernels);
    let mut reports = Vec::new();
    for dir in &dirs {
        let rep = run_case_reported(dir, &opts);
        if !args.json {
            print_case(&rep)?;
        }
        reports.push(rep);
    }
    // A selector that matches no stage of any case is a typo, not a pass.
    for sel in &args.stages {
        let used = reports
            .iter()
            .any(|r| r.stages.iter().any(|s| stage_matches(sel, &s.stage)));
        if !used && reports.iter().all(|r| r.skipped.is_none()) {
            bail!("--stages {sel}: no case has such a stage");
        }
    }
    let sum = Summary::of(&reports);
    if let Some(path) = &args.junit {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        std::fs::write(path, to_junit(&reports, now, &hostname()))
            .with_context(|| format!("cannot write --junit {}", path.display()))?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&to_json(&reports))?);
    } else {
        outln!(
            "{} passed, {} failed, {} not run ({} of {} stages failed)",
            sum.cases_passed,
            sum.cases - sum.cases_passed - sum.cases_skipped,
            sum.cases_skipped,
            sum.stages_failed,
            sum.stages
        );
        if let Some(rss) = peak_rss_bytes() {
            outln!("peak RSS {:.1} MB", rss as f64 / 1e6);
        }
    }
    if !sum.passed() {
        let names: Vec<String> = reports
            .iter()
            .filter(|r| !r.passed())
            .map(|r| match (r.first_bad_stage(), &r.skipped) {
                (Some(s), _) => format!("{} (first bad stage {})", r.name, s.stage),
                (None, Some(_)) => format!("{} (not run)", r.name),
                _ => r.name.clone(),
            })
            .collect();
        eprintln!("golden cases failed: {}", names.join(", "));
    }
    Ok(sum.passed())
}

/// Entry point from `main`: exits 0 (every selected stage passed), 1 (a case failed or did not
/// run) or 2 (bad arguments or an unreadable folder), with errors as one line on stderr.
pub fn main(args: GoldenArgs) -> ! {
    use std::io::Write as _;
    let code = match run(args) {
        Ok(true) => 0,
        Ok(false) => 1,
        Err(e) => {
            eprintln!("error: {e:#}");
            2
        }
    };
    let _ = std::io::stdout().flush();
    std::process::exit(code)
}
