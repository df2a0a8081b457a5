//! The Slurm path for real: `tests/slurm/run.sh` starts a single-node Slurm (munged, slurmctld,
//! slurmd under a temporary folder), runs `docs/slurm_batch.sh` as an `sbatch --array` of 3 shards
//! over a small synthetic dataset and checks that the merged shards are byte-identical to one
//! uninterrupted `unipose9d batch` run. Skipped, with the reason printed, where Slurm and munge
//! are not installed (`.ci/run` installs the Debian packages `slurm-wlm` and `munge` when it can)
//! or cannot start (not root, no loopback networking).

use std::process::Command;

#[test]
fn slurm_array_and_merge_equal_one_run() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/slurm/run.sh");
    let o = Command::new("bash")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_unipose9d"))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    match o.status.code() {
        Some(0) => assert!(text.contains("PASS slurm test"), "{text}"),
        Some(77) => eprintln!("{}", text.trim()),
        _ => panic!("slurm test failed ({:?}):\n{text}", o.status),
    }
}
