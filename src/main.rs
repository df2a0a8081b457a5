//! `unipose9d` — the command-line tool. Each subcommand lives in `src/cli/<name>.rs`.

mod cli;

/// The binary's allocator is mimalloc rather than the system's. The network allocates its
/// activations fresh at every stage (tens of MB per object); glibc's malloc hands large blocks
/// back to the kernel on free, so each stage page-faults its buffers in again. On the Zen 3
/// machine of `docs/PERFORMANCE-avx2.md`, `unipose9d bench --objects 1` took 116k page faults
/// with glibc and 16k with mimalloc, and one object's end to end ran 2-6 % faster (3 alternating
/// pairs each at 1 and 2 threads), for about 70 MB more peak RSS (376 MB at 16 objects). The
/// library leaves the choice to whoever embeds it (docs/ARCHITECTURE.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay`: the position of the option in `mi_option_e` of both mimalloc 2 and 3
/// (`include/mimalloc.h`); the bindings name no constant for it.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Keep freed memory mapped for reuse instead of handing it back to the kernel a second after
/// the free (mimalloc 3's default purge delay). Freed activations were purged between frames
/// and page-faulted in again, and with transparent huge pages each fault zeroes 2 MB: on the
/// Zen 5 of `docs/PERFORMANCE-avx512-bf16.md`, `unipose9d bench --precision bf16 --objects 1
/// --repeats 3` took 11.5k page faults and 0.6-1.4 s of kernel time with the default and 429
/// faults and 0.1-0.3 s with no purge; peak RSS at 16 objects 352 -> 384 MB (f32), 291 -> 298 MB
/// (bf16). The process's memory stays at its peak until it exits, which is what a batch or
/// estimate run wants; `MIMALLOC_PURGE_DELAY` in the environment (mimalloc's own variable) still
/// chooses otherwise.
fn keep_freed_memory() {
    if let Some(delay) = purge_delay(std::env::var_os("MIMALLOC_PURGE_DELAY").is_some()) {
        // SAFETY: mi_option_set only stores an option value; mimalloc reads it at its next purge.
        unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, delay) }
    }
}

/// The purge delay the binary sets: none (no purging) unless the environment names one.
fn purge_delay(named_in_env: bool) -> Option<std::ffi::c_long> {
    (!named_in_env).then_some(-1)
}

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "unipose9d",
    version,
    about = "Category-agnostic 9D object pose (UniPose9D)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the build's version and enabled CPU features.
    Info,
    /// Generate synthetic RGB-D scenes with exact 9D ground truth in BOP layout.
    Synth(cli::synth::SynthArgs),
    /// Score a results JSONL against a dataset's ground truth (NOCS, PACE, Omni6DPose, cross-domain).
    Eval(cli::eval::EvalArgs),
    /// Run golden conformance cases and compare every stage with the PyTorch reference.
    Golden(cli::golden::GoldenArgs),
    /// Convert PyTorch checkpoints (.pth / .ckpt) to one safetensors weights file.
    Convert(cli::convert::ConvertArgs),
    /// Solve a 9D pose from pair correspondences (JSON) with N-hop RANSAC-Kabsch.
    Solve(cli::solve::SolveArgs),
    /// Estimate the 9D pose of each masked object in an RGB-D frame.
    Estimate(cli::estimate::EstimateArgs),
    /// Estimate every object of a dataset (or one shard) into a resumable results JSONL.
    Batch(cli::batch::BatchArgs),
    /// Join batch results files (shards) into one, sorted by key; the last duplicate wins.
    Merge(cli::batch::MergeArgs),
    /// Fit the per-object confidence on a calibration split and write weights that carry it.
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Time the paper-config network (golden weights, sample frame) on this CPU, stage by stage.
    Bench(cli::bench::BenchArgs),
}

fn main() -> std::process::ExitCode {
    keep_freed_memory();
    let cli = Cli::parse();
    cli::stdout::finish(match cli.command {
        Command::Info => cli::info::run(),
        Command::Synth(args) => cli::synth::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Golden(args) => cli::golden::main(args),
        Command::Convert(args) => cli::convert::run(args),
        Command::Solve(args) => cli::solve::run(args),
        Command::Estimate(args) => cli::estimate::run(args),
        Command::Batch(args) => cli::batch::run(args),
        Command::Merge(args) => cli::batch::merge(args),
        Command::Bench(args) => cli::bench::run(args),
        Command::Calibrate(args) => cli::calibrate::run(args),
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn freed_memory_is_kept() {
        // SAFETY: reads of the allocator's version and options.
        let version = unsafe { libmimalloc_sys::mi_version() };
        // Encoded as major·10000 + minor·100 + patch (3.3.2 is 30302).
        assert!(
            (20000..40000).contains(&version),
            "mimalloc {version}: check the option index"
        );
        assert_eq!(super::purge_delay(true), None);
        let never = super::purge_delay(false).unwrap();
        // SAFETY: stores an option value (what keep_freed_memory does without the variable).
        unsafe { libmimalloc_sys::mi_option_set(super::MI_OPTION_PURGE_DELAY, never) };
        let delay = unsafe { libmimalloc_sys::mi_option_get(super::MI_OPTION_PURGE_DELAY) };
        assert_eq!(delay, -1);
    }
}
