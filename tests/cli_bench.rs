//! `unipose9d bench`: the JSON report's structure and numbers (shapes, FLOP counts, per-object
//! arithmetic, RSS), and clean refusals of bad arguments. No timing is asserted.

use std::process::Command;

fn bench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .arg("bench")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

#[test]
fn bench_json_reports_every_stage_and_object_count() {
    let o = bench(&[
        "--json",
        "--objects",
        "1,2",
        "--repeats",
        "1",
        "--warmup",
        "0",
        "--threads",
        "2",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["precision"], "f32");
    assert_eq!(r["threads"], 2);
    // f32 precision always runs the f32 kernels.
    assert_eq!(r["matmul"], "f32");
    assert!(r["peak_gflops"].as_f64().unwrap() > 0.0);
    let stages = r["stages"].as_array().unwrap();
    let keys: Vec<&str> = stages.iter().map(|s| s["key"].as_str().unwrap()).collect();
    assert_eq!(
        keys,
        [
            "dinov2",
            "visual",
            "pointnet",
            "pair_encoder",
            "box_head",
            "nocs_eval",
            "sampler"
        ]
    );
    let gflop = |k: &str| {
        stages.iter().find(|s| s["key"] == k).unwrap()["gflop"]
            .as_f64()
            .unwrap()
    };
    // ViT-S/14 at 224 px: 257 tokens, 12 blocks, plus the patch embedding (2 FLOP per MAC).
    let (l, d) = (257.0, 384.0);
    let block = 2.0 * (l * d * 3.0 * d + 2.0 * l * d * l + l * d * d + 2.0 * l * d * 4.0 * d);
    let dino = (2.0 * 256.0 * 588.0 * d + 12.0 * block) * 1e-9;
    assert!((gflop("dinov2") - dino).abs() < 1e-9, "{}", gflop("dinov2"));
    // The sampler is 16 NOCS-head evaluations.
    assert!((gflop("sampler") - 16.0 * gflop("nocs_eval")).abs() < 1e-9);
    for s in stages {
        let (ms, g, gs) = (
            s["ms_median"].as_f64().unwrap(),
            s["gflop"].as_f64().unwrap(),
            s["gflops"].as_f64().unwrap(),
        );
        assert!(ms > 0.0 && g > 0.0, "{s}");
        assert!((gs - g / (ms * 1e-3)).abs() <= 1e-6 * gs, "{s}");
        assert!(s["ms_min"].as_f64().unwrap() <= ms);
    }
    let e2e = r["end_to_end"].as_array().unwrap();
    assert_eq!(e2e.len(), 2);
    for (e, n) in e2e.iter().zip([1.0, 2.0]) {
        assert_eq!(e["objects"].as_f64().unwrap(), n);
        let frame = e["ms_per_frame_median"].as_f64().unwrap();
        assert!((e["ms_per_object"].as_f64().unwrap() - frame / n).abs() < 1e-9);
        // Paper config: about 116 GFLOP per object.
        let g = e["gflop"].as_f64().unwrap() / n;
        assert!((100.0..130.0).contains(&g), "{g} GFLOP per object");
        // The per-object phases are the estimator's timings: each positive, and together no
        // more than the call's wall time (objects in flight overlap, never the other way).
        let p = &e["phases_ms_per_object"];
        let phases: Vec<f64> = ["preprocess", "encode", "sampler", "pose"]
            .iter()
            .map(|k| p[k].as_f64().unwrap())
            .collect();
        assert!(phases.iter().all(|&v| v > 0.0), "{p}");
        let per_object: f64 = phases.iter().sum();
        assert!(
            per_object <= frame * (1.0 + 1e-6),
            "{per_object} ms > {frame} ms"
        );
        if cfg!(target_os = "linux") {
            let rss = e["peak_rss_mb"].as_f64().unwrap();
            assert!(rss > 50.0 && rss < 4000.0, "{rss} MB");
        }
    }
}

#[test]
fn bench_refuses_bad_arguments_without_panicking() {
    // Exit 1: refused by the command; 2: by the argument parser.
    for (args, needle, code) in [
        (&["--objects", "0"][..], "--objects", 1),
        (&["--repeats", "0"][..], "--repeats", 1),
        (&["--precision", "fp8"][..], "fp8", 2),
        (
            &["--sample", "/nonexistent/sample"][..],
            "/nonexistent/sample",
            1,
        ),
    ] {
        let o = bench(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(o.stdout.is_empty(), "{args:?}");
    }
}
