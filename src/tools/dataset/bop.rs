//! The BOP layout (BOP toolkit conventions): a split folder of scenes `{scene_id:06}/` (or one
//! scene folder) with `scene_camera.json` (`cam_K` row-major, `depth_scale` mm per unit),
//! `scene_gt.json` (`cam_R_m2c` row-major, `cam_t_m2c` in **millimetres** → metres here,
//! `obj_id`), optional `scene_gt_info.json` (`bbox_visib`, `visib_fract`, `px_count_visib`),
//! `rgb/{im_id:06}.png|jpg` (or `gray/`), `depth/{im_id:06}.png`,
//! `mask_visib/{im_id:06}_{gt_index:06}.png`; and `models_info.json` (mm → m; symmetries) at the
//! split folder, its `models/` subfolder, or a sibling `models/` folder.

use super::{
    Dataset, DatasetOptions, Format, FrameRecord, MaskSource, ModelInfo, ObjectRecord, RigidPose,
    digits_of, message_of, numbers, read_json, rows, subdirs,
};
use crate::geometry::Symmetry;
use crate::io::parse_camera_entry;
use crate::{Error, Result};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Opens a BOP split (a folder of scene folders) or a single scene folder.
pub fn open(root: &Path, options: &DatasetOptions) -> Result<Dataset> {
    if !root.is_dir() {
        return Err(Error::io(
            root,
            std::io::Error::new(std::io::ErrorKind::NotFound, "dataset folder not found"),
        ));
    }
    // Scene subfolders if there are any (a split folder may also carry a loose
    // scene_camera.json, like samples/synth), else the folder itself as one scene.
    let sub: Vec<PathBuf> = subdirs(root)?
        .into_iter()
        .filter(|d| d.join("scene_camera.json").is_file())
        .collect();
    let scenes: Vec<PathBuf> = if sub.is_empty() && root.join("scene_camera.json").is_file() {
        vec![root.to_path_buf()]
    } else {
        sub
    };
    if scenes.is_empty() {
        return Err(Error::bad_file(
            root,
            "no BOP scene found (no scene_camera.json here or in a subfolder)",
        ));
    }
    let mut frames = Vec::new();
    let mut problems = Vec::new();
    for dir in &scenes {
        match read_scene(dir, options) {
            Ok(f) => frames.extend(f),
            Err(e) => problems.push(e),
        }
    }
    frames.sort_by(|a: &FrameRecord, b| {
        (a.scene_id, &a.scene, a.im_id).cmp(&(b.scene_id, &b.scene, b.im_id))
    });
    let mut models = BTreeMap::new();
    let candidates = [
        root.join("models_info.json"),
        root.join("models").join("models_info.json"),
        root.join("../models_info.json"),
        root.join("../models/models_info.json"),
        root.join("../../models/models_info.json"),
    ];
    if let Some(p) = candidates.iter().find(|p| p.is_file()) {
        match load_models_info(p) {
            Ok(m) => models = m,
            Err(e) => problems.push(e),
        }
    }
    for f in &mut frames {
        for o in &mut f.objects {
            if let Some(m) = models.get(&o.obj_id) {
                o.size = m.size;
                o.category.clone_from(&m.category);
            }
        }
    }
    Ok(Dataset {
        format: Format::Bop,
        root: root.to_path_buf(),
        frames,
        models,
        problems,
    })
}

fn image_path(dir: &Path, im: u64) -> PathBuf {
    for sub in ["rgb", "gray"] {
        for ext in ["png", "jpg", "jpeg", "tif"] {
            let p = dir.join(sub).join(format!("{im:06}.{ext}"));
            if p.is_file() {
                return p;
            }
        }
    }
    dir.join("rgb").join(format!("{im:06}.png"))
}

/// Reads one scene folder's metadata into frame records.
pub fn read_scene(dir: &Path, options: &DatasetOptions) -> Result<Vec<FrameRecord>> {
    let scene = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let scene_id = digits_of(&scene);
    let cam_path = dir.join("scene_camera.json");
    let gt_path = dir.join("scene_gt.json");
    let gts = if gt_path.is_file() {
        Some(read_json(&gt_path))
    } else {
        None
    };
    let info_path = dir.join("scene_gt_info.json");
    let infos = if info_path.is_file() {
        Some(read_json(&info_path)?)
    } else {
        None
    };
    // A broken scene_camera.json or scene_gt.json does not hide the scene's frames: they are
    // listed from the other file (or the rgb/ folder) and each carries the problem, so a batch
    // run gives them error records naming the file.
    let cams = read_json(&cam_path).and_then(|v| match v {
        Value::Object(m) => Ok(m),
        _ => Err(Error::bad_file(
            &cam_path,
            "must be an object keyed by image id",
        )),
    });
    let (cams, cam_problem) = match cams {
        Ok(m) => (m, None),
        Err(e) => {
            let ids = frame_ids_without_camera(dir, gts.as_ref().and_then(|g| g.as_ref().ok()));
            if ids.is_empty() {
                return Err(e);
            }
            let problem = (cam_path.clone(), message_of(&e, &cam_path));
            (
                ids.into_iter().map(|k| (k, Value::Null)).collect(),
                Some(problem),
            )
        }
    };
    let (gts, gt_problem) = match gts {
        None => (None, None),
        Some(Ok(v)) => (Some(v), None),
        Some(Err(e)) => (None, Some((gt_path.clone(), message_of(&e, &gt_path)))),
    };
    let cam_src = cam_path.display().to_string();
    let mut frames = Vec::with_capacity(cams.len());
    for (key, entry) in &cams {
        let Ok(im_id) = key.parse::<u64>() else {
            return Err(Error::bad_file(
                &cam_path,
                format!("key {key:?} is not an image id"),
            ));
        };
        let mut problem = cam_problem.clone().or_else(|| gt_problem.clone());
        let camera = if cam_problem.is_some() {
            None
        } else {
            match serde_json::to_vec(entry)
                .map_err(|e| Error::bad_file(&cam_path, e.to_string()))
                .and_then(|b| parse_camera_entry(&b, None, &format!("{cam_src} entry {key:?}")))
            {
                Ok(mut c) => {
                    if let Some(s) = options.depth_scale {
                        c.depth_scale = s;
                    }
                    Some(c)
                }
                Err(e) => {
                    problem = Some((cam_path.clone(), message_of(&e, &cam_path)));
                    None
                }
            }
        };
        let mut objects = Vec::new();
        if let Some(gts) = &gts {
            match gt_objects(dir, im_id, key, gts, infos.as_ref()) {
                Ok(o) => objects = o,
                Err((path, m)) => {
                    problem.get_or_insert((path, m));
                }
            }
        }
        frames.push(FrameRecord {
            format: Format::Bop,
            scene_id,
            scene: scene.clone(),
            im_id,
            rgb_path: image_path(dir, im_id),
            depth_path: dir.join("depth").join(format!("{im_id:06}.png")),
            camera,
            objects,
            problem,
        });
    }
    Ok(frames)
}

/// Image ids of a scene whose `scene_camera.json` cannot be read: the keys of `scene_gt.json`,
/// else the numeric file names in `rgb/` (or `gray/`).
fn frame_ids_without_camera(dir: &Path, gts: Option<&Value>) -> Vec<String> {
    if let Some(obj) = gts.and_then(Value::as_object) {
        let ids: Vec<String> = obj
            .keys()
            .filter(|k| k.parse::<u64>().is_ok())
            .cloned()
            .collect();
        if !ids.is_empty() {
            return ids;
        }
    }
    let mut ids = std::collections::BTreeSet::new();
    for sub in ["rgb", "gray"] {
        if let Ok(rd) = std::fs::read_dir(dir.join(sub)) {
            for e in rd.flatten() {
                let p = e.path();
                if let Some(id) = p
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .and_then(|s| s.parse::<u64>().ok())
                {
                    ids.insert(id);
                }
            }
        }
    }
    ids.into_iter().map(|i| i.to_string()).collect()
}

fn gt_objects(
    dir: &Path,
    im_id: u64,
    key: &str,
    gts: &Value,
    infos: Option<&Value>,
) -> std::result::Result<Vec<ObjectRecord>, (PathBuf, String)> {
    let gt_path = dir.join("scene_gt.json");
    let info_path = dir.join("scene_gt_info.json");
    let Some(list) = gts.get(key) else {
        return Ok(Vec::new());
    };
    let list = list
        .as_array()
        .ok_or_else(|| (gt_path.clone(), format!("entry {key:?} is not a list")))?;
    let info_list = infos.and_then(|i| i.get(key)).and_then(Value::as_array);
    let mut out = Vec::with_capacity(list.len());
    for (gi, g) in list.iter().enumerate() {
        let err = |m: String| (gt_path.clone(), format!("image {key}, object {gi}: {m}"));
        let r = numbers::<9>(g.get("cam_R_m2c"), "cam_R_m2c").map_err(err)?;
        let t = numbers::<3>(g.get("cam_t_m2c"), "cam_t_m2c").map_err(err)?;
        let obj_id = g
            .get("obj_id")
            .and_then(Value::as_u64)
            .ok_or_else(|| err("obj_id is missing or not a non-negative integer".into()))?;
        let info = info_list.and_then(|l| l.get(gi));
        let bbox_visib = match info.and_then(|i| i.get("bbox_visib")) {
            None => None,
            Some(b) => Some(
                numbers::<4>(Some(b), "bbox_visib")
                    .map_err(|m| (info_path.clone(), format!("image {key}, object {gi}: {m}")))?
                    .map(|x| x as i64),
            ),
        };
        out.push(ObjectRecord {
            index: gi,
            obj_id,
            inst_id: None,
            category: None,
            model_name: None,
            camera_from_object: Some(RigidPose {
                rotation: rows(r),
                translation: t.map(|x| x / 1000.0),
            }),
            size: None,
            handle_visible: None,
            bbox_visib,
            visib_fract: info
                .and_then(|i| i.get("visib_fract"))
                .and_then(Value::as_f64),
            px_count_visib: info
                .and_then(|i| i.get("px_count_visib"))
                .and_then(Value::as_u64),
            mask: MaskSource::File(
                dir.join("mask_visib")
                    .join(format!("{im_id:06}_{gi:06}.png")),
            ),
        });
    }
    Ok(out)
}

/// Reads `models_info.json`: `obj_id` → [`ModelInfo`] (lengths in metres).
pub fn load_models_info(path: &Path) -> Result<BTreeMap<u64, ModelInfo>> {
    let v = read_json(path)?;
    let obj = v
        .as_object()
        .ok_or_else(|| Error::bad_file(path, "must be an object keyed by obj_id"))?;
    let mut out = BTreeMap::new();
    for (key, m) in obj {
        let bad = |msg: String| Error::bad_file(path, format!("model {key:?}: {msg}"));
        let id = key
            .parse::<u64>()
            .map_err(|_| bad("key is not an obj_id".into()))?;
        let get3 = |a: &str, b: &str, c: &str| -> Option<[f64; 3]> {
            Some([
                m.get(a)?.as_f64()? / 1000.0,
                m.get(b)?.as_f64()? / 1000.0,
                m.get(c)?.as_f64()? / 1000.0,
            ])
        };
        let mut symmetry = Symmetry::none();
        if let Some(list) = m.get("symmetries_discrete") {
            for (k, s) in list
                .as_array()
                .ok_or_else(|| bad("symmetries_discrete is not a list".into()))?
                .iter()
                .enumerate()
            {
                let a =
                    numbers::<16>(Some(s), &format!("symmetries_discrete[{k}]")).map_err(bad)?;
                // The translation part (a[3], a[7], a[11]) is an offset, not kept (see Symmetry).
                symmetry.discrete.push([
                    [a[0], a[1], a[2]],
                    [a[4], a[5], a[6]],
                    [a[8], a[9], a[10]],
                ]);
            }
        }
        if let Some(list) = m.get("symmetries_continuous") {
            for (k, s) in list
                .as_array()
                .ok_or_else(|| bad("symmetries_continuous is not a list".into()))?
                .iter()
                .enumerate()
            {
                let axis = numbers::<3>(s.get("axis"), &format!("symmetries_continuous[{k}].axis"))
                    .map_err(bad)?;
                if let o @ Some(_) = s.get("offset") {
                    // Checked for a malformed file, but not kept (see Symmetry).
                    numbers::<3>(o, &format!("symmetries_continuous[{k}].offset")).map_err(bad)?;
                }
                if axis.iter().all(|x| *x == 0.0) {
                    return Err(bad(format!(
                        "symmetries_continuous[{k}].axis must be a non-zero 3-vector"
                    )));
                }
                symmetry.continuous.push(axis);
            }
        }
        out.insert(
            id,
            ModelInfo {
                diameter: m
                    .get("diameter")
                    .and_then(Value::as_f64)
                    .map(|d| d / 1000.0),
                min: get3("min_x", "min_y", "min_z"),
                size: get3("size_x", "size_y", "size_z"),
                symmetry,
                category: m
                    .get("category")
                    .and_then(Value::as_str)
                    .map(str::to_string),
            },
        );
    }
    Ok(out)
}
