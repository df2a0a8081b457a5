//! A newcomer's path: the binary runs from any folder with its compiled-in model, `estimate
//! --detections` takes the `batch` detections format, `estimate` and `batch` give the same pose
//! for the same frame, object and seed, `--truth` refuses a ground truth of another frame, and
//! `batch` prints per-object errors as text with `--quiet` (no terminal).

mod common;

use std::path::Path;
use std::process::Command;

use common::{s, sample, weights};
use serde_json::{Value, json};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_unipose9d"));
    c.env_remove("UNIPOSE9D_WEIGHTS");
    c
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn ok(o: &std::process::Output) -> String {
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

/// The poses of an estimate JSON, by object index.
fn poses(v: &Value) -> Vec<Value> {
    v["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["camera_from_object"].clone())
        .collect()
}

#[test]
#[cfg(feature = "embedded-weights")]
fn binary_copied_outside_the_repository_runs_estimate_without_weights() {
    // The binary alone, in a folder that has nothing of the checkout, run from there.
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("unipose9d");
    std::fs::copy(env!("CARGO_BIN_EXE_unipose9d"), &exe).unwrap();
    let o = Command::new(&exe)
        .env_remove("UNIPOSE9D_WEIGHTS")
        .current_dir(dir.path())
        .args(["estimate", "--frame"])
        .arg(sample("000000"))
        .args(["--preset", "fast", "--out", "pose.json"])
        .output()
        .unwrap();
    let stdout = ok(&o);
    assert_eq!(stdout.matches("ground truth  t = ").count(), 4, "{stdout}");
    let v = read_json(&dir.path().join("pose.json"));
    assert_eq!(
        v["inputs"]["weights"],
        "<embedded weights/unipose9d.safetensors>"
    );
    assert!(
        v["objects"]
            .as_array()
            .unwrap()
            .iter()
            .all(|o| o["ok"] == true)
    );
    // The compiled-in model is the committed file: same poses as --weights FILE.
    let o = Command::new(&exe)
        .current_dir(dir.path())
        .env(
            "UNIPOSE9D_WEIGHTS",
            Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/unipose9d.safetensors"),
        )
        .args(["estimate", "--frame"])
        .arg(sample("000000"))
        .args(["--preset", "fast", "--out", "pose2.json"])
        .output()
        .unwrap();
    ok(&o);
    let v2 = read_json(&dir.path().join("pose2.json"));
    assert!(
        v2["inputs"]["weights"]
            .as_str()
            .unwrap()
            .ends_with("unipose9d.safetensors")
    );
    assert_eq!(poses(&v), poses(&v2));
    // A missing override is an error naming it, never a silent fallback.
    let o = Command::new(&exe)
        .current_dir(dir.path())
        .env("UNIPOSE9D_WEIGHTS", "/nonexistent/w.safetensors")
        .args(["estimate", "--frame"])
        .arg(sample("000000"))
        .args(["--out", "pose3.json"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/w.safetensors"));
    assert!(!dir.path().join("pose3.json").exists());
}

/// COCO RLE (uncompressed, column-major, starting with background) of a binary PNG mask.
fn rle_of(path: &Path) -> Value {
    let img = image::open(path).unwrap().to_luma8();
    let (w, h) = img.dimensions();
    let mut counts = Vec::new();
    let (mut cur, mut run) = (false, 0u32);
    for u in 0..w {
        for v in 0..h {
            let on = img.get_pixel(u, v)[0] != 0;
            if on != cur {
                counts.push(run);
                run = 0;
                cur = on;
            }
            run += 1;
        }
    }
    counts.push(run);
    json!({"size": [h, w], "counts": counts})
}

#[test]
fn estimate_detections_on_the_sample() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let vis = |k: usize| sample(&format!("000000/mask_visib/000000_{k:06}.png"));
    // Object 0 as a PNG path, object 1 as COCO RLE, object 2 as a box; another frame's detection
    // is ignored.
    let dets = json!([
        {"scene_id": 0, "im_id": 0, "score": 0.9, "mask": s(&vis(0))},
        {"scene_id": 0, "im_id": 0, "score": 0.8, "segmentation": rle_of(&vis(1))},
        {"scene_id": 0, "im_id": 0, "bbox": [300, 200, 60, 50]},
        {"scene_id": 0, "im_id": 5, "bbox": [0, 0, 10, 10]},
    ]);
    let det_path = dir.path().join("dets.json");
    std::fs::write(&det_path, dets.to_string()).unwrap();
    let run = |extra: &[&str], out: &str| {
        let out = dir.path().join(out);
        let o = bin()
            .arg("estimate")
            .args(extra)
            .args(["--weights", &s(&w), "--preset", "fast", "--out", &s(&out)])
            .output()
            .unwrap();
        (o, out)
    };
    let (o, out) = run(
        &[
            "--frame",
            &s(&sample("000000")),
            "--detections",
            &s(&det_path),
        ],
        "det.json",
    );
    ok(&o);
    let v = read_json(&out);
    let objs = v["objects"].as_array().unwrap();
    assert_eq!(objs.len(), 3);
    assert!(objs.iter().all(|o| o["ok"] == true), "{v}");
    assert_eq!(objs[0]["mask"], s(&vis(0)));
    assert!(objs[1]["mask"].as_str().unwrap().ends_with("dets.json[1]"));
    // Detection k is instance k of the frame: the PNG detection of ground-truth object 0 gives
    // exactly the pose of object 0 from the dataset's own masks (same key, same seed).
    let (o, out) = run(&["--frame", &s(&sample("000000"))], "gt.json");
    ok(&o);
    let g = read_json(&out);
    assert_eq!(poses(&v)[0], poses(&g)[0]);
    assert_eq!(v["objects"][0]["seed"], g["objects"][0]["seed"]);

    // Separate files: the same detections file, frame picked by --scene-id/--image-id.
    let files = |extra: &[&str], out: &str| {
        let mut a: Vec<String> = [
            "--rgb",
            &s(&sample("000000/rgb/000000.jpg")),
            "--depth",
            &s(&sample("000000/depth/000000.png")),
            "--intrinsics",
            &s(&sample("000000/scene_camera.json")),
            "--detections",
            &s(&det_path),
        ]
        .iter()
        .map(|x| x.to_string())
        .collect();
        a.extend(extra.iter().map(|x| x.to_string()));
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        run(&refs, out)
    };
    let (o, out) = files(&["--scene-id", "0", "--image-id", "0"], "files.json");
    ok(&o);
    assert_eq!(poses(&read_json(&out)), poses(&v));
    // Two frames in the file and none picked: refused, naming the way out.
    let (o, out) = files(&[], "none.json");
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--image-id"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(!out.exists());
}

#[test]
fn estimate_and_batch_give_the_same_pose_for_the_same_object_and_seed() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let est = dir.path().join("est.json");
    ok(&bin()
        .args(["estimate", "--frame", &s(&sample("000000"))])
        .args([
            "--weights",
            &s(&w),
            "--preset",
            "fast",
            "--seed",
            "11",
            "--out",
            &s(&est),
        ])
        .output()
        .unwrap());
    let res = dir.path().join("r.jsonl");
    ok(&bin()
        .args(["batch", "--dataset", &s(&sample("")), "--format", "bop"])
        .args([
            "--weights",
            &s(&w),
            "--preset",
            "fast",
            "--seed",
            "11",
            "--quiet",
        ])
        .args(["--out", &s(&res)])
        .output()
        .unwrap());
    let v = read_json(&est);
    let recs: Vec<Value> = std::fs::read_to_string(&res)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(recs.len(), 4);
    for (k, o) in v["objects"].as_array().unwrap().iter().enumerate() {
        let r = recs
            .iter()
            .find(|r| r["inst_id"] == k as u64)
            .unwrap_or_else(|| panic!("no record for instance {k}"));
        let p = &o["camera_from_object"];
        assert_eq!(p["rotation"], r["rotation"], "object {k} rotation");
        assert_eq!(p["translation"], r["translation"], "object {k} translation");
        assert_eq!(p["size"], r["size"], "object {k} size");
    }
    // Separate files with the frame's ids give the same poses too.
    let files = dir.path().join("files.json");
    let mut cmd = bin();
    cmd.args(["estimate", "--rgb", &s(&sample("000000/rgb/000000.jpg"))])
        .args(["--depth", &s(&sample("000000/depth/000000.png"))])
        .args(["--intrinsics", &s(&sample("000000/scene_camera.json"))])
        .args(["--scene-id", "0", "--image-id", "0"]);
    for k in 0..4 {
        cmd.args([
            "--mask",
            &s(&sample(&format!("000000/mask_visib/000000_{k:06}.png"))),
        ]);
    }
    ok(&cmd
        .args([
            "--weights",
            &s(&w),
            "--preset",
            "fast",
            "--seed",
            "11",
            "--out",
            &s(&files),
        ])
        .output()
        .unwrap());
    assert_eq!(poses(&read_json(&files)), poses(&v));
}

#[test]
fn truth_of_another_frame_is_refused() {
    // The flat sample files are the seed-3 frame (320×240); samples/synth/000000 is another scene
    // (640×480): comparing them used to print a 48.9 cm error.
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let out = dir.path().join("pose.json");
    let o = bin()
        .args([
            "estimate",
            "--rgb",
            &s(&sample("rgb.png")),
            "--depth",
            &s(&sample("depth.png")),
        ])
        .args(["--mask", &s(&sample("mask_0.png"))])
        .args(["--intrinsics", &s(&sample("intrinsics.json"))])
        .args(["--truth", &s(&sample(""))])
        .args(["--weights", &s(&w), "--out", &s(&out)])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("is not the input frame") && err.contains("640×480"),
        "{err}"
    );
    assert!(!out.exists());
    // The frame's own files are accepted.
    let o = bin()
        .args(["estimate", "--rgb", &s(&sample("000000/rgb/000000.jpg"))])
        .args(["--depth", &s(&sample("000000/depth/000000.png"))])
        .args(["--mask", &s(&sample("000000/mask_visib/000000_000000.png"))])
        .args(["--intrinsics", &s(&sample("000000/scene_camera.json"))])
        .args(["--truth", &s(&sample(""))])
        .args(["--weights", &s(&w), "--preset", "fast", "--out", &s(&out)])
        .output()
        .unwrap();
    ok(&o);
    assert_eq!(
        read_json(&out)["objects"][0]["truth"]["class_name"],
        "chair"
    );
}

#[test]
fn batch_prints_object_errors_as_text_when_quiet() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    // One detection with an empty box: that object fails.
    let det = dir.path().join("dets.jsonl");
    std::fs::write(
        &det,
        "{\"scene_id\": 0, \"im_id\": 0, \"bbox\": [0, 0, 0, 0]}\n",
    )
    .unwrap();
    let res = dir.path().join("r.jsonl");
    let o = bin()
        .args([
            "batch",
            "--dataset",
            &s(&sample("")),
            "--detections",
            &s(&det),
        ])
        .args([
            "--weights",
            &s(&w),
            "--preset",
            "fast",
            "--quiet",
            "--out",
            &s(&res),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    // A failed record makes batch exit 1 (without --allow-failures), with the summary.
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("error: scene 0 image 0 object 0: "), "{err}");
    assert!(!err.contains("Some("), "{err}");
}
