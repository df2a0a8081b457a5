//! `unipose9d estimate --rrd`: with the `viz` feature the recording is read back with
//! rerun's own decoder and every entity of `unipose9d::tools::viz` is checked against the frame and the
//! pose JSON; without it `--rrd` must be refused with a clear message.
//!
//! The estimates come from golden random-init weights of the `small` network (as in
//! `tests/cli_estimate.rs`): the poses are meaningless, but the recording must carry them exactly.

use std::path::Path;

mod common;
use common::{estimate_owned, s, sample_frame_args, weights};

/// The single-object-files mode on the committed sample, two masks, `--rrd`.
fn files_args(w: &Path, out: &Path, rrd: &Path) -> Vec<String> {
    let mut args = sample_frame_args(&["mask_0.png", "mask_1.png"], w);
    args.extend(["--seed", "3", "--out", &s(out), "--rrd", &s(rrd)].map(String::from));
    args
}

#[cfg(not(feature = "viz"))]
#[test]
fn rrd_without_viz_feature_is_refused_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let w = weights(dir.path());
    let out = dir.path().join("pose.json");
    let rrd = dir.path().join("out.rrd");
    let args = files_args(&w, &out, &rrd);
    let o = estimate_owned(&args);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("built without the viz feature; rebuild with --features cli,viz"),
        "{err}"
    );
    assert!(err.contains(&s(&rrd)), "{err}");
    // Refused before any work: neither the JSON nor the recording is written.
    assert!(!out.exists() && !rrd.exists());
}

#[cfg(feature = "viz")]
mod viz {
    use super::common::{estimate, sample};
    use super::*;

    use std::io::BufReader;

    use rerun::components::{
        DepthMeter, HalfSize3D, ImageBuffer, ImageFormat, PinholeProjection, Position3D,
        Resolution, RotationQuat, Text, Translation3D, Vector3D, ViewCoordinates,
    };
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    use rerun::{
        Arrows3D, Boxes3D, Component, ComponentDescriptor, DepthImage, EntityPath, Image, Pinhole,
        Points3D, Transform3D,
    };
    use serde_json::Value;
    use unipose9d::io::{self, Frame, Intrinsics, Mask};
    use unipose9d::tools::viz::{self, RrdOptions, VizObject};

    /// Every chunk of an .rrd file, decoded with rerun's own decoder.
    fn read_rrd(path: &Path) -> Vec<Chunk> {
        let file = std::fs::File::open(path).unwrap();
        DecoderApp::decode_lazy(BufReader::new(file))
            .map(|m| m.unwrap())
            .filter_map(|m| match m {
                LogMsg::ArrowMsg(_, a) => Some(Chunk::from_arrow_msg(&a).unwrap()),
                _ => None,
            })
            .collect()
    }

    /// The archetype names logged on an entity.
    fn archetypes(chunks: &[Chunk], entity: &str) -> Vec<String> {
        let ep = EntityPath::from(entity);
        let mut v: Vec<String> = chunks
            .iter()
            .filter(|c| c.entity_path() == &ep)
            .flat_map(|c| c.component_descriptors().cloned().collect::<Vec<_>>())
            .filter_map(|d| d.archetype.map(|a| a.to_string()))
            .collect();
        v.sort();
        v.dedup();
        v
    }

    /// Every logged batch of one component of an entity (one per row).
    fn batches<C: Component + Clone>(
        chunks: &[Chunk],
        entity: &str,
        d: ComponentDescriptor,
    ) -> Vec<Vec<C>> {
        let ep = EntityPath::from(entity);
        chunks
            .iter()
            .filter(|c| c.entity_path() == &ep)
            .flat_map(|c| {
                c.iter_component::<C>(d.component)
                    .map(|b| b.as_slice().to_vec())
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// The one batch of a component (logged exactly once).
    fn batch<C: Component + Clone>(
        chunks: &[Chunk],
        entity: &str,
        d: ComponentDescriptor,
    ) -> Vec<C> {
        let mut b = batches::<C>(chunks, entity, d.clone());
        assert_eq!(b.len(), 1, "{entity} {}: {} batches", d.component, b.len());
        b.remove(0)
    }

    fn f64s(v: &Value) -> Vec<f64> {
        serde_json::from_value(v.clone()).unwrap()
    }

    fn close(a: f64, b: f64, what: &str) {
        assert!(a.is_finite() && (a - b).abs() <= 1e-5, "{what}: {a} vs {b}");
    }

    /// The camera, RGB and depth entities against the frame.
    fn check_camera(chunks: &[Chunk], frame: &Frame) {
        let k = frame.intrinsics;
        let (w, h) = (frame.width() as u32, frame.height() as u32);
        assert!(archetypes(chunks, "world").contains(&"rerun.archetypes.ViewCoordinates".into()));
        let cam = archetypes(chunks, viz::CAMERA);
        for a in ["rerun.archetypes.Pinhole", "rerun.archetypes.Transform3D"] {
            assert!(cam.contains(&a.to_string()), "{cam:?}");
        }
        // Camera at the world origin, no rotation.
        let t = batch::<Translation3D>(chunks, viz::CAMERA, Transform3D::descriptor_translation());
        assert_eq!(t[0].0.0, [0.0; 3]);
        let q = batch::<RotationQuat>(chunks, viz::CAMERA, Transform3D::descriptor_quaternion());
        assert_eq!(q[0].0.0, [0.0, 0.0, 0.0, 1.0]);
        // K in column-major order, principal point shifted to rerun's pixel-corner convention.
        let m = batch::<PinholeProjection>(
            chunks,
            viz::CAMERA,
            Pinhole::descriptor_image_from_camera(),
        );
        let want = [k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx + 0.5, k.cy + 0.5, 1.0];
        // Exactly the f32 values of K (pixel values: an absolute 1e-5 would be below f32's ulp).
        assert_eq!(m[0].0.0, want.map(|x| x as f32));
        let r = batch::<Resolution>(chunks, viz::CAMERA, Pinhole::descriptor_resolution());
        assert_eq!(r[0].0.0, [w as f32, h as f32]);
        let xyz = batch::<ViewCoordinates>(chunks, viz::CAMERA, Pinhole::descriptor_camera_xyz());
        assert_eq!(xyz[0], ViewCoordinates::RDF);

        // RGB: the frame's bytes.
        assert!(archetypes(chunks, viz::RGB).contains(&"rerun.archetypes.Image".into()));
        let fmt = batch::<ImageFormat>(chunks, viz::RGB, Image::descriptor_format());
        assert_eq!((fmt[0].0.width, fmt[0].0.height), (w, h));
        let buf = batch::<ImageBuffer>(chunks, viz::RGB, Image::descriptor_buffer());
        assert_eq!(&buf[0].0.0[..], frame.rgb.data.as_slice());

        // Depth: f32 metres, meter = 1, the frame's values.
        assert!(archetypes(chunks, viz::DEPTH).contains(&"rerun.archetypes.DepthImage".into()));
        let fmt = batch::<ImageFormat>(chunks, viz::DEPTH, DepthImage::descriptor_format());
        assert_eq!((fmt[0].0.width, fmt[0].0.height), (w, h));
        assert_eq!(fmt[0].0.channel_datatype, Some(rerun::ChannelDatatype::F32));
        let meter = batch::<DepthMeter>(chunks, viz::DEPTH, DepthImage::descriptor_meter());
        assert_eq!(meter[0].0.0, 1.0);
        let buf = batch::<ImageBuffer>(chunks, viz::DEPTH, DepthImage::descriptor_buffer());
        let depth: Vec<f32> = buf[0].0.0[..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(depth, frame.depth.data);
    }

    /// Object `i`'s box and axes against the JSON pose; returns its label.
    fn check_box(chunks: &[Chunk], i: usize, pose: &Value) -> String {
        let r: Vec<Vec<f64>> = serde_json::from_value(pose["rotation"].clone()).unwrap();
        let t = f64s(&pose["translation"]);
        let size = f64s(&pose["size"]);
        let e = viz::box_entity(i);
        assert!(archetypes(chunks, &e).contains(&"rerun.archetypes.Boxes3D".into()));
        let c = batch::<Translation3D>(chunks, &e, Boxes3D::descriptor_centers());
        let hs = batch::<HalfSize3D>(chunks, &e, Boxes3D::descriptor_half_sizes());
        let q = batch::<RotationQuat>(chunks, &e, Boxes3D::descriptor_quaternions());
        assert_eq!(
            (c.len(), hs.len(), q.len()),
            (1, 1, 1),
            "one box for object {i}"
        );
        for a in 0..3 {
            close(c[0].0.0[a] as f64, t[a], &format!("object {i} centre[{a}]"));
            close(
                hs[0].0.0[a] as f64,
                size[a] / 2.0,
                &format!("object {i} half size[{a}]"),
            );
        }
        // The quaternion (x, y, z, w) gives back the JSON rotation.
        let [x, y, z, w] = q[0].0.0.map(f64::from);
        let rq = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        for a in 0..3 {
            for b in 0..3 {
                close(rq[a][b], r[a][b], &format!("object {i} R[{a}][{b}]"));
            }
        }
        // Axes: red x, green y, blue z from the centre, half the longest side long.
        let e = viz::axes_entity(i);
        assert!(archetypes(chunks, &e).contains(&"rerun.archetypes.Arrows3D".into()));
        let o = batch::<Position3D>(chunks, &e, Arrows3D::descriptor_origins());
        let v = batch::<Vector3D>(chunks, &e, Arrows3D::descriptor_vectors());
        assert_eq!((o.len(), v.len()), (3, 3));
        let len = 0.5 * size.iter().cloned().fold(1e-3, f64::max);
        for (k, (o, v)) in o.iter().zip(&v).enumerate() {
            for a in 0..3 {
                close(o.0.0[a] as f64, t[a], "axis origin");
                close(
                    v.0.0[a] as f64,
                    r[a][k] * len,
                    &format!("object {i} axis {k}[{a}]"),
                );
            }
        }
        let colors = batch::<rerun::Color>(chunks, &e, Arrows3D::descriptor_colors());
        let rgb: Vec<[u8; 4]> = colors.iter().map(|c| c.to_array()).collect();
        assert_eq!(rgb, [[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255]]);
        let l = batch::<Text>(chunks, &viz::box_entity(i), Boxes3D::descriptor_labels());
        l[0].as_str().to_string()
    }

    fn points(chunks: &[Chunk], i: usize) -> Vec<[f32; 3]> {
        let e = viz::points_entity(i);
        assert!(archetypes(chunks, &e).contains(&"rerun.archetypes.Points3D".into()));
        batch::<Position3D>(chunks, &e, Points3D::descriptor_positions())
            .iter()
            .map(|p| p.0.0)
            .collect()
    }

    #[test]
    fn estimate_rrd_from_files_carries_camera_images_points_and_boxes() {
        let dir = tempfile::tempdir().unwrap();
        let w = weights(dir.path());
        let out = dir.path().join("pose.json");
        let rrd = dir.path().join("out.rrd");
        let args = files_args(&w, &out, &rrd);
        let o = estimate_owned(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let chunks = read_rrd(&rrd);
        let frame = Frame::load(
            sample("rgb.png"),
            sample("depth.png"),
            1.0,
            sample("scene_camera.json"),
            Some(0),
        )
        .unwrap();
        check_camera(&chunks, &frame);
        let objs = v["objects"].as_array().unwrap();
        assert_eq!(objs.len(), 2);
        for (i, o) in objs.iter().enumerate() {
            assert_eq!(o["ok"], true);
            assert_eq!(
                check_box(&chunks, i, &o["camera_from_object"]),
                format!("object {i}")
            );
            // Every valid masked point the estimator sampled from, in the camera frame.
            let p = points(&chunks, i);
            let n = o["estimate"]["valid_points"].as_u64().unwrap() as usize;
            assert!(n > 0);
            assert_eq!(p.len(), n);
            let mask = io::load_mask(sample(&format!("mask_{i}.png"))).unwrap();
            let k = frame.intrinsics;
            let first = (0..mask.data.len())
                .find(|&j| mask.data[j] && frame.depth.data[j] > 0.0)
                .unwrap();
            let (u, vv) = (first % frame.width(), first / frame.width());
            assert_eq!(
                p[0],
                k.back_project(u as f64, vv as f64, frame.depth.data[first])
            );
        }
        // No third object.
        assert!(archetypes(&chunks, &viz::box_entity(2)).is_empty());
        assert!(std::fs::metadata(&rrd).unwrap().len() > 0);
    }

    #[test]
    fn estimate_rrd_of_a_bop_frame_has_one_labelled_box_per_object() {
        let dir = tempfile::tempdir().unwrap();
        let w = weights(dir.path());
        let out = dir.path().join("pose.json");
        let rrd = dir.path().join("frame.rrd");
        let o = estimate(&[
            "--frame",
            &s(&sample("000000")),
            "--image-id",
            "0",
            "--weights",
            &s(&w),
            "--preset",
            "fast",
            "--out",
            &s(&out),
            "--rrd",
            &s(&rrd),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let chunks = read_rrd(&rrd);
        let objs = v["objects"].as_array().unwrap();
        assert_eq!(objs.len(), 4);
        for (i, o) in objs.iter().enumerate() {
            let label = check_box(&chunks, i, &o["camera_from_object"]);
            let class = o["truth"]["class_name"].as_str().unwrap();
            assert_eq!(label, format!("object {i} ({class})"));
            assert_eq!(
                points(&chunks, i).len() as u64,
                o["estimate"]["valid_points"].as_u64().unwrap()
            );
        }
        assert!(archetypes(&chunks, &viz::box_entity(4)).is_empty());
        let frame = Frame::new(
            io::load_rgb(v["inputs"]["rgb"].as_str().unwrap()).unwrap(),
            io::load_depth(
                v["inputs"]["depth"].as_str().unwrap(),
                v["inputs"]["depth_scale"].as_f64().unwrap(),
            )
            .unwrap(),
            serde_json::from_value(v["inputs"]["intrinsics"].clone()).unwrap(),
        )
        .unwrap();
        check_camera(&chunks, &frame);
    }

    /// A 4×3 frame, one object whose estimate failed (points, no box), one with a pose.
    fn tiny() -> (Frame, Mask) {
        let rgb = io::RgbImage::from_raw(4, 3, (0..36).map(|i| (i * 7) as u8).collect()).unwrap();
        let mut z = vec![1.5f32; 12];
        z[0] = 0.0; // invalid
        z[5] = 20.0; // beyond max_depth
        let depth = io::DepthMap::from_raw(4, 3, z).unwrap();
        let k = Intrinsics::new(100.0, 110.0, 1.5, 1.0).unwrap();
        let frame = Frame::new(rgb, depth, k).unwrap();
        let mask = Mask::from_raw(4, 3, vec![true; 12]).unwrap();
        (frame, mask)
    }

    #[test]
    fn write_rrd_logs_points_of_failed_objects_and_exact_back_projection() {
        let (frame, mask) = tiny();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tiny.rrd");
        let pose = unipose9d::geometry::Pose9D::new(
            glam::DMat3::from_rotation_z(0.3),
            glam::DVec3::new(0.1, -0.2, 1.5),
            glam::DVec3::new(0.2, 0.1, 0.05),
        );
        let objects = [
            VizObject {
                mask: &mask,
                camera_from_object: None,
                class: None,
            },
            VizObject {
                mask: &mask,
                camera_from_object: Some(pose),
                class: Some("mug".into()),
            },
        ];
        viz::write_rrd(&path, &frame, &objects, &RrdOptions::default()).unwrap();
        let chunks = read_rrd(&path);
        check_camera(&chunks, &frame);
        let want: Vec<[f32; 3]> = (0..12)
            .filter(|&j| j != 0 && j != 5)
            .map(|j| {
                frame
                    .intrinsics
                    .back_project((j % 4) as f64, (j / 4) as f64, 1.5)
            })
            .collect();
        assert_eq!(points(&chunks, 0), want);
        assert_eq!(points(&chunks, 1), want);
        assert!(archetypes(&chunks, &viz::box_entity(0)).is_empty());
        let j = serde_json::to_value(pose).unwrap();
        assert_eq!(check_box(&chunks, 1, &j), "object 1 (mug)");
    }

    #[test]
    fn write_rrd_errors_name_the_file() {
        let (frame, mask) = tiny();
        let objects = [VizObject {
            mask: &mask,
            camera_from_object: None,
            class: None,
        }];
        let bad = Path::new("/nonexistent/dir/out.rrd");
        let e = viz::write_rrd(bad, &frame, &objects, &RrdOptions::default()).unwrap_err();
        assert!(matches!(e, unipose9d::Error::Io { .. }), "{e:?}");
        assert!(e.to_string().contains("/nonexistent/dir/out.rrd"), "{e}");
        // A mask of another size is refused before the file is created.
        let small = Mask::from_raw(2, 2, vec![true; 4]).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.rrd");
        let objects = [VizObject {
            mask: &small,
            camera_from_object: None,
            class: None,
        }];
        let e = viz::write_rrd(&path, &frame, &objects, &RrdOptions::default()).unwrap_err();
        assert!(matches!(e, unipose9d::Error::ShapeMismatch { .. }), "{e:?}");
        assert!(!path.exists());
    }

    #[test]
    fn estimate_rrd_is_written_when_an_object_fails() {
        let dir = tempfile::tempdir().unwrap();
        let w = weights(dir.path());
        let out = dir.path().join("pose.json");
        let rrd = dir.path().join("out.rrd");
        let empty = dir.path().join("empty.png");
        image::GrayImage::new(320, 240).save(&empty).unwrap();
        let mut args = files_args(&w, &out, &rrd);
        let i = args.iter().position(|a| a.ends_with("mask_1.png")).unwrap();
        args[i] = s(&empty);
        let o = estimate_owned(&args);
        assert!(!o.status.success());
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(v["objects"][1]["ok"], false);
        let chunks = read_rrd(&rrd);
        check_box(&chunks, 0, &v["objects"][0]["camera_from_object"]);
        // The failed object: its (empty) point set, no box, no axes.
        assert!(points(&chunks, 1).is_empty());
        assert!(archetypes(&chunks, &viz::box_entity(1)).is_empty());
        assert!(archetypes(&chunks, &viz::axes_entity(1)).is_empty());
    }

    #[test]
    fn estimate_rrd_into_a_missing_folder_fails_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let w = weights(dir.path());
        let out = dir.path().join("pose.json");
        let rrd = dir.path().join("missing/out.rrd");
        let args = files_args(&w, &out, &rrd);
        let o = estimate_owned(&args);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&s(&rrd)), "{err}");
    }
}
