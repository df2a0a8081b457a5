//! Synthetic generator: ground-truth consistency, symmetry declarations, determinism, BOP schema
//! and the `unipose9d synth` command.
#![cfg(feature = "tools")]

use std::collections::BTreeMap;
use std::path::Path;

use glam::{DMat3, DVec3};
use serde_json::Value;
use unipose9d::rng::seeded;
use unipose9d::tools::synth::render::intersect_shape;
use unipose9d::tools::synth::{Category, RngExt, Shape, SynthConfig, generate, generate_scene};

fn small(noise: bool) -> SynthConfig {
    let mut cfg = if noise {
        SynthConfig::default()
    } else {
        SynthConfig::clean()
    };
    cfg.width = 200;
    cfg.height = 150;
    cfg.objects_min = 3;
    cfg.objects_max = 5;
    cfg
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Back-projecting a mask pixel's exact depth through K and the inverse GT pose, divided by γ,
/// gives the rendered NOCS value; NOCS stays in the unit cube; the projected tight box contains
/// the silhouette.
#[test]
fn ground_truth_is_consistent_in_memory() {
    let cfg = small(false);
    let mut checked = 0usize;
    for idx in 0..4 {
        let scene = generate_scene(&cfg, 11, idx);
        for view in &scene.views {
            let k = view.intrinsics;
            let r = &view.render;
            assert_eq!(
                view.depth, r.depth,
                "clean preset must keep the exact depth"
            );
            for (gi, obj) in view.objects.iter().enumerate() {
                let gamma = obj.shape.gamma;
                let half = obj.shape.size_m() * 0.5;
                // Projected tight box.
                let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
                for c in 0..8 {
                    let s = DVec3::new(
                        if c & 1 == 0 { -1.0 } else { 1.0 },
                        if c & 2 == 0 { -1.0 } else { 1.0 },
                        if c & 4 == 0 { -1.0 } else { 1.0 },
                    );
                    let p = obj.rotation * (s * half) + obj.translation;
                    assert!(p.z > 0.0);
                    let (u, v) = k.project(p);
                    u0 = u0.min(u);
                    u1 = u1.max(u);
                    v0 = v0.min(v);
                    v1 = v1.max(v);
                }
                let sil = &r.full[gi];
                let [bx, by, bw, bh] = sil.bbox();
                if bw > 0 {
                    assert!(bx as f64 >= u0 - 0.5 && (bx + bw - 1) as f64 <= u1 + 0.5);
                    assert!(by as f64 >= v0 - 0.5 && (by + bh - 1) as f64 <= v1 + 0.5);
                }
                for (i, &inst) in r.instance.iter().enumerate() {
                    if inst as usize != gi + 1 {
                        continue;
                    }
                    let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
                    assert!(
                        sil.get(u as i64, v as i64),
                        "visible pixel outside the full mask"
                    );
                    let z = r.depth[i] as f64;
                    let p_cam = DVec3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
                    let x = obj.rotation.transpose() * (p_cam - obj.translation) / gamma;
                    let n = r.nocs[i];
                    let err = (x - DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64))
                        .abs()
                        .max_element();
                    // f32 storage of depth (relative 6e-8) and NOCS.
                    assert!(
                        err < 1e-5 * (1.0 + z / gamma),
                        "NOCS mismatch {err} (scene {idx}, obj {gi})"
                    );
                    assert!(
                        x.abs().max_element() <= 0.5 + 1e-5,
                        "NOCS outside the unit cube: {x}"
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 5000, "too few object pixels checked: {checked}");
}

/// The same check through the written files (16-bit depth with depth_scale, 16-bit NOCS PNG).
#[test]
fn ground_truth_is_consistent_in_files() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small(false);
    generate(dir.path(), 2, 5, &cfg).unwrap();
    for scene in 0..2 {
        let sd = dir.path().join(format!("{scene:06}"));
        let cam = read_json(&sd.join("scene_camera.json"));
        let gt = read_json(&sd.join("scene_gt.json"));
        let gt9 = read_json(&sd.join("scene_gt_9d.json"));
        let kk: Vec<f64> = serde_json::from_value(cam["0"]["cam_K"].clone()).unwrap();
        let depth_scale = cam["0"]["depth_scale"].as_f64().unwrap();
        let depth = image::open(sd.join("depth/000000.png"))
            .unwrap()
            .into_luma16();
        let nocs = image::open(sd.join("nocs/000000.png"))
            .unwrap()
            .into_rgb16();
        let mut checked = 0;
        for (gi, g) in gt["0"].as_array().unwrap().iter().enumerate() {
            let rm: Vec<f64> = serde_json::from_value(g["cam_R_m2c"].clone()).unwrap();
            let tm: Vec<f64> = serde_json::from_value(g["cam_t_m2c"].clone()).unwrap();
            let rot = DMat3::from_cols_array(&[
                rm[0], rm[3], rm[6], rm[1], rm[4], rm[7], rm[2], rm[5], rm[8],
            ]);
            let t = DVec3::new(tm[0], tm[1], tm[2]) / 1000.0; // BOP millimetres → metres
            let size: Vec<f64> = serde_json::from_value(gt9["0"][gi]["size_m"].clone()).unwrap();
            let gamma = size.iter().cloned().fold(0.0, f64::max);
            assert_eq!(gt9["0"][gi]["gamma_m"].as_f64().unwrap(), gamma);
            let mask = image::open(sd.join(format!("mask_visib/000000_{gi:06}.png")))
                .unwrap()
                .into_luma8();
            for (u, v, m) in mask.enumerate_pixels() {
                if m.0[0] == 0 {
                    continue;
                }
                let d = depth.get_pixel(u, v).0[0];
                assert!(d > 0, "clean depth missing on the mask");
                let z = d as f64 * depth_scale / 1000.0;
                let p = DVec3::new(
                    (u as f64 - kk[2]) * z / kk[0],
                    (v as f64 - kk[5]) * z / kk[4],
                    z,
                );
                let x = rot.transpose() * (p - t) / gamma;
                let n = nocs.get_pixel(u, v).0;
                let xn =
                    DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64) / 65535.0 - DVec3::splat(0.5);
                // Half a depth unit along the ray, plus NOCS quantisation.
                let ray = DVec3::new((u as f64 - kk[2]) / kk[0], (v as f64 - kk[5]) / kk[4], 1.0)
                    .length();
                let tol = 0.5 * depth_scale / 1000.0 * ray / gamma + 2e-5;
                assert!(
                    (x - xn).abs().max_element() <= tol,
                    "file NOCS mismatch at ({u},{v})"
                );
                checked += 1;
            }
        }
        assert!(checked > 500);
    }
}

/// Rotating by a declared symmetry maps the surface and its texture onto itself (checked with
/// rays: the ray mapped by the symmetry hits at the same parameter with the same colour); objects
/// declared asymmetric are not invariant under 90° or 180° rotations about y.
#[test]
fn symmetry_declarations_hold() {
    let mut rng = seeded(21);
    for cat in Category::ALL {
        for _ in 0..6 {
            let shape = Shape::random(cat, &mut rng);
            let sym = shape.symmetry.clone();
            let rays: Vec<(DVec3, DVec3)> = (0..600)
                .map(|_| {
                    let o = DVec3::new(rng.normal(), rng.normal(), rng.normal()).normalize() * 2.0;
                    let aim = (DVec3::new(rng.unit(), rng.unit(), rng.unit()) - DVec3::splat(0.5))
                        * shape.extent;
                    (o, aim - o)
                })
                .collect();
            let mismatch = |s: DMat3| -> usize {
                let mut bad = 0;
                for &(o, d) in &rays {
                    let a = intersect_shape(&shape, o, d, 1e-9, f64::INFINITY);
                    let b = intersect_shape(&shape, s * o, s * d, 1e-9, f64::INFINITY);
                    match (a, b) {
                        (None, None) => {}
                        (Some((ta, pa, _)), Some((tb, pb, _))) => {
                            let ca = shape.albedo(pa, o + d * ta);
                            let cb = shape.albedo(pb, s * o + s * d * tb);
                            if (ta - tb).abs() > 1e-9 || (ca - cb).abs().max_element() > 1e-9 {
                                bad += 1;
                            }
                        }
                        _ => bad += 1,
                    }
                }
                bad
            };
            assert!(sym.continuous.iter().all(|a| *a == [0.0, 1.0, 0.0]));
            let mut declared: Vec<DMat3> = sym.discrete_rotations()[1..].to_vec();
            if !sym.continuous.is_empty() {
                declared.extend(
                    (0..5).map(|_| DMat3::from_rotation_y(rng.uniform(0.0, std::f64::consts::TAU))),
                );
            }
            for s in declared {
                let bad = mismatch(s);
                assert!(
                    bad <= 2,
                    "{cat:?}: declared symmetry fails on {bad}/600 rays"
                );
            }
            if sym.is_none() {
                for a in [std::f64::consts::FRAC_PI_2, std::f64::consts::PI] {
                    let bad = mismatch(DMat3::from_rotation_y(a));
                    assert!(
                        bad > 30,
                        "{cat:?}: looks symmetric under R_y({a}) ({bad}/600 differ)"
                    );
                }
            }
            if cat == Category::Brick {
                let bad = mismatch(DMat3::from_rotation_y(std::f64::consts::FRAC_PI_2));
                assert!(bad > 30, "brick looks 4-fold symmetric");
            }
        }
    }
}

fn all_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// Same seed → byte-identical files, on 1 and on 2 worker threads; another seed differs.
#[test]
fn output_is_deterministic_across_thread_counts() {
    let cfg = small(true);
    let run = |threads: usize, seed: u64| {
        let dir = tempfile::tempdir().unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| generate(dir.path(), 3, seed, &cfg))
            .unwrap();
        all_files(dir.path())
    };
    let a = run(1, 9);
    let b = run(2, 9);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (k, v) in &a {
        assert!(v == &b[k], "{k} differs between 1 and 2 threads");
    }
    let c = run(2, 10);
    assert_ne!(a["000000/rgb/000000.png"], c["000000/rgb/000000.png"]);
}

/// Every BOP field is present with the right shape and units; masks agree with gt_info counts.
#[test]
fn bop_files_have_the_schema_fields() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = small(true);
    cfg.views_per_scene = 2;
    let summary = generate(dir.path(), 2, 3, &cfg).unwrap();
    assert_eq!(summary.images, 4);
    let models = read_json(&dir.path().join("models_info.json"));
    let models = models.as_object().unwrap();
    assert_eq!(models.len(), summary.objects);
    for (id, m) in models {
        id.parse::<u32>().unwrap();
        for key in [
            "diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z",
        ] {
            assert!(m[key].as_f64().is_some(), "models_info {id} lacks {key}");
        }
        let size_m: Vec<f64> = serde_json::from_value(m["size_m"].clone()).unwrap();
        assert!((m["size_x"].as_f64().unwrap() - 1000.0 * size_m[0]).abs() < 1e-9);
        assert!((m["min_y"].as_f64().unwrap() + 500.0 * size_m[1]).abs() < 1e-9);
        let cat = m["category"].as_str().unwrap();
        match cat {
            "can" | "bottle" | "bowl" | "cone" => {
                assert_eq!(
                    m["symmetries_continuous"][0]["axis"],
                    serde_json::json!([0.0, 1.0, 0.0])
                );
            }
            "brick" => {
                let d = m["symmetries_discrete"].as_array().unwrap();
                assert_eq!(d.len(), 3);
                assert!(d.iter().all(|x| x.as_array().unwrap().len() == 16));
            }
            _ => {
                assert!(
                    m.get("symmetries_continuous").is_none()
                        && m.get("symmetries_discrete").is_none()
                );
            }
        }
    }
    let info = read_json(&dir.path().join("synth_info.json"));
    assert_eq!(info["seed"], 3);
    assert!(info["config"]["width"].as_u64() == Some(200));
    for scene in 0..2 {
        let sd = dir.path().join(format!("{scene:06}"));
        let cam = read_json(&sd.join("scene_camera.json"));
        let gt = read_json(&sd.join("scene_gt.json"));
        let gi = read_json(&sd.join("scene_gt_info.json"));
        let gt9 = read_json(&sd.join("scene_gt_9d.json"));
        for im in ["0", "1"] {
            assert_eq!(cam[im]["cam_K"].as_array().unwrap().len(), 9);
            assert_eq!(cam[im]["cam_K"][8], 1.0);
            assert_eq!(cam[im]["depth_scale"], 1.0);
            assert_eq!(cam[im]["cam_R_w2c"].as_array().unwrap().len(), 9);
            let gts = gt[im].as_array().unwrap();
            assert!(!gts.is_empty());
            assert_eq!(gi[im].as_array().unwrap().len(), gts.len());
            assert_eq!(gt9[im].as_array().unwrap().len(), gts.len());
            for (k, g) in gts.iter().enumerate() {
                let r: Vec<f64> = serde_json::from_value(g["cam_R_m2c"].clone()).unwrap();
                let m =
                    DMat3::from_cols_array(&[r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]]);
                assert!(
                    (m * m.transpose() - DMat3::IDENTITY)
                        .abs()
                        .to_cols_array()
                        .iter()
                        .all(|x| *x < 1e-9)
                );
                assert!((m.determinant() - 1.0).abs() < 1e-9);
                let t: Vec<f64> = serde_json::from_value(g["cam_t_m2c"].clone()).unwrap();
                let tm: Vec<f64> =
                    serde_json::from_value(gt9[im][k]["cam_t_m2c_m"].clone()).unwrap();
                for c in 0..3 {
                    assert!((t[c] - 1000.0 * tm[c]).abs() < 1e-9, "cam_t_m2c must be mm");
                }
                assert_eq!(g["obj_id"], gt9[im][k]["obj_id"]);
                assert!(models.contains_key(&g["obj_id"].to_string()));
                let inf = &gi[im][k];
                for key in ["bbox_obj", "bbox_visib"] {
                    assert_eq!(inf[key].as_array().unwrap().len(), 4);
                }
                let n_vis = inf["px_count_visib"].as_u64().unwrap();
                let n_all = inf["px_count_all"].as_u64().unwrap();
                let n_valid = inf["px_count_valid"].as_u64().unwrap();
                assert!(n_valid <= n_vis && n_vis <= n_all);
                let vf = inf["visib_fract"].as_f64().unwrap();
                assert!((0.0..=1.0).contains(&vf));
                let im_id: usize = im.parse().unwrap();
                let mask = image::open(sd.join(format!("mask_visib/{im_id:06}_{k:06}.png")))
                    .unwrap()
                    .into_luma8();
                assert_eq!(mask.dimensions(), (200, 150));
                let count = mask.pixels().filter(|p| p.0[0] == 255).count() as u64;
                assert_eq!(count, n_vis);
                let full = image::open(sd.join(format!("mask/{im_id:06}_{k:06}.png")))
                    .unwrap()
                    .into_luma8();
                let fc = full.pixels().filter(|p| p.0[0] == 255).count() as u64;
                assert!(fc >= n_vis && fc <= n_all);
                for key in ["category", "symmetry"] {
                    assert!(gt9[im][k][key].is_string());
                }
            }
            let im_id: usize = im.parse().unwrap();
            let rgb = image::open(sd.join(format!("rgb/{im_id:06}.png"))).unwrap();
            assert!(matches!(rgb, image::DynamicImage::ImageRgb8(_)));
            let d = image::open(sd.join(format!("depth/{im_id:06}.png"))).unwrap();
            assert!(matches!(d, image::DynamicImage::ImageLuma16(_)));
            let n = image::open(sd.join(format!("nocs/{im_id:06}.png"))).unwrap();
            assert!(matches!(n, image::DynamicImage::ImageRgb16(_)));
        }
    }
}

/// The sensor model: noise grows with depth, and there are holes and edge dropouts.
#[test]
fn sensor_noise_behaves_like_a_depth_camera() {
    let cfg = small(true);
    let (mut dropped, mut valid) = (0usize, 0usize);
    let mut resid = Vec::new();
    for idx in 0..3 {
        let scene = generate_scene(&cfg, 4, idx);
        let v = &scene.views[0];
        for (i, (&z, &z0)) in v.depth.iter().zip(&v.render.depth).enumerate() {
            if z0 <= 0.0 || v.render.instance[i] == 0 {
                continue;
            }
            if z == 0.0 {
                dropped += 1;
            } else {
                valid += 1;
                let sigma =
                    cfg.noise.depth_sigma0_m + cfg.noise.depth_sigma_z2 * (z0 as f64).powi(2);
                resid.push(((z - z0) as f64 / sigma).abs());
            }
        }
    }
    assert!(
        dropped > 0 && valid > 4 * dropped,
        "dropped {dropped}, valid {valid}"
    );
    resid.sort_by(f64::total_cmp);
    let median = resid[resid.len() / 2];
    // |N(0,1)| has median 0.674; flying pixels only add a few outliers.
    assert!(
        (0.55..0.8).contains(&median),
        "normalised median residual {median}"
    );
}

#[test]
fn synth_cli_writes_two_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let res = std::process::Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .args(["synth", "--out"])
        .arg(&out)
        .args([
            "--scenes", "2", "--seed", "3", "--preset", "small", "--width", "160", "--height",
            "120",
        ])
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        stdout.contains("wrote 2 scenes") && stdout.contains("scenes/s"),
        "{stdout}"
    );
    for f in [
        "models_info.json",
        "synth_info.json",
        "000000/scene_gt.json",
        "000001/rgb/000000.png",
        "000001/depth/000000.png",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    // JPEG colour and previews.
    let out2 = dir.path().join("ds2");
    let res = std::process::Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .args([
            "synth",
            "--scenes",
            "1",
            "--preset",
            "small",
            "--rgb-jpg",
            "--preview",
            "--nocs-npy",
            "--out",
        ])
        .arg(&out2)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let jpg = image::open(out2.join("000000/rgb/000000.jpg")).unwrap();
    assert_eq!((jpg.width(), jpg.height()), (320, 240));
    let prev = image::open(out2.join("000000/preview/000000.png")).unwrap();
    assert_eq!((prev.width(), prev.height()), (640, 480));
    let npy = std::fs::read(out2.join("000000/nocs/000000.npy")).unwrap();
    assert_eq!(&npy[..6], b"\x93NUMPY");
    let header_len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    assert_eq!((10 + header_len) % 64, 0);
    assert!(String::from_utf8_lossy(&npy[10..10 + header_len]).contains("'shape': (240, 320, 3)"));
    assert_eq!(npy.len(), 10 + header_len + 240 * 320 * 3 * 4);
    // Bad input is a clear error, not a panic.
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_unipose9d"))
        .args(["synth", "--scenes", "1", "--preset", "nope", "--out"])
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown synth preset"));
}

/// The written files load through the engine's own loaders (`io::Frame::load`, `io::load_mask`) and
/// preprocessing (CONVENTIONS §2); the sampled camera-frame points map through the inverse GT pose into
/// the NOCS cube and onto the NOCS map.
#[test]
fn frames_load_through_io_and_preprocess() {
    use unipose9d::preprocess::{PreprocessConfig, preprocess};
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = SynthConfig::clean();
    cfg.width = 320;
    cfg.height = 240;
    generate(dir.path(), 1, 8, &cfg).unwrap();
    let sd = dir.path().join("000000");
    let frame = unipose9d::io::Frame::load(
        sd.join("rgb/000000.png"),
        sd.join("depth/000000.png"),
        0.1,
        sd.join("scene_camera.json"),
        Some(0),
    )
    .unwrap();
    let gt = read_json(&sd.join("scene_gt_9d.json"));
    let nocs = image::open(sd.join("nocs/000000.png"))
        .unwrap()
        .into_rgb16();
    let info = read_json(&sd.join("scene_gt_info.json"));
    let mut rng = seeded(1);
    let mut done = 0;
    for (k, g) in gt["0"].as_array().unwrap().iter().enumerate() {
        if info["0"][k]["px_count_valid"].as_u64().unwrap() < 64 {
            continue;
        }
        let mask =
            unipose9d::io::load_mask(sd.join(format!("mask_visib/000000_{k:06}.png"))).unwrap();
        let pre = preprocess(&frame, &mask, &PreprocessConfig::default(), &mut rng).unwrap();
        let r: Vec<f64> = serde_json::from_value(g["cam_R_m2c"].clone()).unwrap();
        let rot = DMat3::from_cols_array(&[r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]]);
        let t: Vec<f64> = serde_json::from_value(g["cam_t_m2c_m"].clone()).unwrap();
        let gamma = g["gamma_m"].as_f64().unwrap();
        for (p, uv) in pre.points.iter().zip(&pre.uv) {
            let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let x = rot.transpose() * (p - DVec3::new(t[0], t[1], t[2])) / gamma;
            let n = nocs.get_pixel(uv[0] as u32, uv[1] as u32).0;
            let xn =
                DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64) / 65535.0 - DVec3::splat(0.5);
            // 0.05 mm depth quantisation + f32 points, relative to γ ≥ 3 cm.
            assert!(
                (x - xn).abs().max_element() < 5e-3,
                "object {k}: {x} vs {xn}"
            );
        }
        done += 1;
    }
    assert!(done >= 1);
}
