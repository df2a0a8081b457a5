//! The hostile-input battery: the `unipose9d` binary on inputs a careless or hostile user gives
//! it (bad weights configs, absurd sizes, huge images, implausible cameras and depth scales,
//! outputs that would overwrite inputs, a full disk, closed or full standard output) and on every
//! fuzz seed cut short. Each case runs under a 2 GiB address-space cap (`RLIMIT_AS`) and must end
//! with a non-zero exit status that is neither 101 (a panic) nor a signal, a message naming the
//! file or option at fault, no output file (nor temporary file) left behind, and every input file
//! unchanged. The closed-pipe cases must exit 141 without a message instead.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use candle_core::Tensor;
use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_tensors;
use unipose9d::model::loader::save_weights;

const BIN: &str = env!("CARGO_BIN_EXE_unipose9d");
/// Address-space cap of every case.
const MEMORY_CAP: u64 = 2 << 30;

/// How the case's standard output is connected.
#[derive(Clone, Copy, PartialEq)]
enum Stdout {
    Null,
    /// `/dev/full`: every write fails with ENOSPC.
    Full,
    /// A pipe whose reading end is closed: every write fails with EPIPE.
    ClosedPipe,
}

struct Case {
    name: String,
    args: Vec<OsString>,
    /// Every one must appear in stderr.
    needles: Vec<String>,
    stdout: Stdout,
    /// `RLIMIT_FSIZE` in bytes (with SIGXFSZ ignored): writes past it fail as on a full disk.
    fsize: Option<u64>,
}

impl Case {
    fn stdout(mut self, s: Stdout) -> Self {
        self.stdout = s;
        self
    }
    fn fsize(mut self, n: u64) -> Self {
        self.fsize = Some(n);
        self
    }
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// Runs every case; `inputs` is the folder of input files, `out` the (empty) folder the cases
/// write to. Returns the number of cases run.
fn run_cases(cases: Vec<Case>, inputs: &Path, out: &Path) -> usize {
    let before = snapshot(inputs);
    let mut failures = Vec::new();
    let n = cases.len();
    for c in cases {
        let mut cmd = Command::new(BIN);
        cmd.args(&c.args)
            .stdin(Stdio::null())
            .stderr(Stdio::piped());
        match c.stdout {
            Stdout::Null => {
                cmd.stdout(Stdio::null());
            }
            Stdout::Full => {
                cmd.stdout(std::fs::File::create("/dev/full").unwrap());
            }
            Stdout::ClosedPipe => {
                // The reading end is closed before the child starts, so its first write meets
                // a pipe with no reader. (Closing it after `spawn` raced the child's write.)
                let (r, w) = std::io::pipe().unwrap();
                drop(r);
                cmd.stdout(w);
            }
        }
        let fsize = c.fsize;
        // SAFETY: only async-signal-safe calls (setrlimit, signal) between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                let cap = libc::rlimit {
                    rlim_cur: MEMORY_CAP,
                    rlim_max: MEMORY_CAP,
                };
                if libc::setrlimit(libc::RLIMIT_AS, &cap) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if let Some(n) = fsize {
                    let lim = libc::rlimit {
                        rlim_cur: n,
                        rlim_max: n,
                    };
                    libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                    if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                Ok(())
            });
        }
        let child = cmd.spawn().unwrap();
        drop(cmd);
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        let mut problems = Vec::new();
        match (o.status.code(), o.status.signal()) {
            (_, Some(sig)) => problems.push(format!("killed by signal {sig}")),
            (Some(101), _) => problems.push("panicked (exit 101)".into()),
            (Some(141), _) if c.stdout == Stdout::ClosedPipe && !err.is_empty() => {
                problems.push("closed pipe: stderr is not empty".into());
            }
            (Some(141), _) if c.stdout == Stdout::ClosedPipe => {}
            (Some(0), _) => problems.push("exit status 0".into()),
            (Some(code), _) if c.stdout == Stdout::ClosedPipe => {
                problems.push(format!("closed pipe: exit {code}, expected 141"))
            }
            _ => {}
        }
        for needle in &c.needles {
            if !err.contains(needle.as_str()) {
                problems.push(format!("message lacks {needle:?}"));
            }
        }
        let left: Vec<_> = std::fs::read_dir(out)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        if !left.is_empty() {
            problems.push(format!("left behind {left:?}"));
            for p in left {
                let _ = std::fs::remove_file(&p).or_else(|_| std::fs::remove_dir_all(&p));
            }
        }
        if snapshot(inputs) != before {
            problems.push("an input file changed".into());
        }
        if !problems.is_empty() {
            failures.push(format!(
                "{}: {}\n  status {:?}\n  stderr: {}",
                c.name,
                problems.join("; "),
                o.status,
                err.trim()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    n
}

/// Input files: the committed sample frame, golden `small` weights and weights with broken
/// configs or tensors, and an `out/` folder for the outputs.
struct Fixture {
    _tmp: tempfile::TempDir,
    inputs: PathBuf,
    out: PathBuf,
}

impl Fixture {
    fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        let inputs = tmp.path().join("in");
        let out = tmp.path().join("out");
        std::fs::create_dir_all(&inputs).unwrap();
        std::fs::create_dir_all(&out).unwrap();
        let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples");
        for f in [
            "rgb.png",
            "depth.png",
            "mask_0.png",
            "intrinsics.json",
            "scene_camera.json",
        ] {
            std::fs::copy(samples.join("synth").join(f), inputs.join(f)).unwrap();
        }
        std::fs::copy(samples.join("pairs.json"), inputs.join("pairs.json")).unwrap();
        let cfg = ModelConfig::small();
        let tensors = golden_tensors(&cfg, 5).unwrap();
        save_weights(&inputs.join("good.safetensors"), &tensors, &cfg, &[]).unwrap();
        let bad = |name: &str, edit: &dyn Fn(&mut ModelConfig)| {
            let mut c = cfg.clone();
            edit(&mut c);
            save_weights(&inputs.join(name), &tensors, &c, &[]).unwrap();
        };
        bad("neighbours0.safetensors", &|c| {
            c.pointnet.neighbours = vec![0, 0, 0]
        });
        bad("neighbours1e9.safetensors", &|c| {
            c.pointnet.neighbours = vec![1_000_000_000, 16, 32]
        });
        bad("image28000.safetensors", &|c| c.image_size = 28000);
        bad("image113.safetensors", &|c| c.image_size = 113);
        bad("heads5.safetensors", &|c| c.vit.num_heads = 5);
        bad("eps.safetensors", &|c| c.vit.layer_norm_eps = -1e-6);
        let mut nan = tensors.clone();
        let t = &nan["pair_encoder.0.fc1.weight"];
        let (shape, dev) = (t.dims().to_vec(), t.device().clone());
        nan.insert(
            "pair_encoder.0.fc1.weight".into(),
            Tensor::full(f32::NAN, shape, &dev).unwrap(),
        );
        save_weights(&inputs.join("nan.safetensors"), &nan, &cfg, &[]).unwrap();
        std::fs::create_dir(inputs.join("weights_dir")).unwrap();
        Fixture {
            _tmp: tmp,
            inputs,
            out,
        }
    }
    fn input(&self, name: &str) -> PathBuf {
        self.inputs.join(name)
    }
    fn output(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }
    /// Writes an input file.
    fn write(&self, name: &str, bytes: impl AsRef<[u8]>) -> PathBuf {
        let p = self.input(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }
    /// `estimate` on the sample frame with `extra` arguments (later ones replace earlier ones).
    fn estimate(&self, extra: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<OsString> {
        let mut args: Vec<OsString> = ["estimate", "--preset", "fast"]
            .iter()
            .map(OsString::from)
            .collect();
        let mut opts: BTreeMap<String, OsString> = BTreeMap::new();
        for (k, v) in [
            ("--rgb", self.input("rgb.png")),
            ("--depth", self.input("depth.png")),
            ("--mask", self.input("mask_0.png")),
            ("--intrinsics", self.input("intrinsics.json")),
            ("--weights", self.input("good.safetensors")),
            ("--out", self.output("pose.json")),
        ] {
            opts.insert(k.into(), v.into_os_string());
        }
        let mut flags = Vec::new();
        let mut it = extra.iter().map(|a| a.as_ref().to_os_string());
        while let Some(k) = it.next() {
            let ks = k.to_string_lossy().to_string();
            if ks == "--force" {
                flags.push(k);
            } else {
                opts.insert(ks, it.next().unwrap());
            }
        }
        for (k, v) in opts {
            args.push(k.into());
            args.push(v);
        }
        args.extend(flags);
        args
    }
}

fn with_args(name: &str, args: Vec<OsString>, needles: &[&str]) -> Case {
    Case {
        name: name.to_string(),
        args,
        needles: needles.iter().map(|s| s.to_string()).collect(),
        stdout: Stdout::Null,
        fsize: None,
    }
}

/// A 1-bit grey PNG of `side`² pixels, all zero: about 65 KB for 23160² (streamed, never held).
fn huge_png(path: &Path, side: u32) {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut enc = png::Encoder::new(f, side, side);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::One);
    let mut w = enc.write_header().unwrap();
    let mut s = w.stream_writer().unwrap();
    let row = vec![0u8; side.div_ceil(8) as usize];
    for _ in 0..side {
        std::io::Write::write_all(&mut s, &row).unwrap();
    }
    s.finish().unwrap();
}

#[test]
fn weights_configs_and_sizes() {
    let f = Fixture::new();
    let w = |n: &str| f.input(n);
    let cfg = |name: &str, json: &str| f.write(name, json);
    let cases = vec![
        with_args(
            "weights neighbours [0, 0, 0]",
            f.estimate(&[&"--weights", &w("neighbours0.safetensors")]),
            &["neighbours0.safetensors", "pointnet.neighbours[0] = 0"],
        ),
        with_args(
            "weights neighbours [1e9, 16, 32]",
            f.estimate(&[&"--weights", &w("neighbours1e9.safetensors")]),
            &[
                "neighbours1e9.safetensors",
                "pointnet.neighbours[0] = 1000000000",
            ],
        ),
        with_args(
            "weights image_size 28000",
            f.estimate(&[&"--weights", &w("image28000.safetensors")]),
            &["image28000.safetensors", "image_size = 28000"],
        ),
        with_args(
            "weights image_size 113",
            f.estimate(&[&"--weights", &w("image113.safetensors")]),
            &["image113.safetensors", "image_size = 113"],
        ),
        with_args(
            "weights num_heads 5",
            f.estimate(&[&"--weights", &w("heads5.safetensors")]),
            &["heads5.safetensors", "num_heads = 5"],
        ),
        with_args(
            "weights negative layer_norm_eps",
            f.estimate(&[&"--weights", &w("eps.safetensors")]),
            &["eps.safetensors", "layer_norm_eps"],
        ),
        with_args(
            "NaN weights",
            f.estimate(&[&"--weights", &w("nan.safetensors")]),
            &["nan.safetensors", "pair_encoder.0.fc1.weight", "non-finite"],
        ),
        with_args(
            "--weights DIR",
            f.estimate(&[&"--weights", &w("weights_dir")]),
            &["weights_dir", "folder"],
        ),
        with_args(
            "--config num_pairs 1e8",
            f.estimate(&[
                &"--config",
                &cfg("pairs.cfg.json", r#"{"num_pairs": 100000000}"#),
            ]),
            &["pairs.cfg.json", "num_pairs"],
        ),
        with_args(
            "--config preprocess.num_points 1e8",
            f.estimate(&[
                &"--config",
                &cfg(
                    "points.cfg.json",
                    r#"{"preprocess": {"num_points": 100000000}}"#,
                ),
            ]),
            &["points.cfg.json", "num_points"],
        ),
        with_args(
            "--config ransac hops 64 hypotheses 2^24",
            f.estimate(&[
                &"--config",
                &cfg(
                    "ransac.cfg.json",
                    r#"{"ransac": {"hops": 64, "hypotheses": 16777216}}"#,
                ),
            ]),
            &["ransac.cfg.json", "ransac.h"],
        ),
        with_args(
            "--config sampler steps 1e9",
            f.estimate(&[
                &"--config",
                &cfg(
                    "steps.cfg.json",
                    r#"{"sampler": {"num_steps": 1000000000}}"#,
                ),
            ]),
            &["steps.cfg.json", "num_steps"],
        ),
        with_args(
            "--config image_size 13 against the weights' 112",
            f.estimate(&[
                &"--config",
                &cfg("size.cfg.json", r#"{"preprocess": {"image_size": 13}}"#),
            ]),
            &["size.cfg.json", "image_size = 13", "112"],
        ),
    ];
    let n = run_cases(cases, &f.inputs, &f.out);
    eprintln!("{n} cases");
}

#[test]
fn images_cameras_and_depth() {
    let f = Fixture::new();
    huge_png(&f.input("huge.png"), 23160);
    let k = |name: &str, json: &str| f.write(name, json);
    let fx = r#""fx": 349.67, "fy": 350.92"#;
    let cases = vec![
        with_args(
            "1-bit 23160² PNG as --rgb",
            f.estimate(&[&"--rgb", &f.input("huge.png")]),
            &["huge.png", "23160x23160", "megapixels"],
        ),
        with_args(
            "1-bit 23160² PNG as --mask",
            f.estimate(&[&"--mask", &f.input("huge.png")]),
            &["huge.png", "23160x23160"],
        ),
        with_args(
            "1-bit 23160² PNG as --depth",
            f.estimate(&[&"--depth", &f.input("huge.png")]),
            &["huge.png", "23160x23160"],
        ),
        with_args(
            "depth PNG as --rgb",
            f.estimate(&[&"--rgb", &f.input("depth.png")]),
            &["depth.png", "16-bit single-channel"],
        ),
        with_args(
            "intrinsics with both fx… and K",
            f.estimate(&[
                &"--intrinsics",
                &k(
                    "both.json",
                    r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "K": [[1,0,1],[0,1,1],[0,0,1]]}"#,
                ),
            ]),
            &["both.json", "fx and K"],
        ),
        with_args(
            "cx = 1e9",
            f.estimate(&[
                &"--intrinsics",
                &k(
                    "cx1e9.json",
                    &format!(r#"{{{fx}, "cx": 1e9, "cy": 123.5}}"#),
                ),
            ]),
            &["rgb.png", "cx = 1000000000", "--force"],
        ),
        with_args(
            "cx = -5000",
            f.estimate(&[
                &"--intrinsics",
                &k(
                    "cxneg.json",
                    &format!(r#"{{{fx}, "cx": -5000, "cy": 123.5}}"#),
                ),
            ]),
            &["rgb.png", "cx = -5000", "--force"],
        ),
        with_args(
            "fx = 1e-300",
            f.estimate(&[
                &"--intrinsics",
                &k(
                    "fxtiny.json",
                    r#"{"fx": 1e-300, "fy": 350.9, "cx": 158.4, "cy": 123.5}"#,
                ),
            ]),
            &["rgb.png", "focal length fx", "--force"],
        ),
        with_args(
            "--depth-scale 0.0001",
            f.estimate(&[&"--depth-scale", &"0.0001"]),
            &[
                "depth.png",
                "mask_0.png",
                "median valid depth",
                "--depth-scale",
            ],
        ),
        with_args(
            "--depth-scale 1e6",
            f.estimate(&[&"--depth-scale", &"1e6"]),
            &["depth.png", "median valid depth", "--depth-scale"],
        ),
        with_args(
            "--depth-scale 0",
            f.estimate(&[&"--depth-scale", &"0"]),
            &["depth.png", "depth scale"],
        ),
        with_args(
            "mask of another size (640x480 for a 320x240 frame)",
            f.estimate(&[
                &"--mask",
                &Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("samples/synth/000000/mask_visib/000000_000000.png"),
            ]),
            &["000000_000000.png", "640x480", "320x240"],
        ),
    ];
    run_cases(cases, &f.inputs, &f.out);
}

#[test]
fn outputs_are_never_overwritten_or_half_written() {
    let f = Fixture::new();
    let cases = vec![
        with_args(
            "--out equal to --rgb",
            f.estimate(&[&"--out", &f.input("rgb.png")]),
            &["--out", "rgb.png", "input"],
        ),
        with_args(
            "--out equal to --intrinsics through ..",
            f.estimate(&[&"--out", &f.out.join("../in/intrinsics.json")]),
            &["--out", "intrinsics.json", "input"],
        ),
        with_args(
            "--out x.png --overlay x.png",
            f.estimate(&[
                &"--out",
                &f.output("x.png"),
                &"--overlay",
                &f.output("x.png"),
            ]),
            &["--overlay", "x.png", "--out"],
        ),
        with_args(
            "--out in a missing folder",
            f.estimate(&[&"--out", &f.out.join("missing/pose.json")]),
            &["--out", "missing/pose.json", "not writable"],
        ),
        with_args(
            "--out is a folder",
            f.estimate(&[&"--out", &f.inputs]),
            &["--out", "folder"],
        ),
        with_args("estimate on a full disk", f.estimate(&[]), &["pose.json"]).fsize(512),
        with_args(
            "solve --out on a full disk",
            vec![
                "solve".into(),
                "--input".into(),
                f.input("pairs.json").into(),
                "--out".into(),
                f.output("pose.json").into(),
            ],
            &["pose.json"],
        )
        .fsize(256),
        with_args(
            "solve --out equal to --input",
            vec![
                "solve".into(),
                "--input".into(),
                f.input("pairs.json").into(),
                "--out".into(),
                f.input("pairs.json").into(),
            ],
            &["--out", "pairs.json", "input"],
        ),
        with_args(
            "merge on a full disk",
            vec![
                "merge".into(),
                f.output("merged.jsonl").into(),
                f.write("shard.jsonl", shard_lines(200)).into(),
            ],
            &["merged.jsonl"],
        )
        .fsize(4096),
        with_args(
            "merge output equal to an input",
            vec![
                "merge".into(),
                f.input("shard.jsonl").into(),
                f.input("shard.jsonl").into(),
            ],
            &["shard.jsonl", "input"],
        ),
        with_args(
            "merge of a broken shard",
            vec![
                "merge".into(),
                f.output("merged.jsonl").into(),
                f.write("broken.jsonl", "{\"not\": \"a record\"}\n").into(),
            ],
            &["broken.jsonl", "line 1"],
        ),
    ];
    run_cases(cases, &f.inputs, &f.out);
}

/// `n` failed records of distinct keys, as JSON lines.
fn shard_lines(n: u64) -> String {
    let mut s = String::new();
    for i in 0..n {
        let r = unipose9d::tools::eval::record::PredictionRecord::failed("d", "1", i, "x");
        s.push_str(&serde_json::to_string(&r).unwrap());
        s.push('\n');
    }
    s
}

#[test]
fn solve_and_standard_output() {
    let f = Fixture::new();
    let pairs: serde_json::Value =
        serde_json::from_slice(&std::fs::read(f.input("pairs.json")).unwrap()).unwrap();
    let with = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = pairs.clone();
        edit(&mut v);
        f.write(name, v.to_string())
    };
    let neg = with("neg.json", &|v| {
        v["sizes"][0] = serde_json::json!([-1.0, -1.0, -1.0])
    });
    let zero = with("zero.json", &|v| {
        v["sizes"][3] = serde_json::json!([0.0, 0.1, 0.1])
    });
    let huge = with("huge.json", &|v| {
        v["config"] = serde_json::json!({"hops": 64, "hypotheses": 16777216})
    });
    let short = with("short.json", &|v| {
        v["nocs_2"].as_array_mut().unwrap().pop();
    });
    let solve = |p: &Path| -> Vec<OsString> { vec!["solve".into(), "--input".into(), p.into()] };
    let cases = vec![
        with_args(
            "solve negative sizes",
            solve(&neg),
            &["neg.json", "sizes[0]"],
        ),
        with_args("solve zero size", solve(&zero), &["zero.json", "sizes[3]"]),
        with_args(
            "solve hops 64 hypotheses 2^24",
            solve(&huge),
            &["huge.json", "ransac.h"],
        ),
        with_args(
            "solve arrays of unequal length",
            solve(&short),
            &["short.json"],
        ),
        with_args(
            "info > /dev/full",
            vec!["info".into()],
            &["standard output"],
        )
        .stdout(Stdout::Full),
        with_args("info | closed pipe", vec!["info".into()], &[]).stdout(Stdout::ClosedPipe),
        with_args(
            "solve > /dev/full",
            solve(&f.input("pairs.json")),
            &["standard output"],
        )
        .stdout(Stdout::Full),
        with_args("solve | closed pipe", solve(&f.input("pairs.json")), &[])
            .stdout(Stdout::ClosedPipe),
    ];
    run_cases(cases, &f.inputs, &f.out);
    // estimate writes pose.json (complete, atomically) before its summary line fails.
    let o = Command::new(BIN)
        .args(f.estimate(&[]))
        .stdout(std::fs::File::create("/dev/full").unwrap())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("standard output"), "{err}");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(f.output("pose.json")).unwrap()).unwrap();
    assert_eq!(v["schema"], "unipose9d.estimate");
}

/// Every fuzz seed cut in half, given to the command that reads that kind of file.
#[test]
fn fuzz_seeds_cut_short() {
    let f = Fixture::new();
    let seeds = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds");
    let mut cases = Vec::new();
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&seeds)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    dirs.sort();
    for dir in dirs {
        let target = dir.file_name().unwrap().to_string_lossy().to_string();
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        for seed in files {
            let bytes = std::fs::read(&seed).unwrap();
            let name = format!(
                "cut_{target}_{}",
                seed.file_name().unwrap().to_string_lossy()
            );
            let p = f.write(&name, &bytes[..bytes.len() / 2]);
            let args = match target.as_str() {
                "depth_npy" => {
                    let npy = f.write(&format!("{name}.npy"), &bytes[..bytes.len() / 2]);
                    f.estimate(&[&"--depth", &npy])
                }
                "depth_png" => f.estimate(&[&"--depth", &p]),
                "rgb" => f.estimate(&[&"--rgb", &p]),
                "mask" => f.estimate(&[&"--mask", &p]),
                "intrinsics_json" => f.estimate(&[&"--intrinsics", &p]),
                "safetensors_header" => f.estimate(&[&"--weights", &p]),
                "detections" => vec![
                    "batch".into(),
                    "--dataset".into(),
                    Path::new(env!("CARGO_MANIFEST_DIR"))
                        .join("samples/synth/000000")
                        .into(),
                    "--weights".into(),
                    f.input("good.safetensors").into(),
                    "--detections".into(),
                    p.clone().into(),
                    "--out".into(),
                    f.output("r.jsonl").into(),
                ],
                other => panic!("no command for fuzz target {other}"),
            };
            cases.push(with_args(&name, args, &[name.as_str()]));
        }
    }
    assert!(cases.len() >= 20, "{} seeds", cases.len());
    run_cases(cases, &f.inputs, &f.out);
}
