//! Minimal BOP ground-truth reader for the evaluator (BOP toolkit conventions).
//!
//! Reads `DIR/<scene>/scene_gt.json` (`cam_R_m2c` row-major, `cam_t_m2c` mm, `obj_id`),
//! `DIR/<scene>/scene_gt_info.json` (optional, `visib_fract`) and `models_info.json` (mm: `min_*`,
//! `size_*`, symmetries; optional non-standard `category`). The ground-truth box is the model's
//! axis-aligned tight box: centre `R·(min + size/2)/1000 + t/1000`, extents `size/1000` (SPEC §1
//! boxes are centred on the tight box). Class names come from a `{obj_id: name}` JSON file, else
//! the `category` of `models_info.json`, else `obj_<id>`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use serde_json::Value;

use super::record::{GtRecord, SCHEMA_VERSION, canonical_scene_id};
use super::rotation::{Symmetry, mat3_to_rows};
use crate::{Error, Result};

/// One `models_info.json` entry, in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// Tight-box centre in the model frame (m).
    pub center: DVec3,
    /// Tight-box extents (m).
    pub size: DVec3,
    pub symmetry: Symmetry,
    pub category: Option<String>,
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::bad_file(path, format!("bad JSON: {e}")))
}

fn num(v: &Value, key: &str, path: &Path, ctx: &str) -> Result<f64> {
    v.get(key)
        .and_then(Value::as_f64)
        .ok_or_else(|| Error::bad_file(path, format!("{ctx}: missing or non-numeric {key:?}")))
}

fn nums(v: &Value, key: &str, n: usize, path: &Path, ctx: &str) -> Result<Vec<f64>> {
    let a: Vec<f64> = v
        .get(key)
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    if a.len() != n {
        return Err(Error::bad_file(
            path,
            format!("{ctx}: {key:?} must be a list of {n} numbers"),
        ));
    }
    Ok(a)
}

/// Parses `models_info.json`.
pub fn load_models_info(path: &Path) -> Result<BTreeMap<u64, ModelInfo>> {
    let v = read_json(path)?;
    let obj = v
        .as_object()
        .ok_or_else(|| Error::bad_file(path, "models_info.json must be an object"))?;
    let mut out = BTreeMap::new();
    for (k, e) in obj {
        let id: u64 = k
            .parse()
            .map_err(|_| Error::bad_file(path, format!("object id {k:?} is not an integer")))?;
        let ctx = format!("object {id}");
        let size = DVec3::new(
            num(e, "size_x", path, &ctx)?,
            num(e, "size_y", path, &ctx)?,
            num(e, "size_z", path, &ctx)?,
        ) / 1000.0;
        let min = match (e.get("min_x"), e.get("min_y"), e.get("min_z")) {
            (Some(_), Some(_), Some(_)) => {
                DVec3::new(
                    num(e, "min_x", path, &ctx)?,
                    num(e, "min_y", path, &ctx)?,
                    num(e, "min_z", path, &ctx)?,
                ) / 1000.0
            }
            _ => -size * 0.5,
        };
        let symmetry = Symmetry::from_bop_info(e, &format!("{}: {ctx}", path.display()))?;
        out.insert(
            id,
            ModelInfo {
                center: min + size * 0.5,
                size,
                symmetry,
                category: e.get("category").and_then(Value::as_str).map(String::from),
            },
        );
    }
    Ok(out)
}

/// Finds `models_info.json` for a BOP split folder: `DIR/`, `DIR/models/`, `DIR/../models/`,
/// `DIR/../models_eval/`.
pub fn find_models_info(dir: &Path) -> Option<PathBuf> {
    let cands = [
        dir.join("models_info.json"),
        dir.join("models").join("models_info.json"),
        dir.join("..").join("models").join("models_info.json"),
        dir.join("..").join("models_eval").join("models_info.json"),
    ];
    cands.into_iter().find(|p| p.is_file())
}

/// Reads a `{obj_id: class name}` JSON file.
pub fn load_class_map(path: &Path) -> Result<BTreeMap<u64, String>> {
    let v = read_json(path)?;
    let obj = v
        .as_object()
        .ok_or_else(|| Error::bad_file(path, "class map must be an object {obj_id: name}"))?;
    let mut out = BTreeMap::new();
    for (k, name) in obj {
        let id: u64 = k
            .parse()
            .map_err(|_| Error::bad_file(path, format!("object id {k:?} is not an integer")))?;
        let name = name
            .as_str()
            .ok_or_else(|| Error::bad_file(path, format!("class of {k} is not a string")))?;
        out.insert(id, name.to_string());
    }
    Ok(out)
}

/// Reads every scene of a BOP split folder into ground-truth records.
pub fn load_bop_gt(
    dir: &Path,
    dataset: &str,
    models_info: &BTreeMap<u64, ModelInfo>,
    classes: Option<&BTreeMap<u64, String>>,
) -> Result<Vec<GtRecord>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut scenes: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("scene_gt.json").is_file())
        .collect();
    scenes.sort();
    if scenes.is_empty() {
        return Err(Error::bad_file(
            dir,
            "no scene folder with a scene_gt.json (is this a BOP split folder?)",
        ));
    }
    let mut out = Vec::new();
    for sdir in scenes {
        let name = sdir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let scene_id = canonical_scene_id(&name);
        let gt_path = sdir.join("scene_gt.json");
        let gt = read_json(&gt_path)?;
        let info_path = sdir.join("scene_gt_info.json");
        let info = if info_path.is_file() {
            Some(read_json(&info_path)?)
        } else {
            None
        };
        let frames = gt
            .as_object()
            .ok_or_else(|| Error::bad_file(&gt_path, "scene_gt.json must be an object"))?;
        let mut ims: Vec<(u64, &Value)> = Vec::new();
        for (k, v) in frames {
            let im: u64 = k.parse().map_err(|_| {
                Error::bad_file(&gt_path, format!("image id {k:?} is not an integer"))
            })?;
            ims.push((im, v));
        }
        ims.sort_by_key(|x| x.0);
        for (im, list) in ims {
            let list = list.as_array().ok_or_else(|| {
                Error::bad_file(&gt_path, format!("image {im}: entry is not a list"))
            })?;
            for (gi, e) in list.iter().enumerate() {
                let ctx = format!("image {im}, object {gi}");
                let r = nums(e, "cam_R_m2c", 9, &gt_path, &ctx)?;
                let t = nums(e, "cam_t_m2c", 3, &gt_path, &ctx)?;
                let obj_id = num(e, "obj_id", &gt_path, &ctx)? as u64;
                let m = models_info.get(&obj_id).ok_or_else(|| {
                    Error::bad_file(
                        &gt_path,
                        format!("{ctx}: obj_id {obj_id} not in models_info.json"),
                    )
                })?;
                let rot =
                    DMat3::from_cols_array(&[r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]]);
                let t = DVec3::new(t[0], t[1], t[2]) / 1000.0;
                let center = rot * m.center + t;
                let visib_fract = info
                    .as_ref()
                    .and_then(|i| i.get(im.to_string()))
                    .and_then(|l| l.get(gi))
                    .and_then(|x| x.get("visib_fract"))
                    .and_then(Value::as_f64);
                let class_name = classes
                    .and_then(|c| c.get(&obj_id).cloned())
                    .or_else(|| m.category.clone())
                    .or_else(|| Some(format!("obj_{obj_id}")));
                out.push(GtRecord {
                    schema_version: SCHEMA_VERSION,
                    dataset: dataset.to_string(),
                    scene_id: scene_id.clone(),
                    im_id: im,
                    inst_id: gi as u64,
                    obj_id: Some(obj_id),
                    class_name,
                    rotation: mat3_to_rows(&rot),
                    translation: center.to_array(),
                    size: m.size.to_array(),
                    symmetry: m.symmetry.clone(),
                    handle_visible: None,
                    visib_fract,
                });
            }
        }
    }
    Ok(out)
}
