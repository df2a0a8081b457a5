//! End-to-end scoring: a small BOP-layout dataset written here, predictions derived from its
//! ground truth with known errors, scored by the library and by `unipose9d eval`.
#![cfg(feature = "tools")]

use std::path::Path;
use std::process::Command;

use glam::{DMat3, DVec3};
use serde_json::{Value, json};
use unipose9d::geometry::{mat3_from_rows, mat3_rows};
use unipose9d::tools::dataset::{Dataset, DatasetOptions, Format};
use unipose9d::tools::eval::dataset_gt::gt_records;
use unipose9d::tools::eval::protocols::{EvalConfig, Protocol, Report, evaluate};
use unipose9d::tools::eval::record::{GtRecord, PredictionRecord, write_jsonl};

const SIZES: [[f64; 3]; 3] = [[0.06, 0.20, 0.06], [0.12, 0.10, 0.09], [0.16, 0.08, 0.05]];
const CLASSES: [&str; 3] = ["bottle", "mug", "box"];

/// Two scenes × two images × three objects (ids 1 bottle, 2 mug, 3 box), poses in mm.
fn write_dataset(dir: &Path) {
    let mut models = serde_json::Map::new();
    for (i, s) in SIZES.iter().enumerate() {
        let mut m = json!({
            "diameter": 1000.0 * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt(),
            "min_x": -500.0 * s[0], "min_y": -500.0 * s[1], "min_z": -500.0 * s[2],
            "size_x": 1000.0 * s[0], "size_y": 1000.0 * s[1], "size_z": 1000.0 * s[2],
            "category": CLASSES[i],
        });
        if i == 0 {
            m["symmetries_continuous"] = json!([{"axis": [0, 1, 0], "offset": [0, 0, 0]}]);
        }
        if i == 2 {
            m["symmetries_discrete"] = json!([[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]);
        }
        models.insert((i + 1).to_string(), m);
    }
    std::fs::write(
        dir.join("models_info.json"),
        Value::Object(models).to_string(),
    )
    .unwrap();
    for scene in 0..2u32 {
        let sd = dir.join(format!("{scene:06}"));
        std::fs::create_dir_all(&sd).unwrap();
        let mut gt = serde_json::Map::new();
        let mut cams = serde_json::Map::new();
        for im in 0..2u32 {
            cams.insert(
                im.to_string(),
                json!({"cam_K": [600.0, 0.0, 320.0, 0.0, 600.0, 240.0, 0.0, 0.0, 1.0], "depth_scale": 1.0}),
            );
            let list: Vec<Value> = (0..3u32)
                .map(|k| {
                    let r = DMat3::from_euler(
                        glam::EulerRot::XYZ,
                        0.3 * f64::from(k + scene),
                        -0.2 * f64::from(im + 1),
                        0.5 * f64::from(k),
                    );
                    let rows = mat3_rows(r);
                    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
                    let t = [
                        -150.0 + 150.0 * f64::from(k),
                        20.0 * f64::from(im),
                        700.0 + 50.0 * f64::from(scene),
                    ];
                    json!({"cam_R_m2c": flat, "cam_t_m2c": t, "obj_id": k + 1})
                })
                .collect();
            gt.insert(im.to_string(), Value::Array(list));
        }
        std::fs::write(sd.join("scene_gt.json"), Value::Object(gt).to_string()).unwrap();
        std::fs::write(
            sd.join("scene_camera.json"),
            Value::Object(cams).to_string(),
        )
        .unwrap();
    }
}

fn load_gt(dir: &Path) -> Vec<GtRecord> {
    let ds = Dataset::open(dir, Format::Bop, &DatasetOptions::default()).unwrap();
    let (gts, problems) = gt_records(&ds, "tiny", None);
    assert!(problems.is_empty(), "{problems:?}");
    gts
}

/// One prediction per ground truth, transformed by `f(index, gt) -> (R, t, s)`.
fn predictions(
    gts: &[GtRecord],
    f: impl Fn(usize, &GtRecord) -> (DMat3, DVec3, DVec3),
) -> Vec<PredictionRecord> {
    gts.iter()
        .enumerate()
        .map(|(i, g)| {
            let (r, t, s) = f(i, g);
            let mut p = PredictionRecord::new("tiny", &g.scene_id, g.im_id, &r, t, s);
            p.inst_id = Some(g.inst_id);
            p.obj_id = g.obj_id;
            p.score = Some(1.0 - 0.01 * i as f64);
            p
        })
        .collect()
}

fn exact(g: &GtRecord) -> (DMat3, DVec3, DVec3) {
    (
        mat3_from_rows(g.rotation),
        DVec3::from_array(g.translation),
        DVec3::from_array(g.size),
    )
}

#[test]
fn bop_reader_builds_box_centred_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path());
    let gts = load_gt(dir.path());
    assert_eq!(gts.len(), 12);
    assert_eq!(gts[0].class(), "bottle");
    assert_eq!(gts[0].symmetry.continuous.len(), 1);
    assert_eq!(gts[2].symmetry.discrete.len(), 1);
    assert!((gts[1].size[0] - 0.12).abs() < 1e-12);
    assert!((gts[0].translation[2] - 0.7).abs() < 1e-12);
}

#[test]
fn perfect_and_perturbed_predictions_score_as_computed_by_hand() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path());
    let gts = load_gt(dir.path());
    let cfg = EvalConfig::default();

    // Perfect, except bottles turned 90° about their symmetry axis (y) and boxes by 180° about z.
    let preds = predictions(&gts, |_, g| {
        let (r, t, s) = exact(g);
        match g.class() {
            "bottle" => (r * DMat3::from_rotation_y(1.3), t, s),
            "box" => (r * DMat3::from_rotation_z(std::f64::consts::PI), t, s),
            _ => (r, t, s),
        }
    });
    let Report::Nocs(n) = evaluate(Protocol::Nocs, &cfg, &gts, &preds) else {
        panic!()
    };
    // The box is not y-symmetric under NOCS rules: its 180° flip fails every pose threshold.
    assert_eq!(n.per_class["bottle"].deg5_cm2, 1.0);
    assert_eq!(n.per_class["mug"].deg5_cm2, 1.0);
    assert_eq!(n.per_class["box"].deg10_cm5, 0.0);
    assert_eq!(n.per_class["box"].iou75, 1.0); // a 180° flip leaves the box in place
    assert!((n.mean.deg5_cm2 - 2.0 / 3.0).abs() < 1e-12);
    assert_eq!(n.mean.iou50, 1.0);

    let Report::Pace(p) = evaluate(Protocol::Pace, &cfg, &gts, &preds) else {
        panic!()
    };
    // PACE uses the models_info symmetries: all three classes are exact.
    assert_eq!(p.mean.iou50, 1.0);
    assert_eq!(p.mean.ap_0_5cm, 1.0);
    // AP@0:20° averages 21 thresholds; 0° is missed by rounding (error ~1e-6°), 1°…20° hit.
    assert!(
        p.mean.ap_0_20deg >= 20.0 / 21.0 - 1e-12,
        "{}",
        p.mean.ap_0_20deg
    );

    let Report::Omni6d(o) = evaluate(Protocol::Omni6d, &cfg, &gts, &preds) else {
        panic!()
    };
    assert!((o.mean.auc_iou75 - 1.0).abs() < 1e-12);
    assert!((o.mean.vus_5deg_2cm - 1.0).abs() < 1e-12);

    // Translation offset of 3 cm along the object x axis; rotation 3° (first half) or 8°.
    let d = 0.03;
    let preds = predictions(&gts, |i, g| {
        let (r, t, s) = exact(g);
        let a = if i < 6 { 3.0f64 } else { 8.0 };
        let rp = r * DMat3::from_rotation_x(a.to_radians());
        (rp, t + r * DVec3::new(d, 0.0, 0.0), s)
    });
    let Report::Xdomain(x) = evaluate(Protocol::Xdomain, &cfg, &gts, &preds) else {
        panic!()
    };
    assert_eq!(x.all.n_gt, 12);
    assert!((x.all.acc_5deg - 0.5).abs() < 1e-12);
    assert_eq!(x.all.acc_2cm, 0.0);
    assert!(
        (x.all.median_deg - 5.5).abs() < 1e-6,
        "{}",
        x.all.median_deg
    );
    let Report::Nocs(n) = evaluate(Protocol::Nocs, &cfg, &gts, &preds) else {
        panic!()
    };
    assert_eq!(n.mean.deg10_cm2, 0.0);
    assert_eq!(n.mean.deg10_cm5, 1.0);
    // Mug: 3° or 8° about x → 5°5cm matches exactly the 3° half (2 of 4 objects); the pose AP
    // ranks by score: objects 1, 4 (3°) come before 7, 10 (8°): precision 1, 1 then recall ½.
    assert!((n.per_class["mug"].deg5_cm5 - 0.5).abs() < 1e-12);
    // IoU of an axis shift d: (s_x − d)/(s_x + d); the mug (s_x = 12 cm) has 9/15 = 0.6 → in
    // IoU50 but not IoU75 (the x-rotation changes it a little, never across 0.5 or 0.75).
    assert_eq!(n.per_class["mug"].iou50, 1.0);
    assert_eq!(n.per_class["mug"].iou75, 0.0);
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_unipose9d"))
}

#[test]
fn cli_writes_reports_and_plots_for_every_protocol() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("tiny");
    std::fs::create_dir_all(&data).unwrap();
    write_dataset(&data);
    let gts = load_gt(&data);
    let mut preds = predictions(&gts, |_, g| exact(g));
    // One failed object: an error record (counts as missing in omni6d/xdomain).
    preds[5].rotation = None;
    preds[5].translation = None;
    preds[5].size = None;
    preds[5].error = Some("too few valid points".into());
    let results = dir.path().join("results.jsonl");
    write_jsonl(&results, &preds).unwrap();
    for proto in ["nocs", "pace", "omni6d", "xdomain"] {
        let out = dir.path().join(format!("out_{proto}"));
        let o = bin()
            .args(["eval", "--results"])
            .arg(&results)
            .arg("--dataset")
            .arg(&data)
            .args(["--protocol", proto, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{proto}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let report: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap())
                .unwrap();
        assert_eq!(report["protocol"], proto);
        assert_eq!(report["input"]["prediction_errors"], 1);
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(md.contains("| Ours |"), "{md}");
        let pngs: Vec<_> = std::fs::read_dir(&out)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
            .collect();
        assert!(pngs.len() >= 2, "{proto}: {} plots", pngs.len());
        for p in pngs {
            let img = image::open(p.path()).unwrap();
            assert_eq!((img.width(), img.height()), (800, 560));
            let svg = std::fs::read_to_string(p.path().with_extension("svg")).unwrap();
            assert!(
                svg.starts_with("<svg") && svg.contains("<text"),
                "{proto}: svg"
            );
        }
        if proto == "xdomain" {
            assert_eq!(report["all"]["n_missing"], 1);
            assert!((report["all"]["acc_2cm"].as_f64().unwrap() - 11.0 / 12.0).abs() < 1e-12);
        }
    }
    // The official NOCS IoU flag is recorded in the report.
    let out = dir.path().join("out_nocs_official");
    let o = bin()
        .args(["eval", "--results"])
        .arg(&results)
        .arg("--dataset")
        .arg(&data)
        .args(["--protocol", "nocs", "--nocs-iou", "--no-plots", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success());
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["iou_mode"], "nocs-official");
}

#[test]
fn cli_reports_malformed_inputs_with_the_file_name() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("tiny");
    std::fs::create_dir_all(&data).unwrap();
    write_dataset(&data);
    let results = dir.path().join("broken.jsonl");
    std::fs::write(&results, "{\"scene_id\": 0, \"im_id\": 0}\n{not json\n").unwrap();
    let o = bin()
        .args(["eval", "--results"])
        .arg(&results)
        .arg("--dataset")
        .arg(&data)
        .args(["--protocol", "nocs", "--out"])
        .arg(dir.path().join("o"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("broken.jsonl") && err.contains("line 2"),
        "{err}"
    );

    // A broken scene_gt.json: a warning naming the file, the other scene is still scored.
    std::fs::write(&results, "").unwrap();
    std::fs::write(
        data.join("000001/scene_gt.json"),
        "{\"0\": [{\"obj_id\": 1}]}",
    )
    .unwrap();
    let out = dir.path().join("o2");
    let o = bin()
        .args(["eval", "--results"])
        .arg(&results)
        .arg("--dataset")
        .arg(&data)
        .args(["--protocol", "pace", "--no-plots", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("000001") && err.contains("scene_gt.json"),
        "{err}"
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["input"]["gt_objects"], 6);
    assert!(
        !report["input"]["gt_problems"]
            .as_array()
            .unwrap()
            .is_empty()
    );
}
