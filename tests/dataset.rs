//! Dataset readers: BOP and NOCS layouts, detections, and errors naming the file.
#![cfg(feature = "tools")]
#![allow(clippy::needless_range_loop)]

use image::{ImageBuffer, Luma, Rgb};
use std::path::Path;
use unipose9d::Error;
use unipose9d::io::Intrinsics;
use unipose9d::tools::dataset::detections::{
    by_frame, decode_coco_rle_string, load_detections, rle_to_mask,
};
use unipose9d::tools::dataset::{Dataset, DatasetOptions, Format, MaskSource};

fn png16(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u16) {
    ImageBuffer::<Luma<u16>, _>::from_fn(w, h, |x, y| Luma([f(x, y)]))
        .save(path)
        .unwrap();
}
fn png8(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) {
    ImageBuffer::<Luma<u8>, _>::from_fn(w, h, |x, y| Luma([f(x, y)]))
        .save(path)
        .unwrap();
}
fn rgb(path: &Path, w: u32, h: u32) {
    ImageBuffer::<Rgb<u8>, _>::from_fn(w, h, |x, y| Rgb([x as u8, y as u8, 9]))
        .save(path)
        .unwrap();
}
fn write(path: &Path, s: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, s).unwrap();
}

/// A BOP split with scene 000001 (images 0 and 3, two objects in image 0) and scene 000002 (one
/// image, no ground truth), plus models_info.json.
fn bop_split(root: &Path) {
    let s1 = root.join("000001");
    for d in ["rgb", "depth", "mask_visib"] {
        std::fs::create_dir_all(s1.join(d)).unwrap();
    }
    write(
        &s1.join("scene_camera.json"),
        r#"{"0": {"cam_K": [100, 0, 16, 0, 101, 12, 0, 0, 1], "depth_scale": 0.1},
            "3": {"cam_K": [100, 0, 16, 0, 101, 12, 0, 0, 1], "depth_scale": 0.1}}"#,
    );
    write(
        &s1.join("scene_gt.json"),
        r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10, -20, 800], "obj_id": 5},
                  {"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 1200], "obj_id": 7}],
            "3": []}"#,
    );
    write(
        &s1.join("scene_gt_info.json"),
        r#"{"0": [{"bbox_obj": [2, 2, 10, 8], "bbox_visib": [2, 2, 10, 8], "px_count_all": 80,
                   "px_count_valid": 80, "px_count_visib": 80, "visib_fract": 1.0},
                  {"bbox_obj": [20, 4, 6, 6], "bbox_visib": [20, 4, 6, 6], "px_count_all": 36,
                   "px_count_valid": 30, "px_count_visib": 36, "visib_fract": 0.9}],
            "3": []}"#,
    );
    rgb(&s1.join("rgb/000000.png"), 32, 24);
    rgb(&s1.join("rgb/000003.jpg"), 32, 24);
    png16(&s1.join("depth/000000.png"), 32, 24, |_, _| 8000); // 0.8 m at 0.1 mm/unit
    png16(&s1.join("depth/000003.png"), 32, 24, |_, _| 8000);
    png8(&s1.join("mask_visib/000000_000000.png"), 32, 24, |x, y| {
        if (2..12).contains(&x) && (2..10).contains(&y) {
            255
        } else {
            0
        }
    });
    png8(&s1.join("mask_visib/000000_000001.png"), 32, 24, |x, y| {
        if (20..26).contains(&x) && (4..10).contains(&y) {
            255
        } else {
            0
        }
    });
    let s2 = root.join("000002");
    write(
        &s2.join("scene_camera.json"),
        r#"{"0": {"cam_K": [90, 0, 16, 0, 90, 12, 0, 0, 1]}}"#,
    );
    write(
        &root.join("models_info.json"),
        r#"{"5": {"diameter": 150.0, "min_x": -50, "min_y": -40, "min_z": -30,
                  "size_x": 100, "size_y": 80, "size_z": 60,
                  "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 5, 0, 0, 0, 1]]},
            "7": {"diameter": 90.0, "min_x": -10, "min_y": -10, "min_z": -10,
                  "size_x": 20, "size_y": 20, "size_z": 20,
                  "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}"#,
    );
}

#[test]
fn bop_split_records() {
    let t = tempfile::tempdir().unwrap();
    bop_split(t.path());
    let ds = Dataset::open(t.path(), Format::Bop, &DatasetOptions::default()).unwrap();
    assert!(ds.problems.is_empty(), "{:?}", ds.problems);
    assert_eq!(ds.frames.len(), 3);
    assert_eq!(ds.num_objects(), 2);
    let ids: Vec<(u64, u64)> = ds.frames.iter().map(|f| (f.scene_id, f.im_id)).collect();
    assert_eq!(ids, vec![(1, 0), (1, 3), (2, 0)]);
    let f = ds.frame(1, 0).unwrap();
    let cam = f.camera.unwrap();
    assert_eq!(cam.depth_scale, 0.1);
    assert_eq!(
        cam.intrinsics,
        Intrinsics::new(100.0, 101.0, 16.0, 12.0).unwrap()
    );
    let o = &f.objects[1];
    assert_eq!(o.obj_id, 7);
    let pose = o.camera_from_object.unwrap();
    assert_eq!(pose.translation, [0.0, 0.0, 1.2]); // mm → m
    assert_eq!(
        pose.rotation,
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    );
    assert_eq!(o.bbox_visib, Some([20, 4, 6, 6]));
    assert_eq!(o.visib_fract, Some(0.9));
    assert_eq!(o.size, Some([0.02, 0.02, 0.02])); // from models_info, mm → m
    assert_eq!(
        f.objects[0].camera_from_object.unwrap().translation,
        [0.01, -0.02, 0.8]
    );
    // Frames and masks load.
    let frame = f.load().unwrap();
    assert_eq!((frame.width(), frame.height()), (32, 24));
    assert!((frame.depth.at(3, 3) - 0.8).abs() < 1e-6);
    let m = f.load_mask(0, 32, 24).unwrap();
    assert_eq!(m.count(), 80);
    assert_eq!(m.bbox(), Some([2, 11, 2, 9]));
    // The JPEG frame, and the scene without ground truth.
    assert!(ds.frame(1, 3).unwrap().rgb_path.ends_with("rgb/000003.jpg"));
    assert_eq!(ds.frame(1, 3).unwrap().load().unwrap().width(), 32);
    let s2 = ds.frame(2, 0).unwrap();
    assert!(s2.objects.is_empty());
    assert_eq!(s2.camera.unwrap().depth_scale, 1.0);
    // models_info.
    let m5 = &ds.models[&5];
    assert_eq!(m5.diameter, Some(0.15));
    assert_eq!(m5.size, Some([0.1, 0.08, 0.06]));
    // Symmetries: the rotation part only (offsets are not kept).
    assert_eq!(m5.symmetry.discrete[0][0], [-1.0, 0.0, 0.0]);
    assert!(m5.symmetry.continuous.is_empty());
    assert_eq!(ds.models[&7].symmetry.continuous, vec![[0.0, 0.0, 1.0]]);
    // A single scene folder opens too; the depth scale can be overridden.
    let opts = DatasetOptions {
        depth_scale: Some(1.0),
        ..Default::default()
    };
    let one = Dataset::open(t.path().join("000001"), Format::Bop, &opts).unwrap();
    assert_eq!(one.frames.len(), 2);
    assert!((one.frames[0].load().unwrap().depth.at(0, 0) - 8.0).abs() < 1e-5);
}

#[test]
fn bop_malformed_files_name_the_file_and_spare_the_rest() {
    let t = tempfile::tempdir().unwrap();
    bop_split(t.path());
    // Scene 2: broken JSON → a dataset problem naming the file; scene 1 still opens.
    let cam2 = t.path().join("000002/scene_camera.json");
    write(&cam2, r#"{"0": {"cam_K": [90, 0, 16"#);
    // Scene 1 image 3: a wrong depth scale → that frame carries the problem.
    let cam1 = t.path().join("000001/scene_camera.json");
    write(
        &cam1,
        r#"{"0": {"cam_K": [100, 0, 16, 0, 101, 12, 0, 0, 1], "depth_scale": 0.1},
            "3": {"cam_K": [100, 0, 16, 0, 101, 12, 0, 0, 1], "depth_scale": -0.1}}"#,
    );
    let ds = Dataset::open(t.path(), Format::Bop, &DatasetOptions::default()).unwrap();
    assert_eq!(ds.problems.len(), 1);
    let p = ds.problems[0].to_string();
    assert!(
        p.contains(&cam2.display().to_string()) && p.contains("invalid JSON"),
        "{p}"
    );
    assert_eq!(ds.frames.len(), 2);
    let e = ds.frame(1, 3).unwrap().load().unwrap_err();
    assert!(e.to_string().contains(&cam1.display().to_string()), "{e}");
    assert!(e.to_string().contains("depth_scale"), "{e}");
    assert!(ds.frame(1, 0).unwrap().load().is_ok());
    // A missing image names the file.
    std::fs::remove_file(t.path().join("000001/depth/000000.png")).unwrap();
    let e = ds.frame(1, 0).unwrap().load().unwrap_err();
    assert!(matches!(e, Error::Io { .. }));
    assert!(e.to_string().contains("depth/000000.png"), "{e}");
    // A broken scene_gt entry names scene_gt.json.
    write(
        &t.path().join("000001/scene_gt.json"),
        r#"{"0": [{"cam_R_m2c": [1, 0, 0], "cam_t_m2c": [0, 0, 1], "obj_id": 1}]}"#,
    );
    let ds = Dataset::open(t.path(), Format::Bop, &DatasetOptions::default()).unwrap();
    let e = ds.frame(1, 0).unwrap().load().unwrap_err();
    assert!(
        e.to_string().contains("scene_gt.json") && e.to_string().contains("cam_R_m2c"),
        "{e}"
    );
    // Not a dataset at all.
    let empty = tempfile::tempdir().unwrap();
    let e = Dataset::open(empty.path(), Format::Bop, &DatasetOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no BOP scene"), "{e}");
    let e = Dataset::open(
        empty.path().join("nope"),
        Format::Nocs,
        &DatasetOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, Error::Io { .. }));
}

fn nocs_scene(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for id in ["0000", "0001"] {
        rgb(&dir.join(format!("{id}_color.png")), 32, 24);
        png16(&dir.join(format!("{id}_depth.png")), 32, 24, |x, _| {
            500 + x as u16
        });
        png8(
            &dir.join(format!("{id}_mask.png")),
            32,
            24,
            |x, _| match x {
                0..=9 => 1,
                10..=19 => 2,
                _ => 255,
            },
        );
        write(
            &dir.join(format!("{id}_meta.txt")),
            "1 1 bottle_red_stanford_norm\n2 6 02876657 1a7ba1f4c892e2da30711cdbdbc73924\n\n",
        );
    }
    write(
        &dir.join("0000_gt.json"),
        r#"{"objects": [{"inst_id": 2, "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                         "translation": [0.1, 0.0, 0.6], "size": [0.1, 0.12, 0.1],
                         "handle_visible": false}]}"#,
    );
}

#[test]
fn nocs_layout_records() {
    let t = tempfile::tempdir().unwrap();
    nocs_scene(&t.path().join("scene_3"));
    // No intrinsics anywhere: an error naming where they were expected.
    let ds = Dataset::open(t.path(), Format::Nocs, &DatasetOptions::default()).unwrap();
    assert_eq!(ds.problems.len(), 1);
    assert!(ds.problems[0].to_string().contains("intrinsics.json"));
    // With the REAL275 preset.
    let opts = DatasetOptions {
        intrinsics: Some(Intrinsics::nocs_real()),
        ..Default::default()
    };
    let ds = Dataset::open(t.path(), Format::Nocs, &opts).unwrap();
    assert!(ds.problems.is_empty());
    assert_eq!(ds.frames.len(), 2);
    let f = &ds.frames[0];
    assert_eq!((f.scene_id, f.scene.as_str(), f.im_id), (3, "scene_3", 0));
    assert_eq!(f.objects.len(), 2);
    let (a, b) = (&f.objects[0], &f.objects[1]);
    assert_eq!(
        (a.inst_id, a.obj_id, a.category.as_deref()),
        (Some(1), 1, Some("bottle"))
    );
    assert_eq!(b.category.as_deref(), Some("mug"));
    assert_eq!(
        b.model_name.as_deref(),
        Some("02876657 1a7ba1f4c892e2da30711cdbdbc73924")
    );
    assert!(a.camera_from_object.is_none());
    assert_eq!(b.camera_from_object.unwrap().translation, [0.1, 0.0, 0.6]);
    assert_eq!(b.size, Some([0.1, 0.12, 0.1]));
    assert_eq!(b.handle_visible, Some(false));
    let frame = f.load().unwrap();
    assert_eq!(frame.intrinsics, Intrinsics::nocs_real());
    assert!((frame.depth.at(4, 0) - 0.504).abs() < 1e-6);
    assert_eq!(f.load_mask(1, 32, 24).unwrap().count(), 10 * 24);
    assert!(f.load_mask(2, 32, 24).is_err());
    // intrinsics.json in the scene folder wins over the preset.
    write(
        &t.path().join("scene_3/intrinsics.json"),
        r#"{"fx": 300, "fy": 300, "cx": 16, "cy": 12}"#,
    );
    let ds = Dataset::open(t.path(), Format::Nocs, &opts).unwrap();
    assert_eq!(ds.frames[1].load().unwrap().intrinsics.fx, 300.0);
    // Malformed meta and sidecar name their files; the other frame is fine.
    write(&t.path().join("scene_3/0001_meta.txt"), "1 bottle x\n");
    write(
        &t.path().join("scene_3/0000_gt.json"),
        r#"{"objects": [{"inst_id": 9}]}"#,
    );
    let ds = Dataset::open(t.path(), Format::Nocs, &opts).unwrap();
    let e0 = ds.frames[0].load().unwrap_err().to_string();
    assert!(
        e0.contains("0000_gt.json") && e0.contains("rotation"),
        "{e0}"
    );
    let e1 = ds.frames[1].load().unwrap_err().to_string();
    assert!(
        e1.contains("0001_meta.txt") && e1.contains("line 1"),
        "{e1}"
    );
}

#[test]
fn nocs_camera_rgb_depth_encoding() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path();
    rgb(&d.join("0000_color.png"), 4, 2);
    // CAMERA depth: 3-channel 8-bit, value = G·256 + B.
    ImageBuffer::<Rgb<u8>, _>::from_fn(4, 2, |x, _| Rgb([0, 3, x as u8]))
        .save(d.join("0000_depth.png"))
        .unwrap();
    png8(&d.join("0000_mask.png"), 4, 2, |_, _| 1);
    write(&d.join("0000_meta.txt"), "1 4 can_x\n");
    let opts = DatasetOptions {
        intrinsics: Some(Intrinsics::nocs_camera()),
        ..Default::default()
    };
    let ds = Dataset::open(d, Format::Nocs, &opts).unwrap();
    let f = ds.frames[0].load().unwrap();
    assert!((f.depth.at(2, 1) - 0.770).abs() < 1e-6); // 3·256 + 2 = 770 mm
}

#[test]
fn detections_files() {
    let t = tempfile::tempdir().unwrap();
    png8(
        &t.path().join("m.png"),
        4,
        3,
        |x, _| if x < 2 { 255 } else { 0 },
    );
    png8(&t.path().join("ids.png"), 4, 3, |x, _| x as u8);
    let jl = t.path().join("dets.jsonl");
    write(
        &jl,
        concat!(
            r#"{"scene_id": 1, "im_id": 0, "obj_id": 5, "score": 0.9, "mask": "m.png"}"#,
            "\n",
            r#"{"scene_id": 1, "im_id": 0, "mask": "ids.png", "mask_id": 3}"#,
            "\n\n",
            r#"{"scene_id": 2, "image_id": 4, "segmentation": {"size": [3, 4], "counts": [1, 2, 9]}}"#,
            "\n",
            r#"{"scene_id": 2, "im_id": 4, "bbox": [1, 1, 2, 1.5]}"#,
            "\n"
        ),
    );
    let dets = load_detections(&jl).unwrap();
    assert_eq!(dets.len(), 4);
    assert_eq!((dets[0].obj_id, dets[0].score), (Some(5), Some(0.9)));
    assert_eq!(dets[0].mask, MaskSource::File(t.path().join("m.png")));
    assert_eq!(dets[0].mask.load(4, 3).unwrap().count(), 6);
    assert_eq!(dets[1].mask.load(4, 3).unwrap().count(), 3);
    // RLE column-major: 1 background, 2 foreground = pixels (0,1), (0,2) of column 0.
    let m = dets[2].mask.load(4, 3).unwrap();
    assert_eq!(m.count(), 2);
    assert!(m.get(0, 1) && m.get(0, 2) && !m.get(0, 0));
    // Box [1, 1, 2, 1.5] covers columns 1..3, rows 1..3.
    assert_eq!(dets[3].mask.load(4, 3).unwrap().count(), 4);
    let g = by_frame(dets);
    assert_eq!(g[&(1, 0)].len(), 2);
    assert_eq!(g[&(2, 4)].len(), 2);
    // JSON array form.
    let arr = t.path().join("dets.json");
    write(&arr, r#"[{"scene_id": 1, "im_id": 2, "mask": "m.png"}]"#);
    assert_eq!(load_detections(&arr).unwrap()[0].im_id, 2);
    // Errors name the file and the line.
    let bad = t.path().join("bad.jsonl");
    write(
        &bad,
        "{\"scene_id\": 1, \"im_id\": 0, \"mask\": \"m.png\"}\n{\"scene_id\": 1}\n",
    );
    let e = load_detections(&bad).unwrap_err().to_string();
    assert!(
        e.contains("bad.jsonl") && e.contains("line 2") && e.contains("im_id"),
        "{e}"
    );
    write(&bad, "{not json\n");
    let e = load_detections(&bad).unwrap_err().to_string();
    assert!(e.contains("line 1: invalid JSON"), "{e}");
}

#[test]
fn coco_rle() {
    // pycocotools rleFrString: 5 bits per character (offset 48), bit 0x20 = continuation, bit
    // 0x10 of the last character = sign; from the 4th value on, a delta to the value two before.
    assert_eq!(decode_coco_rle_string("0").unwrap(), vec![0]);
    assert_eq!(decode_coco_rle_string("12").unwrap(), vec![1, 2]);
    assert_eq!(decode_coco_rle_string("123").unwrap(), vec![1, 2, 3]);
    // The 4th value '4' is a delta to the 2nd: 2 + 4 = 6.
    assert_eq!(decode_coco_rle_string("1234").unwrap(), vec![1, 2, 3, 6]);
    // A negative delta: 'N' = 30 = 0x1e has the sign bit, so x = 30 − 32 = −2: 8 − 2 = 6.
    assert_eq!(decode_coco_rle_string("583N").unwrap(), vec![5, 8, 3, 6]);
    // 'P' = 32 (continuation, low bits 0), then '1': x = 1 << 5 = 32.
    assert_eq!(decode_coco_rle_string("P1").unwrap(), vec![32]);
    assert!(decode_coco_rle_string("P").is_err());
    assert!(decode_coco_rle_string(" ").is_err());
    let m = rle_to_mask(2, 2, &[1, 2, 1]).unwrap();
    assert_eq!(m.data, vec![false, true, true, false]);
    assert!(rle_to_mask(2, 2, &[1, 2]).is_err());
}

/// The synthetic generator's BOP output (src/tools/synth) reads back through the standard format: the
/// poses in metres equal its own `scene_gt_9d.json`, sizes come from `models_info.json`, and an
/// object preprocesses.
#[test]
fn reads_synthetic_bop_output() {
    use unipose9d::tools::synth::{SynthConfig, generate};
    let t = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        width: 160,
        height: 120,
        objects_min: 2,
        objects_max: 3,
        ..SynthConfig::default()
    };
    generate(t.path(), 2, 5, &cfg).unwrap();
    let ds = Dataset::open(t.path(), Format::Bop, &DatasetOptions::default()).unwrap();
    assert!(ds.problems.is_empty(), "{:?}", ds.problems);
    assert_eq!(ds.frames.len(), 2);
    for f in &ds.frames {
        let dir = t.path().join(&f.scene);
        let gt9: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("scene_gt_9d.json")).unwrap()).unwrap();
        let list = gt9[f.im_id.to_string()].as_array().unwrap();
        assert_eq!(list.len(), f.objects.len());
        let frame = f.load().unwrap();
        for (o, g) in f.objects.iter().zip(list) {
            let t_m: Vec<f64> = g["cam_t_m2c_m"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let pose = o.camera_from_object.unwrap();
            for k in 0..3 {
                assert!((pose.translation[k] - t_m[k]).abs() < 1e-9);
            }
            let size: Vec<f64> = g["size_m"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let s = o.size.unwrap();
            for k in 0..3 {
                assert!((s[k] - size[k]).abs() < 1e-6, "{s:?} vs {size:?}");
            }
            assert_eq!(o.category.as_deref(), g["category"].as_str());
            let mask = f.load_mask(o.index, frame.width(), frame.height()).unwrap();
            let cfg = unipose9d::preprocess::PreprocessConfig {
                image_size: 32,
                ..Default::default()
            };
            let p = unipose9d::preprocess::preprocess(
                &frame,
                &mask,
                &cfg,
                &mut unipose9d::rng::seeded(1),
            );
            // Heavily occluded objects may have too few points; others preprocess.
            match p {
                Ok(p) => {
                    // The points lie near the object's centre (within its size).
                    let c: Vec<f64> = (0..3)
                        .map(|k| {
                            p.points.iter().map(|q| q[k] as f64).sum::<f64>()
                                / p.points.len() as f64
                        })
                        .collect();
                    let d = (0..3).map(|k| (c[k] - t_m[k]).powi(2)).sum::<f64>().sqrt();
                    assert!(
                        d < s.iter().cloned().fold(0.0, f64::max),
                        "centroid {d} m off"
                    );
                }
                Err(Error::TooFew { .. }) => {}
                Err(e) => panic!("{e}"),
            }
        }
    }
}

#[test]
fn extreme_boxes_and_rle_sizes_are_errors_or_clipped() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("d.jsonl");
    write(
        &p,
        concat!(
            r#"{"scene_id": 1, "im_id": 0, "bbox": [1e300, -5, -3, 1e18]}"#,
            "\n",
            r#"{"scene_id": 1, "im_id": 0, "bbox": [-1e30, 1, 1e31, 2]}"#,
            "\n",
            r#"{"scene_id": 1, "im_id": 0, "segmentation": {"size": [65536, 65536], "counts": [4294967295, 1]}}"#,
            "\n"
        ),
    );
    let d = load_detections(&p).unwrap();
    assert_eq!(d[0].mask.load(8, 6).unwrap().count(), 0);
    assert_eq!(d[1].mask.load(8, 6).unwrap().count(), 16);
    let e = d[2].mask.load(8, 6).unwrap_err();
    assert!(matches!(e, Error::ShapeMismatch { .. }), "{e:?}");
    assert!(rle_to_mask(65536, 65536, &[u32::MAX, 1]).is_err());
}
