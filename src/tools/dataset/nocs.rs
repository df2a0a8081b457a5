//! The NOCS layout (REAL275 and CAMERA, Wang et al. 2019): scene folders (`real_test/scene_1/`,
//! `val/00000/`, …) of frames `<id>_color.png`, `<id>_depth.png` (16-bit mm; CAMERA's 3-channel
//! 8-bit encoding `G·256 + B` is accepted too), `<id>_mask.png` (instance ids, 255 = background)
//! and `<id>_meta.txt` (one `inst_id class_id model_name…` line per instance).
//!
//! Intrinsics: `intrinsics.json` in the scene folder or the root (any form
//! [`crate::io::load_intrinsics`] accepts), else [`super::DatasetOptions::intrinsics`] (e.g.
//! [`crate::io::Intrinsics::nocs_real`]).
//!
//! Ground truth: the official release keeps poses in Python pickles, which we do not read. We
//! define a JSON sidecar `<id>_gt.json` instead (docs/DATASETS.md):
//! `{"objects": [{"inst_id": 1, "rotation": [[…], […], […]], "translation": [x, y, z],
//! "size": [sx, sy, sz], "handle_visible": true}]}` — `camera_from_object` rotation (row-major,
//! pure rotation), translation (m) and full box extents (m).

use super::{
    Dataset, DatasetOptions, Format, FrameRecord, MaskSource, ObjectRecord, RigidPose, digits_of,
    message_of, numbers, read_json, subdirs,
};
use crate::io::{self, CameraEntry, Intrinsics};
use crate::{Error, Result};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// NOCS class ids 1–6 → names.
pub const CLASSES: [&str; 6] = ["bottle", "bowl", "camera", "can", "laptop", "mug"];

/// The class name for a NOCS class id (1-based).
pub fn class_name(class_id: u64) -> Option<&'static str> {
    (1..=6)
        .contains(&class_id)
        .then(|| CLASSES[class_id as usize - 1])
}

/// One line of `_meta.txt`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetaLine {
    pub inst_id: u16,
    pub class_id: u64,
    pub model_name: String,
}

/// Parses `_meta.txt`: `inst_id class_id model_name…` per line (CAMERA has `synset model_id`
/// after the class id; they are joined with a space). Blank lines are skipped.
pub fn parse_meta(text: &str, source: &Path) -> Result<Vec<MetaLine>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut parts = line.split_whitespace();
        let Some(first) = parts.next() else { continue };
        let bad = |m: &str| Error::bad_file(source, format!("line {}: {m}: {line:?}", n + 1));
        let inst_id = first
            .parse::<u16>()
            .map_err(|_| bad("instance id is not an integer"))?;
        let class_id = parts
            .next()
            .ok_or_else(|| bad("missing class id"))?
            .parse::<u64>()
            .map_err(|_| bad("class id is not an integer"))?;
        out.push(MetaLine {
            inst_id,
            class_id,
            model_name: parts.collect::<Vec<_>>().join(" "),
        });
    }
    Ok(out)
}

/// One object of the `_gt.json` sidecar.
#[derive(Debug, Clone, PartialEq)]
pub struct SidecarObject {
    pub inst_id: u16,
    pub pose: RigidPose,
    pub size: [f64; 3],
    pub handle_visible: Option<bool>,
}

/// Reads a `_gt.json` sidecar.
pub fn load_sidecar(path: &Path) -> Result<Vec<SidecarObject>> {
    let v = read_json(path)?;
    let list = v
        .get("objects")
        .and_then(Value::as_array)
        .ok_or_else(|| Error::bad_file(path, "missing \"objects\" list"))?;
    let mut out = Vec::with_capacity(list.len());
    for (k, o) in list.iter().enumerate() {
        let bad = |m: String| Error::bad_file(path, format!("objects[{k}]: {m}"));
        let inst_id = o
            .get("inst_id")
            .and_then(Value::as_u64)
            .and_then(|i| u16::try_from(i).ok())
            .ok_or_else(|| bad("inst_id is missing or not an integer".into()))?;
        let r = o
            .get("rotation")
            .and_then(Value::as_array)
            .filter(|a| a.len() == 3)
            .ok_or_else(|| bad("rotation must be 3 rows of 3".into()))?;
        let mut rotation = [[0.0; 3]; 3];
        for (i, row) in r.iter().enumerate() {
            rotation[i] = numbers::<3>(Some(row), "rotation row").map_err(bad)?;
        }
        let translation = numbers::<3>(o.get("translation"), "translation").map_err(bad)?;
        let size = numbers::<3>(o.get("size"), "size").map_err(bad)?;
        out.push(SidecarObject {
            inst_id,
            pose: RigidPose {
                rotation,
                translation,
            },
            size,
            handle_visible: o.get("handle_visible").and_then(Value::as_bool),
        });
    }
    Ok(out)
}

fn frame_ids(dir: &Path) -> Result<Vec<String>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut ids: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix("_color.png"))
                .map(str::to_string)
        })
        .collect();
    ids.sort();
    Ok(ids)
}

fn find_intrinsics(dir: &Path, root: &Path) -> Option<PathBuf> {
    [dir.join("intrinsics.json"), root.join("intrinsics.json")]
        .into_iter()
        .find(|p| p.is_file())
}

/// Opens a NOCS-layout folder (a folder of scene folders, or one scene folder).
pub fn open(root: &Path, options: &DatasetOptions) -> Result<Dataset> {
    if !root.is_dir() {
        return Err(Error::io(
            root,
            std::io::Error::new(std::io::ErrorKind::NotFound, "dataset folder not found"),
        ));
    }
    let scenes: Vec<PathBuf> = if !frame_ids(root)?.is_empty() {
        vec![root.to_path_buf()]
    } else {
        let mut s = Vec::new();
        for d in subdirs(root)? {
            if !frame_ids(&d)?.is_empty() {
                s.push(d);
            }
        }
        s
    };
    if scenes.is_empty() {
        return Err(Error::bad_file(
            root,
            "no NOCS frames found (no <id>_color.png here or in a subfolder)",
        ));
    }
    let mut frames = Vec::new();
    let mut problems = Vec::new();
    for dir in &scenes {
        match read_scene(dir, root, options) {
            Ok(f) => frames.extend(f),
            Err(e) => problems.push(e),
        }
    }
    frames.sort_by(|a: &FrameRecord, b| {
        (a.scene_id, &a.scene, a.im_id).cmp(&(b.scene_id, &b.scene, b.im_id))
    });
    Ok(Dataset {
        format: Format::Nocs,
        root: root.to_path_buf(),
        frames,
        models: BTreeMap::new(),
        problems,
    })
}

fn read_scene(dir: &Path, root: &Path, options: &DatasetOptions) -> Result<Vec<FrameRecord>> {
    let scene = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let scene_id = digits_of(&scene);
    let intrinsics: Intrinsics = match find_intrinsics(dir, root) {
        Some(p) => io::load_intrinsics(&p, None)?,
        None => options.intrinsics.ok_or_else(|| {
            Error::bad_file(
                dir.join("intrinsics.json"),
                "no intrinsics.json in the scene or dataset folder and none given \
                 (use the NOCS REAL275 or CAMERA preset)",
            )
        })?,
    };
    let camera = CameraEntry {
        intrinsics,
        depth_scale: options.depth_scale.unwrap_or(1.0),
    };
    let mut frames = Vec::new();
    for id in frame_ids(dir)? {
        let im_id = id.parse::<u64>().unwrap_or_else(|_| digits_of(&id));
        let p = |suffix: &str| dir.join(format!("{id}_{suffix}"));
        let mut problem = None;
        let mut objects = Vec::new();
        let meta_path = p("meta.txt");
        match std::fs::read_to_string(&meta_path)
            .map_err(|e| Error::io(&meta_path, e))
            .and_then(|t| parse_meta(&t, &meta_path))
        {
            Ok(lines) => {
                for (index, m) in lines.into_iter().enumerate() {
                    objects.push(ObjectRecord {
                        index,
                        obj_id: m.class_id,
                        inst_id: Some(m.inst_id),
                        category: class_name(m.class_id).map(str::to_string),
                        model_name: Some(m.model_name),
                        camera_from_object: None,
                        size: None,
                        handle_visible: None,
                        bbox_visib: None,
                        visib_fract: None,
                        px_count_visib: None,
                        mask: MaskSource::InstanceId {
                            path: p("mask.png"),
                            id: m.inst_id,
                        },
                    });
                }
            }
            Err(e) => problem = Some((meta_path.clone(), message_of(&e, &meta_path))),
        }
        let gt_path = p("gt.json");
        if gt_path.is_file() {
            match load_sidecar(&gt_path) {
                Ok(gt) => {
                    for g in gt {
                        match objects.iter_mut().find(|o| o.inst_id == Some(g.inst_id)) {
                            Some(o) => {
                                o.camera_from_object = Some(g.pose);
                                o.size = Some(g.size);
                                o.handle_visible = g.handle_visible;
                            }
                            None => {
                                problem.get_or_insert((
                                    gt_path.clone(),
                                    format!(
                                        "inst_id {} is not in {}",
                                        g.inst_id,
                                        meta_path.display()
                                    ),
                                ));
                            }
                        }
                    }
                }
                Err(e) => {
                    problem.get_or_insert((gt_path.clone(), message_of(&e, &gt_path)));
                }
            }
        }
        frames.push(FrameRecord {
            format: Format::Nocs,
            scene_id,
            scene: scene.clone(),
            im_id,
            rgb_path: p("color.png"),
            depth_path: p("depth.png"),
            camera: Some(camera),
            objects,
            problem,
        });
    }
    Ok(frames)
}
