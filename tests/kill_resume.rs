//! SIGKILL at random points, then resume: `unipose9d batch` killed mid-run and restarted, and
//! `unipose9d merge` killed mid-write and rerun, give files byte-identical to one uninterrupted run
//! (10 kills each, at times drawn from a fixed seed over the uninterrupted run's duration). The
//! batch runs with `--no-timings` on a small synthetic BOP dataset with the shipped weights.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use unipose9d::rng::{Rng, seeded};

/// A uniform draw in [0, 1).
fn unit(rng: &mut impl Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}
use unipose9d::tools::synth::{SynthConfig, generate};

const BIN: &str = env!("CARGO_BIN_EXE_unipose9d");
const TRIES: usize = 10;

fn weights() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/unipose9d.safetensors")
}

fn batch(data: &Path, out: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args([
        "batch", "--format", "bop", "--preset", "fast", "--pairs", "128",
    ])
    .args(["--seed", "5", "--quiet", "--no-timings", "--allow-failures"])
    .args(["--threads", "2"])
    .arg("--dataset")
    .arg(data)
    .arg("--weights")
    .arg(weights())
    .arg("--out")
    .arg(out)
    .stdout(Stdio::null())
    .stderr(Stdio::null());
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_COUNT",
        "JOB_COMPLETION_INDEX",
        "UNIPOSE9D_SHARD_COUNT",
    ] {
        c.env_remove(v);
    }
    c
}

fn merge(out: &Path, inputs: &[&Path]) -> Command {
    let mut c = Command::new(BIN);
    c.arg("merge")
        .arg(out)
        .args(inputs)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

fn run_ok(mut c: Command) {
    let s = c.status().unwrap();
    assert!(s.success(), "{c:?}: {s:?}");
}

/// Spawns `c`, kills it with SIGKILL after `after`, and reaps it; true if it was still running.
fn kill_after(mut c: Command, after: Duration) -> bool {
    let mut child = c.spawn().unwrap();
    std::thread::sleep(after);
    let running = child.try_wait().unwrap().is_none();
    let _ = child.kill();
    let _ = child.wait();
    running
}

fn timed(mut c: Command) -> Duration {
    let t = Instant::now();
    let s = c.status().unwrap();
    assert!(s.success(), "{c:?}: {s:?}");
    t.elapsed()
}

#[test]
fn sigkill_batch_and_merge_then_resume_is_byte_identical() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("data");
    let cfg = SynthConfig {
        width: 160,
        height: 120,
        views_per_scene: 2,
        objects_min: 2,
        objects_max: 2,
        ..SynthConfig::default()
    };
    generate(&data, 2, 31, &cfg).unwrap();

    // One uninterrupted run, merged alone (sorted by key).
    let full = t.path().join("full.jsonl");
    let dt = timed(batch(&data, &full));
    let reference = t.path().join("reference.jsonl");
    run_ok(merge(&reference, &[full.as_path()]));
    let want = std::fs::read(&reference).unwrap();
    let n = want.iter().filter(|&&b| b == b'\n').count();
    assert!(n >= 4, "{n} records in the reference");

    let mut rng = seeded(2024);
    let mut killed_running = 0;
    for k in 0..TRIES {
        let out = t.path().join(format!("killed_{k}.jsonl"));
        let at = dt.mul_f64(unit(&mut rng));
        killed_running += usize::from(kill_after(batch(&data, &out), at));
        run_ok(batch(&data, &out));
        let merged = t.path().join(format!("killed_{k}.merged.jsonl"));
        run_ok(merge(&merged, &[out.as_path()]));
        assert_eq!(
            std::fs::read(&merged).unwrap(),
            want,
            "try {k}: killed after {at:?}, resumed"
        );
    }
    eprintln!("batch: {killed_running} of {TRIES} kills hit a running process ({dt:?} per run)");
    assert!(
        killed_running >= TRIES / 2,
        "{killed_running} kills hit a running batch"
    );

    // Merge: a large input (the reference's lines under 4000 image ids) onto an existing output.
    let lines: Vec<serde_json::Value> = want
        .split(|&b| b == b'\n')
        .filter(|l| !l.is_empty())
        .map(|l| serde_json::from_slice(l).unwrap())
        .collect();
    let mut big = String::new();
    for im in 0..4000u64 {
        for v in &lines {
            let mut v = v.clone();
            v["im_id"] = serde_json::json!(im * 100 + v["im_id"].as_u64().unwrap());
            big.push_str(&serde_json::to_string(&v).unwrap());
            big.push('\n');
        }
    }
    let big_in = t.path().join("big.jsonl");
    std::fs::write(&big_in, &big).unwrap();
    let expected = t.path().join("big.expected.jsonl");
    let mdt = timed(merge(&expected, &[big_in.as_path()]));
    let expected = std::fs::read(&expected).unwrap();
    let old = b"old content\n".to_vec();
    let mut merge_killed_running = 0;
    for k in 0..TRIES {
        let dir = t.path().join(format!("merge_{k}"));
        std::fs::create_dir(&dir).unwrap();
        let out = dir.join("merged.jsonl");
        std::fs::write(&out, &old).unwrap();
        let at = mdt.mul_f64(unit(&mut rng));
        merge_killed_running += usize::from(kill_after(merge(&out, &[big_in.as_path()]), at));
        // Killed: the output is the old file or the whole new one, never a part.
        let now = std::fs::read(&out).unwrap();
        assert!(now == old || now == expected, "try {k}: partial output");
        run_ok(merge(&out, &[big_in.as_path()]));
        assert_eq!(std::fs::read(&out).unwrap(), expected, "try {k}");
        // The rerun removed the killed run's temporary file.
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "try {k}: {names:?}");
    }
    eprintln!(
        "merge: {merge_killed_running} of {TRIES} kills hit a running process ({mdt:?} per run)"
    );
}
