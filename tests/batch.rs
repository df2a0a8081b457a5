//! `unipose9d batch` / `merge` end to end on a small synthetic BOP dataset with golden weights of
//! the `small` network: a run killed with SIGKILL and restarted equals an uninterrupted run,
//! three shards merged equal one unsharded run, malformed files give error records or
//! warnings naming the file while the other frames still come out, and a NOCS-layout (REAL275
//! naming) folder runs through `--format nocs`.
#![cfg(feature = "tools")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use unipose9d::model::ModelConfig;
use unipose9d::model::golden_init::golden_tensors;
use unipose9d::model::loader::save_weights;
use unipose9d::tools::batch::{RecordKey, read_results};
use unipose9d::tools::dataset::{Dataset, DatasetOptions, Format};
use unipose9d::tools::eval::record::PredictionRecord;
use unipose9d::tools::synth::{SynthConfig, generate};

const BIN: &str = env!("CARGO_BIN_EXE_unipose9d");

/// 3 scenes × 2 views of 2–3 objects at 160×120, and golden `small` weights.
fn fixture(dir: &Path) -> (PathBuf, PathBuf) {
    let data = dir.join("data");
    let cfg = SynthConfig {
        width: 160,
        height: 120,
        views_per_scene: 2,
        objects_min: 2,
        objects_max: 3,
        ..SynthConfig::default()
    };
    generate(&data, 3, 21, &cfg).unwrap();
    let weights = dir.join("small.safetensors");
    let mc = ModelConfig::small();
    save_weights(&weights, &golden_tensors(&mc, 11).unwrap(), &mc, &[]).unwrap();
    (data, weights)
}

fn batch_cmd(data: &Path, weights: &Path, out: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args([
        "batch", "--format", "bop", "--preset", "fast", "--pairs", "128",
    ])
    .args([
        "--seed",
        "5",
        "--quiet",
        "--name",
        "synth",
        "--allow-failures",
    ])
    .arg("--dataset")
    .arg(data)
    .arg("--weights")
    .arg(weights)
    .arg("--out")
    .arg(out);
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

fn ok(o: Output) -> Output {
    assert!(
        o.status.success(),
        "status {:?}\nstdout: {}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Records by key, timings dropped; asserts there are no duplicate keys.
fn by_key(path: &Path) -> BTreeMap<RecordKey, PredictionRecord> {
    let recs = read_results(path).unwrap();
    let n = recs.len();
    let m: BTreeMap<_, _> = recs
        .into_iter()
        .map(|mut r| {
            r.timings_ms = None;
            (r.key(), r)
        })
        .collect();
    assert_eq!(m.len(), n, "duplicate keys in {}", path.display());
    m
}

fn line_count(path: &Path) -> usize {
    std::fs::read(path)
        .map(|b| b.iter().filter(|&&c| c == b'\n').count())
        .unwrap_or(0)
}

#[test]
fn sigkill_resume_and_shards_match_one_run() {
    let t = tempfile::tempdir().unwrap();
    let (data, weights) = fixture(t.path());
    let ds = Dataset::open(&data, Format::Bop, &DatasetOptions::default()).unwrap();
    let total = ds.num_objects();
    assert!(total >= 8, "{total} objects");

    // Reference: one uninterrupted run.
    let full = t.path().join("full.jsonl");
    ok(batch_cmd(&data, &weights, &full).output().unwrap());
    let reference = by_key(&full);
    assert_eq!(reference.len(), total);
    let estimated = reference.values().filter(|r| r.error.is_none()).count();
    assert!(estimated * 2 > total, "{estimated} of {total} estimated");
    for r in reference.values() {
        assert_eq!(r.dataset, "synth");
        assert!(r.inst_id.is_some() && r.obj_id.is_some());
        if r.error.is_none() {
            // Golden (random) weights: the pose is arbitrary but finite.
            assert!(r.oriented_box().is_some(), "{r:?}");
        }
    }
    // A rerun on the finished file writes nothing.
    ok(batch_cmd(&data, &weights, &full).output().unwrap());
    assert_eq!(line_count(&full), total);

    // (a) SIGKILL once the first record is on disk, then resume.
    let part = t.path().join("part.jsonl");
    let mut child = batch_cmd(&data, &weights, &part)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let mut exited = false;
    while line_count(&part) == 0 {
        if child.try_wait().unwrap().is_some() {
            exited = true;
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(300), "no record");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(!exited, "the run finished before it could be killed");
    let after_kill = line_count(&part);
    assert!(
        (1..total).contains(&after_kill),
        "{after_kill} of {total} lines after the kill"
    );
    // Also simulate a torn write: an unterminated partial line at the end.
    let mut bytes = std::fs::read(&part).unwrap();
    bytes.extend_from_slice(b"{\"schema_version\":1,\"scene_id\":\"0\",\"im_");
    std::fs::write(&part, bytes).unwrap();
    let o = ok(batch_cmd(&data, &weights, &part).output().unwrap());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("{after_kill} already in")),
        "stderr: {err}"
    );
    assert_eq!(by_key(&part), reference);

    // (b) Three shards, by flag and by the Slurm and Kubernetes variables, merged.
    let shard = |k: usize| t.path().join(format!("shard{k}.jsonl"));
    ok(batch_cmd(&data, &weights, &shard(0))
        .args(["--shard", "0/3"])
        .output()
        .unwrap());
    ok(batch_cmd(&data, &weights, &shard(1))
        .env("SLURM_ARRAY_TASK_ID", "2")
        .env("SLURM_ARRAY_TASK_MIN", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "3")
        .output()
        .unwrap());
    ok(batch_cmd(&data, &weights, &shard(2))
        .env("JOB_COMPLETION_INDEX", "2")
        .env("UNIPOSE9D_SHARD_COUNT", "3")
        .output()
        .unwrap());
    let sizes: Vec<usize> = (0..3).map(|k| line_count(&shard(k))).collect();
    assert_eq!(sizes.iter().sum::<usize>(), total, "{sizes:?}");
    let merged = t.path().join("merged.jsonl");
    let o = ok(Command::new(BIN)
        .arg("merge")
        .arg(&merged)
        .args((0..3).map(shard))
        .output()
        .unwrap());
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("{total} records")));
    assert_eq!(by_key(&merged), reference);
    let keys: Vec<RecordKey> = read_results(&merged)
        .unwrap()
        .iter()
        .map(PredictionRecord::key)
        .collect();
    assert!(
        keys.windows(2).all(|w| w[0] < w[1]),
        "merge output not sorted"
    );

    // Merge: the last record of a duplicate key wins.
    let first = reference.values().next().unwrap();
    let mut dup = first.clone();
    dup.error = Some("replaced".into());
    let extra = t.path().join("extra.jsonl");
    unipose9d::tools::eval::record::write_jsonl(&extra, &[dup.clone()]).unwrap();
    let merged2 = t.path().join("merged2.jsonl");
    ok(Command::new(BIN)
        .arg("merge")
        .arg(&merged2)
        .arg(&merged)
        .arg(&extra)
        .output()
        .unwrap());
    let m2 = by_key(&merged2);
    assert_eq!(m2.len(), total);
    assert_eq!(m2[&first.key()].error.as_deref(), Some("replaced"));
}

#[test]
fn malformed_files_are_named_and_other_frames_come_out() {
    let t = tempfile::tempdir().unwrap();
    let (data, weights) = fixture(t.path());
    let ds = Dataset::open(&data, Format::Bop, &DatasetOptions::default()).unwrap();
    let scenes: Vec<String> = {
        let mut s: Vec<String> = ds.frames.iter().map(|f| f.scene.clone()).collect();
        s.dedup();
        s
    };
    assert_eq!(scenes.len(), 3);
    // Scene 0: broken scene_gt.json (no objects known: one frame-level error record per frame).
    std::fs::write(data.join(&scenes[0]).join("scene_gt.json"), "{\"0\": [").unwrap();
    // Scene 1, first image: missing RGB.
    let f1 = ds.frames.iter().find(|f| f.scene == scenes[1]).unwrap();
    std::fs::remove_file(&f1.rgb_path).unwrap();
    // Scene 2, first image: a non-positive depth scale.
    let cam_path = data.join(&scenes[2]).join("scene_camera.json");
    let mut cam: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&cam_path).unwrap()).unwrap();
    let f2 = ds.frames.iter().find(|f| f.scene == scenes[2]).unwrap();
    cam[f2.im_id.to_string()]["depth_scale"] = serde_json::json!(-1.0);
    std::fs::write(&cam_path, cam.to_string()).unwrap();

    let out = t.path().join("r.jsonl");
    let o = ok(batch_cmd(&data, &weights, &out).output().unwrap());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("scene_gt.json"), "stderr: {err}");
    let recs = by_key(&out);

    let rgb_name = f1.rgb_path.display().to_string();
    let mut other_frames_ok = 0;
    for f in &ds.frames {
        let of_frame: Vec<&PredictionRecord> = recs
            .values()
            .filter(|r| r.scene_id == f.scene_id.to_string() && r.im_id == f.im_id)
            .collect();
        if f.scene == scenes[0] {
            assert_eq!(of_frame.len(), 1, "{of_frame:?}");
            assert!(of_frame[0].inst_id.is_none());
            let e = of_frame[0].error.as_deref().unwrap();
            assert!(e.contains("scene_gt.json"), "{e}");
        } else if std::ptr::eq(f, f1) {
            assert_eq!(of_frame.len(), f.objects.len());
            for r in of_frame {
                let e = r.error.as_deref().unwrap();
                assert!(e.contains(&rgb_name), "{e}");
            }
        } else if std::ptr::eq(f, f2) {
            assert!(!of_frame.is_empty());
            for r in of_frame {
                let e = r.error.as_deref().unwrap();
                assert!(e.contains("scene_camera.json"), "{e}");
            }
        } else {
            assert_eq!(of_frame.len(), f.objects.len());
            other_frames_ok += of_frame.iter().filter(|r| r.error.is_none()).count();
        }
    }
    assert!(other_frames_ok > 0);
}

/// A NOCS-layout scene (REAL275 naming): 2 frames × 2 instances, intrinsics.json in the folder.
fn nocs_scene(dir: &Path) {
    use image::{ImageBuffer, Luma, Rgb};
    std::fs::create_dir_all(dir).unwrap();
    for id in ["0000", "0001"] {
        ImageBuffer::<Rgb<u8>, _>::from_fn(48, 32, |x, y| Rgb([(x * 5) as u8, (y * 7) as u8, 9]))
            .save(dir.join(format!("{id}_color.png")))
            .unwrap();
        ImageBuffer::<Luma<u16>, _>::from_fn(48, 32, |x, y| Luma([600 + (x * 3 + y) as u16]))
            .save(dir.join(format!("{id}_depth.png")))
            .unwrap();
        ImageBuffer::<Luma<u8>, _>::from_fn(48, 32, |x, _| {
            Luma([match x {
                4..=19 => 1,
                26..=43 => 2,
                _ => 255,
            }])
        })
        .save(dir.join(format!("{id}_mask.png")))
        .unwrap();
        std::fs::write(
            dir.join(format!("{id}_meta.txt")),
            "1 1 bottle_red_stanford_norm\n2 6 02876657 1a7ba1f4c892e2da30711cdbdbc73924\n",
        )
        .unwrap();
    }
    std::fs::write(
        dir.join("intrinsics.json"),
        r#"{"fx": 60, "fy": 60, "cx": 23.5, "cy": 15.5}"#,
    )
    .unwrap();
}

#[test]
fn nocs_layout_batch_run() {
    let t = tempfile::tempdir().unwrap();
    let (_, weights) = fixture(t.path());
    let data = t.path().join("nocs");
    nocs_scene(&data.join("scene_4"));
    let out = t.path().join("nocs.jsonl");
    let o = Command::new(BIN)
        .args([
            "batch", "--format", "nocs", "--preset", "fast", "--pairs", "128",
        ])
        .args(["--seed", "5", "--quiet", "--name", "nocs"])
        .arg("--dataset")
        .arg(&data)
        .arg("--weights")
        .arg(&weights)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    ok(o);
    let recs = by_key(&out);
    assert_eq!(recs.len(), 4, "{recs:?}");
    for ((scene, im, inst), r) in &recs {
        assert_eq!(scene, "4");
        assert!(*im <= 1);
        assert!(matches!(inst, Some(1) | Some(2)));
        assert!(r.error.is_none(), "{r:?}");
        let tr = r.translation.unwrap();
        assert!(tr.iter().all(|v| v.is_finite()));
        // The points are 0.6–0.8 m away; the box centre lies near them.
        assert!(tr[2] > 0.3 && tr[2] < 1.5, "{tr:?}");
    }
    assert_eq!(
        recs[&("4".to_string(), 0, Some(1))].class_name.as_deref(),
        Some("bottle")
    );
}

#[test]
fn detections_file_gives_the_masks_and_scores() {
    let t = tempfile::tempdir().unwrap();
    let (data, weights) = fixture(t.path());
    let dets = t.path().join("dets.jsonl");
    std::fs::write(
        &dets,
        concat!(
            r#"{"scene_id": 0, "im_id": 0, "bbox": [30, 25, 60, 50], "score": 0.7}"#,
            "\n",
            r#"{"scene_id": 0, "im_id": 0, "bbox": [80, 40, 50, 50], "score": 0.4}"#,
            "\n"
        ),
    )
    .unwrap();
    let out = t.path().join("dets_out.jsonl");
    ok(batch_cmd(&data, &weights, &out)
        .arg("--detections")
        .arg(&dets)
        .output()
        .unwrap());
    let recs = read_results(&out).unwrap();
    let ours: Vec<&PredictionRecord> = recs
        .iter()
        .filter(|r| r.im_id == 0 && r.scene_id.trim_start_matches('0').is_empty())
        .collect();
    assert_eq!(ours.len(), 2, "{recs:?}");
    let mut scores: Vec<f64> = ours.iter().map(|r| r.score.unwrap()).collect();
    scores.sort_by(f64::total_cmp);
    assert_eq!(scores, [0.4, 0.7]);
    for r in &ours {
        assert!(r.error.is_none(), "{r:?}");
        assert!(r.translation.unwrap().iter().all(|v| v.is_finite()));
    }
    // Frames without detections produce no pose records.
    assert!(
        recs.iter().all(|r| r.error.is_some() || r.im_id == 0),
        "{recs:?}"
    );
}
