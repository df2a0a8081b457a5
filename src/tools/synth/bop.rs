//! BOP-layout writer for the synthetic generator (BOP toolkit conventions, docs/SYNTH.md).
//!
//! Per scene `DIR/{scene_id:06}/`: `scene_camera.json` (`cam_K` row-major, `depth_scale`, plus
//! `cam_R_w2c`/`cam_t_w2c`), `scene_gt.json` (`cam_R_m2c` row-major, `cam_t_m2c` in **millimetres**,
//! `obj_id`), `scene_gt_info.json` (`bbox_obj`, `bbox_visib` as `[x, y, w, h]`, `px_count_all`,
//! `px_count_valid`, `px_count_visib`, `visib_fract`), our `scene_gt_9d.json` (metric size, γ, category,
//! symmetry and the pose in **metres**), `rgb/`, `depth/` (16-bit, `depth_mm = value · depth_scale`,
//! 0 = no reading), `mask_visib/`, `mask/`, `nocs/`. At the root: `models_info.json` (mm, BOP
//! symmetries) and `synth_info.json` (config, seed, counts).
//!
//! Units: the engine works in metres; BOP stores translations, sizes and diameters in millimetres,
//! so every `cam_t_*` and `models_info` length here is `1000 ×` the metric value.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use serde_json::{Value, json};

use super::render::RenderBuffers;
use super::scene::SceneData;
use super::shapes::{Category, Shape};
use super::{DatasetSummary, NocsFormat, RgbFormat, SynthConfig};
use crate::geometry::Symmetry;
use crate::{Error, Result};

/// One object of the dataset, for `models_info.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelEntry {
    pub obj_id: u32,
    pub category: Category,
    /// Tight-box extents (m).
    pub size_m: DVec3,
    pub diameter_m: f64,
    pub symmetry: Symmetry,
}

/// Row-major 3×3 as a flat list.
pub fn row_major(m: &DMat3) -> [f64; 9] {
    let r = m.transpose().to_cols_array(); // columns of Mᵀ are rows of M
    [r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]]
}

/// BOP `symmetries_discrete` (4×4 row-major, zero offset) / `symmetries_continuous` (axis, zero
/// offset) fields for a symmetry.
pub fn symmetry_json(sym: &Symmetry) -> serde_json::Map<String, Value> {
    let mut m = serde_json::Map::new();
    if !sym.discrete.is_empty() {
        let list: Vec<Value> = sym
            .discrete
            .iter()
            .map(|[a, b, c]| {
                json!([
                    a[0], a[1], a[2], 0.0, b[0], b[1], b[2], 0.0, c[0], c[1], c[2], 0.0, 0.0, 0.0,
                    0.0, 1.0
                ])
            })
            .collect();
        m.insert("symmetries_discrete".into(), Value::Array(list));
    }
    if !sym.continuous.is_empty() {
        let list: Vec<Value> = sym
            .continuous
            .iter()
            .map(|a| json!({"axis": a, "offset": [0.0, 0.0, 0.0]}))
            .collect();
        m.insert("symmetries_continuous".into(), Value::Array(list));
    }
    m
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let mut s =
        serde_json::to_string_pretty(v).map_err(|e| Error::bad_file(path, e.to_string()))?;
    s.push('\n');
    write_file(path, s.as_bytes())
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))
}

/// Writes a PNG (`L8`, `Rgb8`, `L16` or `Rgb16`; 16-bit samples passed as native `u16` in `bytes`
/// big-endian-encoded by this function).
fn write_png(path: &Path, w: u32, h: u32, color: ExtendedColorType, bytes: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut buf = BufWriter::new(file);
    PngEncoder::new_with_quality(&mut buf, CompressionType::Default, FilterType::Adaptive)
        .write_image(bytes, w, h, color)
        .map_err(|e| Error::bad_file(path, format!("cannot encode PNG: {e}")))?;
    buf.flush().map_err(|e| Error::io(path, e))
}

fn write_jpg(path: &Path, w: u32, h: u32, rgb: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut buf = BufWriter::new(file);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 95)
        .write_image(rgb, w, h, ExtendedColorType::Rgb8)
        .map_err(|e| Error::bad_file(path, format!("cannot encode JPEG: {e}")))?;
    buf.flush().map_err(|e| Error::io(path, e))
}

/// A 2×2 mosaic: sensor colour | sensor depth (colour-mapped, black = no reading) over
/// NOCS as colour | instance ids.
pub fn preview(r: &RenderBuffers, rgb: &[[u8; 3]], depth: &[f32]) -> (u32, u32, Vec<u8>) {
    let (w, h) = (r.width as usize, r.height as usize);
    let (pw, ph) = (2 * w, 2 * h);
    let mut out = vec![0u8; pw * ph * 3];
    let valid: Vec<f32> = depth.iter().copied().filter(|&z| z > 0.0).collect();
    let zmin = valid.iter().copied().fold(f32::INFINITY, f32::min);
    let zmax = valid.iter().copied().fold(0.0, f32::max);
    let span = (zmax - zmin).max(1e-6);
    let palette = |i: u16| -> [u8; 3] {
        let x = (i as u32).wrapping_mul(2_654_435_761);
        [
            (x >> 24) as u8 | 0x40,
            (x >> 16) as u8 | 0x40,
            (x >> 8) as u8 | 0x40,
        ]
    };
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let put = |out: &mut Vec<u8>, ox: usize, oy: usize, c: [u8; 3]| {
                let j = ((oy + v) * pw + ox + u) * 3;
                out[j..j + 3].copy_from_slice(&c);
            };
            put(&mut out, 0, 0, rgb[i]);
            let z = depth[i];
            let dc = if z > 0.0 {
                let s = ((z - zmin) / span).clamp(0.0, 1.0);
                [
                    (255.0 * (1.0 - s)) as u8,
                    (255.0 * (1.0 - (2.0 * s - 1.0).abs())) as u8,
                    (255.0 * s) as u8,
                ]
            } else {
                [0, 0, 0]
            };
            put(&mut out, w, 0, dc);
            let id = r.instance[i];
            let nc = if id > 0 {
                let n = r.nocs[i];
                [0, 1, 2].map(|c| ((n[c] + 0.5).clamp(0.0, 1.0) * 255.0).round() as u8)
            } else {
                [0, 0, 0]
            };
            put(&mut out, 0, h, nc);
            put(
                &mut out,
                w,
                h,
                if id > 0 { palette(id) } else { [40, 40, 40] },
            );
        }
    }
    (pw as u32, ph as u32, out)
}

fn u16_bytes(v: &[u16]) -> Vec<u8> {
    // The image crate takes 16-bit samples in native endianness.
    v.iter().flat_map(|x| x.to_ne_bytes()).collect()
}

/// Depth PNG value for a depth in metres (0 = no reading; out-of-range readings become 0).
pub fn depth_to_png_value(z_m: f32, depth_scale: f64) -> u16 {
    if z_m.is_nan() || z_m <= 0.0 || !z_m.is_finite() {
        return 0;
    }
    let v = (z_m as f64 * 1000.0 / depth_scale).round();
    if v >= 65535.0 { 0 } else { v as u16 }
}

/// NOCS PNG value of a coordinate in [−0.5, 0.5].
pub fn nocs_to_png_value(x: f32) -> u16 {
    (((x as f64 + 0.5).clamp(0.0, 1.0)) * 65535.0).round() as u16
}

fn scene_dir(out: &Path, index: usize) -> PathBuf {
    out.join(format!("{index:06}"))
}

fn model_entry(id: u32, s: &Shape) -> ModelEntry {
    ModelEntry {
        obj_id: id,
        category: s.category,
        size_m: s.size_m(),
        diameter_m: s.diameter_m(),
        symmetry: s.symmetry.clone(),
    }
}

/// Writes one scene folder; returns its objects for `models_info.json`.
pub fn write_scene(out: &Path, cfg: &SynthConfig, scene: &SceneData) -> Result<Vec<ModelEntry>> {
    let dir = scene_dir(out, scene.index);
    let sub = ["rgb", "depth", "mask_visib", "nocs"];
    for s in sub {
        mkdir(&dir.join(s))?;
    }
    if cfg.write_full_masks {
        mkdir(&dir.join("mask"))?;
    }
    let mut cams = serde_json::Map::new();
    let mut gts = serde_json::Map::new();
    let mut infos = serde_json::Map::new();
    let mut gt9 = serde_json::Map::new();
    for (im, view) in scene.views.iter().enumerate() {
        let k = view.intrinsics;
        let (w, h) = (k.width, k.height);
        let (rw, tw) = view.camera_from_world;
        cams.insert(
            im.to_string(),
            json!({
                "cam_K": k.k_row_major(),
                "depth_scale": cfg.depth_scale,
                "cam_R_w2c": row_major(&rw),
                "cam_t_w2c": (tw * 1000.0).to_array(),
            }),
        );
        let r = &view.render;
        let mut gt_list = Vec::new();
        let mut info_list = Vec::new();
        let mut gt9_list = Vec::new();
        for (gi, obj) in view.objects.iter().enumerate() {
            let id = scene.obj_ids.get(gi).copied().unwrap_or(0);
            gt_list.push(json!({
                "cam_R_m2c": row_major(&obj.rotation),
                "cam_t_m2c": (obj.translation * 1000.0).to_array(),
                "obj_id": id,
            }));
            let inst = (gi + 1) as u16;
            let mut visib = vec![0u8; r.instance.len()];
            let (mut n_vis, mut n_valid) = (0usize, 0usize);
            let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
            for (i, &id) in r.instance.iter().enumerate() {
                if id == inst {
                    visib[i] = 255;
                    n_vis += 1;
                    if view.depth[i] > 0.0 {
                        n_valid += 1;
                    }
                    let (u, v) = ((i % w as usize) as i64, (i / w as usize) as i64);
                    x0 = x0.min(u);
                    x1 = x1.max(u);
                    y0 = y0.min(v);
                    y1 = y1.max(v);
                }
            }
            let bbox_visib = if n_vis > 0 {
                [x0, y0, x1 - x0 + 1, y1 - y0 + 1]
            } else {
                [-1, -1, 0, 0]
            };
            let sil = r.full.get(gi);
            let n_all = sil.map_or(0, |s| s.count());
            let bbox_obj = sil.map_or([-1, -1, 0, 0], |s| s.bbox());
            info_list.push(json!({
                "bbox_obj": bbox_obj,
                "bbox_visib": bbox_visib,
                "px_count_all": n_all,
                "px_count_valid": n_valid,
                "px_count_visib": n_vis,
                "visib_fract": if n_all > 0 { n_vis as f64 / n_all as f64 } else { 0.0 },
            }));
            let s = &obj.shape;
            gt9_list.push(json!({
                "obj_id": id,
                "category": s.category.name(),
                "size_m": s.size_m().to_array(),
                "gamma_m": s.gamma,
                "symmetry": s.symmetry.label(),
                "cam_R_m2c": row_major(&obj.rotation),
                "cam_t_m2c_m": obj.translation.to_array(),
            }));
            write_png(
                &dir.join(format!("mask_visib/{im:06}_{gi:06}.png")),
                w,
                h,
                ExtendedColorType::L8,
                &visib,
            )?;
            if cfg.write_full_masks {
                let mut full = vec![0u8; r.instance.len()];
                if let Some(sil) = sil {
                    for (i, px) in full.iter_mut().enumerate() {
                        let (u, v) = ((i % w as usize) as i64, (i / w as usize) as i64);
                        if sil.get(u, v) {
                            *px = 255;
                        }
                    }
                }
                write_png(
                    &dir.join(format!("mask/{im:06}_{gi:06}.png")),
                    w,
                    h,
                    ExtendedColorType::L8,
                    &full,
                )?;
            }
        }
        gts.insert(im.to_string(), Value::Array(gt_list));
        infos.insert(im.to_string(), Value::Array(info_list));
        gt9.insert(im.to_string(), Value::Array(gt9_list));

        let rgb: Vec<u8> = view.rgb.iter().flatten().copied().collect();
        match cfg.rgb_format {
            RgbFormat::Png => write_png(
                &dir.join(format!("rgb/{im:06}.png")),
                w,
                h,
                ExtendedColorType::Rgb8,
                &rgb,
            )?,
            RgbFormat::Jpg => write_jpg(&dir.join(format!("rgb/{im:06}.jpg")), w, h, &rgb)?,
        }
        if cfg.write_preview {
            mkdir(&dir.join("preview"))?;
            let (pw, ph, bytes) = preview(r, &view.rgb, &view.depth);
            write_png(
                &dir.join(format!("preview/{im:06}.png")),
                pw,
                ph,
                ExtendedColorType::Rgb8,
                &bytes,
            )?;
        }
        let depth: Vec<u16> = view
            .depth
            .iter()
            .map(|&z| depth_to_png_value(z, cfg.depth_scale))
            .collect();
        write_png(
            &dir.join(format!("depth/{im:06}.png")),
            w,
            h,
            ExtendedColorType::L16,
            &u16_bytes(&depth),
        )?;
        match cfg.nocs_format {
            NocsFormat::Png16 => {
                let mut v = Vec::with_capacity(r.nocs.len() * 3);
                for (n, &id) in r.nocs.iter().zip(&r.instance) {
                    if id == 0 {
                        v.extend_from_slice(&[0, 0, 0]);
                    } else {
                        v.extend(n.iter().map(|&x| nocs_to_png_value(x)));
                    }
                }
                write_png(
                    &dir.join(format!("nocs/{im:06}.png")),
                    w,
                    h,
                    ExtendedColorType::Rgb16,
                    &u16_bytes(&v),
                )?;
            }
            NocsFormat::Npy => {
                let mut v = Vec::with_capacity(r.nocs.len() * 3);
                for (n, &id) in r.nocs.iter().zip(&r.instance) {
                    if id == 0 {
                        v.extend_from_slice(&[f32::NAN; 3]);
                    } else {
                        v.extend_from_slice(n);
                    }
                }
                write_file(
                    &dir.join(format!("nocs/{im:06}.npy")),
                    &crate::io::npy::encode_f32(&[h as usize, w as usize, 3], &v),
                )?;
            }
        }
    }
    write_json(&dir.join("scene_camera.json"), &Value::Object(cams))?;
    write_json(&dir.join("scene_gt.json"), &Value::Object(gts))?;
    write_json(&dir.join("scene_gt_info.json"), &Value::Object(infos))?;
    write_json(&dir.join("scene_gt_9d.json"), &Value::Object(gt9))?;
    Ok(scene
        .shapes
        .iter()
        .zip(&scene.obj_ids)
        .map(|(s, &id)| model_entry(id, s))
        .collect())
}

/// Writes `models_info.json` (BOP fields in mm, plus `category` and `size_m`).
pub fn write_models_info(out: &Path, entries: &[ModelEntry]) -> Result<()> {
    let mut map: BTreeMap<u32, Value> = BTreeMap::new();
    for e in entries {
        let s = e.size_m * 1000.0;
        let mut m = serde_json::Map::new();
        m.insert("diameter".into(), json!(e.diameter_m * 1000.0));
        m.insert("min_x".into(), json!(-s.x * 0.5));
        m.insert("min_y".into(), json!(-s.y * 0.5));
        m.insert("min_z".into(), json!(-s.z * 0.5));
        m.insert("size_x".into(), json!(s.x));
        m.insert("size_y".into(), json!(s.y));
        m.insert("size_z".into(), json!(s.z));
        m.extend(symmetry_json(&e.symmetry));
        m.insert("category".into(), json!(e.category.name()));
        m.insert("size_m".into(), json!(e.size_m.to_array()));
        map.insert(e.obj_id, Value::Object(m));
    }
    let obj: serde_json::Map<String, Value> =
        map.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    write_json(&out.join("models_info.json"), &Value::Object(obj))
}

/// Writes `synth_info.json`: generator, seed, config and counts.
pub fn write_synth_info(
    out: &Path,
    cfg: &SynthConfig,
    seed: u64,
    summary: &DatasetSummary,
) -> Result<()> {
    let v = json!({
        "generator": "unipose9d synth",
        "version": env!("CARGO_PKG_VERSION"),
        "seed": seed,
        "units": {
            "scene_gt.cam_t_m2c": "mm",
            "scene_gt_9d.cam_t_m2c_m": "m",
            "scene_gt_9d.size_m": "m",
            "models_info": "mm",
            "depth": "mm = png value * depth_scale",
            "nocs_png": "x = value / 65535 - 0.5 (0 where no object)",
        },
        "categories": super::Category::ALL.iter().map(|c| json!({
            "name": c.name(),
            "symmetry": c.symmetry().label(),
        })).collect::<Vec<_>>(),
        "summary": summary,
        "config": cfg,
    });
    write_json(&out.join("synth_info.json"), &v)
}
