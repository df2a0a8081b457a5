//! Intrinsics JSON (CONVENTIONS §1): `{fx, fy, cx, cy}`, a 3×3 `K` / `cam_K` (row-major 9-list or nested
//! 3×3), a bare 3×3 array, or a BOP `scene_camera.json` (`{"<im_id>": {"cam_K": […],
//! "depth_scale": …}}`) with one entry selected by image id.

use super::{BUFFER, Intrinsics};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// One BOP `scene_camera.json` entry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraEntry {
    pub intrinsics: Intrinsics,
    /// Millimetres per depth unit (BOP `depth_scale`; 1.0 when absent).
    pub depth_scale: f64,
}

fn bad(source: &str, message: impl Into<String>) -> Error {
    Error::bad_file(source, message)
}

fn number(v: &Value, what: &str, source: &str) -> Result<f64> {
    v.as_f64()
        .ok_or_else(|| bad(source, format!("{what} must be a number, found {v}")))
}

/// Parses a 3×3 camera matrix given as 9 numbers (row-major) or 3 rows of 3.
fn matrix(v: &Value, what: &str, source: &str) -> Result<Intrinsics> {
    let arr = v
        .as_array()
        .ok_or_else(|| bad(source, format!("{what} must be an array")))?;
    let mut k = Vec::with_capacity(9);
    if arr.len() == 3 && arr.iter().all(Value::is_array) {
        for row in arr {
            let row = row.as_array().map(Vec::as_slice).unwrap_or_default();
            if row.len() != 3 {
                return Err(bad(source, format!("{what} rows must have 3 numbers")));
            }
            for x in row {
                k.push(number(x, what, source)?);
            }
        }
    } else if arr.len() == 9 {
        for x in arr {
            k.push(number(x, what, source)?);
        }
    } else {
        return Err(bad(
            source,
            format!(
                "{what} must have 9 numbers (row-major) or 3 rows of 3, found {} entries",
                arr.len()
            ),
        ));
    }
    let tol = |x: f64, want: f64| (x - want).abs() <= 1e-6;
    if !(tol(k[3], 0.0) && tol(k[6], 0.0) && tol(k[7], 0.0) && tol(k[8], 1.0)) {
        return Err(Error::invalid(
            format!("intrinsics {source}"),
            format!(
                "{what} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], found rows {:?}",
                [&k[0..3], &k[3..6], &k[6..9]]
            ),
        ));
    }
    if k[1].abs() > 1e-6 * k[0].abs().max(1.0) {
        return Err(Error::invalid(
            format!("intrinsics {source}"),
            format!("{what} has skew {} (only zero skew is supported)", k[1]),
        ));
    }
    Ok(Intrinsics {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
    })
}

/// Intrinsics from one JSON object (`fx…` or `K`/`cam_K`, possibly under `intrinsics`).
fn from_object(obj: &serde_json::Map<String, Value>, source: &str) -> Result<Option<Intrinsics>> {
    let forms: Vec<&str> = ["fx", "K", "cam_K", "camera_matrix"]
        .into_iter()
        .filter(|k| obj.contains_key(*k))
        .collect();
    if forms.len() > 1 {
        return Err(bad(
            source,
            format!(
                "gives the intrinsics twice ({}); keep only one form",
                forms.join(" and ")
            ),
        ));
    }
    if obj.contains_key("fx") {
        let get = |name: &str| {
            obj.get(name)
                .ok_or_else(|| bad(source, format!("has fx but no {name}")))
                .and_then(|v| number(v, name, source))
        };
        return Ok(Some(Intrinsics {
            fx: get("fx")?,
            fy: get("fy")?,
            cx: get("cx")?,
            cy: get("cy")?,
        }));
    }
    for key in ["K", "cam_K", "camera_matrix"] {
        if let Some(v) = obj.get(key) {
            return matrix(v, key, source).map(Some);
        }
    }
    if let Some(Value::Object(inner)) = obj.get("intrinsics") {
        return from_object(inner, source);
    }
    Ok(None)
}

fn depth_scale_of(obj: &serde_json::Map<String, Value>, source: &str) -> Result<f64> {
    match obj.get("depth_scale") {
        None | Some(Value::Null) => Ok(1.0),
        Some(v) => {
            let s = number(v, "depth_scale", source)?;
            if !s.is_finite() || s <= 0.0 {
                return Err(Error::invalid(
                    format!("depth_scale in {source}"),
                    format!("{s} must be finite and positive"),
                ));
            }
            Ok(s)
        }
    }
}

fn parse_value(bytes: &[u8], source: &str) -> Result<Value> {
    serde_json::from_slice(bytes).map_err(|e| bad(source, format!("invalid JSON: {e}")))
}

fn entry(v: &Value, source: &str, key: &str) -> Result<CameraEntry> {
    let obj = v
        .as_object()
        .ok_or_else(|| bad(source, format!("entry {key:?} is not an object")))?;
    let intrinsics = from_object(obj, source)?
        .ok_or_else(|| bad(source, format!("entry {key:?} has no cam_K")))?;
    intrinsics.validate(&format!("{source} entry {key:?}"))?;
    Ok(CameraEntry {
        intrinsics,
        depth_scale: depth_scale_of(obj, source)?,
    })
}

fn is_scene_camera(obj: &serde_json::Map<String, Value>) -> bool {
    !obj.is_empty() && obj.keys().all(|k| k.parse::<u64>().is_ok())
}

/// Parses intrinsics (with the depth scale, 1.0 unless given) from JSON bytes. For a BOP
/// `scene_camera.json`, `image_id` selects the entry (optional when there is only one).
pub fn parse_camera_entry(
    bytes: &[u8],
    image_id: Option<u64>,
    source: &str,
) -> Result<CameraEntry> {
    let v = parse_value(bytes, source)?;
    let found = match &v {
        Value::Array(_) => CameraEntry {
            intrinsics: matrix(&v, "K", source)?,
            depth_scale: 1.0,
        },
        Value::Object(obj) => {
            if let Some(k) = from_object(obj, source)? {
                CameraEntry {
                    intrinsics: k,
                    depth_scale: depth_scale_of(obj, source)?,
                }
            } else if is_scene_camera(obj) {
                let key = match image_id {
                    Some(id) => obj
                        .keys()
                        .find(|k| k.parse::<u64>().ok() == Some(id))
                        .ok_or_else(|| {
                            bad(
                                source,
                                format!("scene_camera has no entry for image id {id}"),
                            )
                        })?,
                    None if obj.len() == 1 => {
                        obj.keys().next().map(String::as_str).unwrap_or_default()
                    }
                    None => {
                        return Err(bad(
                            source,
                            format!(
                                "scene_camera has {} entries; an image id is needed to pick one",
                                obj.len()
                            ),
                        ));
                    }
                };
                return entry(&obj[key], source, key);
            } else {
                return Err(bad(
                    source,
                    "expected fx, fy, cx, cy, a 3x3 K / cam_K, or a BOP scene_camera.json",
                ));
            }
        }
        _ => {
            return Err(bad(
                source,
                "intrinsics JSON must be an object or a 3x3 array",
            ));
        }
    };
    found.intrinsics.validate(source)?;
    Ok(found)
}

/// Parses intrinsics JSON from memory; see the module docs for the accepted forms.
pub fn parse_intrinsics(bytes: &[u8], image_id: Option<u64>) -> Result<Intrinsics> {
    parse_camera_entry(bytes, image_id, BUFFER).map(|e| e.intrinsics)
}

/// Loads intrinsics from a JSON file; `image_id` selects a BOP `scene_camera.json` entry.
pub fn load_intrinsics(path: impl AsRef<Path>, image_id: Option<u64>) -> Result<Intrinsics> {
    let path = path.as_ref();
    let bytes = super::read_file(path)?;
    parse_camera_entry(&bytes, image_id, &path.display().to_string()).map(|e| e.intrinsics)
}

/// Parses a whole BOP `scene_camera.json`: image id → entry.
pub fn parse_scene_camera(bytes: &[u8], source: &str) -> Result<BTreeMap<u64, CameraEntry>> {
    let v = parse_value(bytes, source)?;
    let obj = v.as_object().ok_or_else(|| {
        bad(
            source,
            "scene_camera.json must be an object keyed by image id",
        )
    })?;
    let mut out = BTreeMap::new();
    for (key, val) in obj {
        let id = key
            .parse::<u64>()
            .map_err(|_| bad(source, format!("key {key:?} is not an image id")))?;
        out.insert(id, entry(val, source, key)?);
    }
    Ok(out)
}

/// Loads a whole BOP `scene_camera.json`; see [`parse_scene_camera`].
pub fn load_scene_camera(path: impl AsRef<Path>) -> Result<BTreeMap<u64, CameraEntry>> {
    let path = path.as_ref();
    parse_scene_camera(&super::read_file(path)?, &path.display().to_string())
}
