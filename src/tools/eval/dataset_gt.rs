//! Ground truth for the evaluator from a [`crate::tools::dataset::Dataset`] (BOP or NOCS layout).
//!
//! - Box: BOP poses place the model origin, so the box centre is `R·(min + size/2) + t` with the
//!   model's `models_info.json` box (metres); NOCS poses (the `_gt.json` sidecar) are already
//!   box-centred. Extents: the object's `size`.
//! - Symmetry: BOP `models_info.json` symmetries; NOCS: none (the NOCS protocol applies its
//!   class rule: bottle, bowl, can, handle-less mug).
//! - Ids: `scene_id` = [`crate::tools::dataset::FrameRecord::scene_id`], `inst_id` = [`instance_id`].
//! - Class: a `{obj_id: name}` map if given, else the object's category, else `obj_<id>`.

use std::collections::BTreeMap;

use glam::DVec3;

use super::record::{GtRecord, SCHEMA_VERSION};
use crate::geometry::{Symmetry, mat3_from_rows, mat3_rows};
use crate::tools::dataset::{Dataset, Format, ObjectRecord};

/// The instance id a prediction record must carry for `obj`: the NOCS mask instance id, or the
/// BOP ground-truth index (position in `scene_gt.json`, the `_{index:06}` of the mask file).
pub fn instance_id(obj: &ObjectRecord) -> u64 {
    obj.inst_id.map_or(obj.index as u64, u64::from)
}

/// Converts a dataset's ground truth to evaluator records. Objects without a pose or a size are
/// skipped; frames with a metadata problem are skipped. Every skip is described in the returned
/// list of problems (each naming the file), as are the dataset's unreadable scenes.
pub fn gt_records(
    ds: &Dataset,
    name: &str,
    classes: Option<&BTreeMap<u64, String>>,
) -> (Vec<GtRecord>, Vec<String>) {
    let mut problems: Vec<String> = ds.problems.iter().map(|e| e.to_string()).collect();
    let mut out = Vec::new();
    for f in &ds.frames {
        if let Some((path, msg)) = &f.problem {
            problems.push(format!(
                "{}: {msg} (scene {}, image {} skipped)",
                path.display(),
                f.scene,
                f.im_id
            ));
            continue;
        }
        for o in &f.objects {
            let (Some(pose), Some(size)) = (o.camera_from_object, o.size) else {
                problems.push(format!(
                    "scene {} image {} object {}: no ground-truth pose or size (skipped)",
                    f.scene, f.im_id, o.index
                ));
                continue;
            };
            let r = mat3_from_rows(pose.rotation);
            let mut t = DVec3::from_array(pose.translation);
            let model = ds.models.get(&o.obj_id);
            let mut symmetry = Symmetry::none();
            if f.format == Format::Bop
                && let Some(m) = model
            {
                if let (Some(min), Some(s)) = (m.min, m.size) {
                    t += r * (DVec3::from_array(min) + DVec3::from_array(s) * 0.5);
                }
                symmetry = m.symmetry.clone();
            }
            let class_name = classes
                .and_then(|c| c.get(&o.obj_id).cloned())
                .or_else(|| o.category.clone())
                .or_else(|| Some(format!("obj_{}", o.obj_id)));
            out.push(GtRecord {
                schema_version: SCHEMA_VERSION,
                dataset: name.to_string(),
                scene_id: f.scene_id.to_string(),
                im_id: f.im_id,
                inst_id: instance_id(o),
                obj_id: Some(o.obj_id),
                class_name,
                rotation: mat3_rows(r),
                translation: t.to_array(),
                size,
                symmetry,
                handle_visible: o.handle_visible,
                visib_fract: o.visib_fract,
            });
        }
    }
    (out, problems)
}

/// Reads a `{obj_id: class name}` JSON file.
pub fn load_class_map(path: &std::path::Path) -> crate::Result<BTreeMap<u64, String>> {
    use crate::Error;
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::bad_file(path, format!("bad JSON: {e}")))?;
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
