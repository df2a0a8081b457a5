//! Ground truth joined with one frame's estimates: the BOP frame lookup, the ground truth of each
//! object, the check that a ground-truth frame is the input frame, and the per-object comparison
//! (the `truth` of the estimate JSON, `docs/CLI.md` "estimate").
//!
//! Objects are joined by their record key `(scene, image, instance)` with the scene ids compared
//! canonically ([`canonical_scene_id`]) and the instance id of
//! [`super::dataset_gt::instance_id`] — the key `batch` writes and `eval` pairs by — so one object
//! has the same key, seed and ground truth in `estimate` and in `batch`. The errors are those of
//! the evaluator's Omni6DPose scoring ([`score_object`], CONVENTIONS §1 boxes).

use std::path::{Path, PathBuf};

use glam::DVec3;
use serde::Serialize;

use super::dataset_gt::gt_records;
use super::protocols::EvalConfig;
use super::protocols::omni6d::score_object;
use super::record::{GtRecord, canonical_scene_id};
use crate::geometry::{Pose9D, mat3_from_rows};
use crate::io::Frame;
use crate::tools::dataset::{Dataset, DatasetOptions, Format, FrameRecord};
use crate::{Error, Result};

/// The ground truth of a BOP dataset folder (scene folders + `models_info.json`, as written by
/// `unipose9d synth`), indexed for joining with estimates.
#[derive(Debug)]
pub struct GroundTruth {
    /// The folder as given (error messages name it).
    pub dir: PathBuf,
    pub dataset: Dataset,
    /// Every object's ground truth ([`gt_records`]), in dataset order.
    pub records: Vec<GtRecord>,
}

impl GroundTruth {
    /// Opens the BOP dataset at `dir` and converts its ground truth.
    pub fn open(dir: &Path) -> Result<Self> {
        let dataset = Dataset::open(dir, Format::Bop, &DatasetOptions::default())?;
        let (records, _) = gt_records(&dataset, "truth", None);
        Ok(Self {
            dir: dir.to_path_buf(),
            dataset,
            records,
        })
    }

    /// The first frame with scene id `scene` and image id `image` (`None`: any).
    pub fn frame(&self, scene: Option<u64>, image: Option<u64>) -> Result<&FrameRecord> {
        self.dataset
            .frames
            .iter()
            .find(|f| scene.is_none_or(|s| f.scene_id == s) && image.is_none_or(|i| f.im_id == i))
            .ok_or_else(|| {
                Error::bad_file(
                    &self.dir,
                    format!(
                        "no frame{}{}",
                        scene.map(|s| format!(" in scene {s}")).unwrap_or_default(),
                        image
                            .map(|i| format!(" with image id {i}"))
                            .unwrap_or_default()
                    ),
                )
            })
    }

    /// The frame of `scene` (any spelling of its id) and image `image`, if the dataset has it.
    pub fn frame_of(&self, scene: &str, image: u64) -> Option<&FrameRecord> {
        let scene = canonical_scene_id(scene);
        self.dataset
            .frames
            .iter()
            .find(|f| canonical_scene_id(&f.scene_id.to_string()) == scene && f.im_id == image)
    }

    /// The scene of the first ground-truth object (the default scene of `estimate --truth`).
    pub fn first_scene(&self) -> Result<String> {
        self.records
            .first()
            .map(|g| g.scene_id.clone())
            .ok_or_else(|| Error::bad_file(&self.dir, "no ground-truth objects"))
    }

    /// The ground truth of instance `inst` in image `image` of `scene`.
    pub fn get(&self, scene: &str, image: u64, inst: u64) -> Option<&GtRecord> {
        let scene = canonical_scene_id(scene);
        self.records.iter().find(|g| {
            canonical_scene_id(&g.scene_id) == scene && g.im_id == image && g.inst_id == inst
        })
    }

    /// The ground truth of each record key `(scene, image, instance)`, in key order; `None`
    /// unless every key has one (a frame whose masks come from a detector has none to join).
    pub fn for_keys(&self, keys: &[(String, u64, Option<u64>)]) -> Option<Vec<GtRecord>> {
        keys.iter()
            .map(|(s, i, inst)| self.get(s, *i, (*inst)?).cloned())
            .collect()
    }

    /// The ground truth of instances `insts` of image `image` of `scene`, in that order; an
    /// instance without one is an error naming it.
    pub fn instances(&self, scene: &str, image: u64, insts: &[u64]) -> Result<Vec<GtRecord>> {
        insts
            .iter()
            .map(|&i| {
                self.get(scene, image, i).cloned().ok_or_else(|| {
                    Error::bad_file(
                        &self.dir,
                        format!("no ground truth for scene {scene}, image {image}, instance {i}"),
                    )
                })
            })
            .collect()
    }
}

/// Refuses a ground-truth frame `rec` that is not the input frame: another image size, other
/// intrinsics (relative 1e-6) or, when both RGB files have the same format, other RGB file
/// content. Comparing an estimate with another scene's ground truth would be silently wrong.
/// The error names `dir`, the frame and the difference.
pub fn check_input_frame(dir: &Path, rec: &FrameRecord, frame: &Frame, rgb: &Path) -> Result<()> {
    let what = |detail: String| {
        Error::bad_file(
            dir,
            format!(
                "scene {} image {} is not the input frame: {detail}",
                rec.scene_id, rec.im_id
            ),
        )
    };
    if let Ok((w, h)) = image::image_dimensions(&rec.rgb_path)
        && (w as usize, h as usize) != (frame.width(), frame.height())
    {
        return Err(what(format!(
            "its image {} is {w}×{h}, the input {} is {}×{}",
            rec.rgb_path.display(),
            rgb.display(),
            frame.width(),
            frame.height()
        )));
    }
    if let Some(cam) = &rec.camera {
        let (a, b) = (&cam.intrinsics, &frame.intrinsics);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(y.abs()).max(1.0);
        if !(close(a.fx, b.fx) && close(a.fy, b.fy) && close(a.cx, b.cx) && close(a.cy, b.cy)) {
            return Err(what(format!(
                "its intrinsics are fx {} fy {} cx {} cy {}, the input's fx {} fy {} cx {} cy {}",
                a.fx, a.fy, a.cx, a.cy, b.fx, b.fy, b.cx, b.cy
            )));
        }
    }
    let ext = |p: &Path| p.extension().map(|e| e.to_ascii_lowercase());
    if ext(&rec.rgb_path) == ext(rgb)
        && let (Ok(x), Ok(y)) = (std::fs::read(&rec.rgb_path), std::fs::read(rgb))
        && x != y
    {
        return Err(what(format!(
            "its RGB file {} differs from the input {} (same format, different content)",
            rec.rgb_path.display(),
            rgb.display()
        )));
    }
    Ok(())
}

/// The ground truth of one object and the estimate's errors against it (the estimate JSON's
/// `truth`; `docs/CLI.md`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TruthComparison {
    pub scene_id: String,
    pub im_id: u64,
    pub inst_id: u64,
    pub class_name: String,
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
    pub size: [f64; 3],
    /// Symmetry-aware rotation error, degrees.
    pub rotation_error_deg: Option<f64>,
    /// Box-centre distance, cm.
    pub translation_error_cm: Option<f64>,
    /// Largest per-axis size error, cm.
    pub size_error_cm: Option<f64>,
    /// Oriented-box IoU after symmetry calibration.
    pub iou: Option<f64>,
}

impl TruthComparison {
    /// Ground truth `g` compared with the estimated box `est` (`None`: no estimate, no errors).
    pub fn new(g: &GtRecord, est: Option<&Pose9D>) -> Self {
        let score = est.map(|p| {
            let sc = score_object(&EvalConfig::default(), g, p, true);
            let ds = (p.size - DVec3::from_array(g.size)).abs().max_element();
            (sc, 100.0 * ds)
        });
        Self {
            scene_id: g.scene_id.clone(),
            im_id: g.im_id,
            inst_id: g.inst_id,
            class_name: g.class().to_string(),
            rotation: g.rotation,
            translation: g.translation,
            size: g.size,
            rotation_error_deg: score.map(|s| s.0.rotation_deg),
            translation_error_cm: score.map(|s| s.0.translation_cm),
            size_error_cm: score.map(|s| s.1),
            iou: score.map(|s| s.0.iou),
        }
    }

    /// The ground-truth box (camera from object, CONVENTIONS §1).
    pub fn pose(&self) -> Pose9D {
        Pose9D::new(
            mat3_from_rows(self.rotation),
            DVec3::from_array(self.translation),
            DVec3::from_array(self.size),
        )
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The committed sample frame: a BOP dataset of one scene (id 0), one image, four objects
    /// (chair, mug, brick, cone; `samples/synth/README.md`). The joining by a batch run's keys
    /// is tested in `tools::batch` (batch imports eval, not the other way round).
    pub(crate) fn sample() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/synth")
    }

    #[test]
    fn names_what_is_missing() -> Result<()> {
        let dir = sample();
        let gt = GroundTruth::open(&dir)?;
        let no_frame = gt.frame(Some(7), Some(3)).map(|_| ()).unwrap_err();
        assert_eq!(
            no_frame.to_string(),
            format!("{}: no frame in scene 7 with image id 3", dir.display())
        );
        let no_inst = gt.instances("0", 0, &[0, 5]).unwrap_err();
        assert_eq!(
            no_inst.to_string(),
            format!(
                "{}: no ground truth for scene 0, image 0, instance 5",
                dir.display()
            )
        );
        assert!(gt.frame_of("0", 1).is_none());
        Ok(())
    }

    #[test]
    fn refuses_another_frame() -> Result<()> {
        let dir = sample();
        let gt = GroundTruth::open(&dir)?;
        let rec = gt.frame(None, None)?;
        let frame = rec.load()?;
        check_input_frame(&dir, rec, &frame, &rec.rgb_path)?;
        let mut other = frame.clone();
        other.intrinsics.fx *= 1.01;
        let e = check_input_frame(&dir, rec, &other, &rec.rgb_path).unwrap_err();
        assert!(
            e.to_string()
                .contains("scene 0 image 0 is not the input frame: its intrinsics")
        );
        // Same format, other content: the RGB file with one byte changed.
        let tmp = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        let other_rgb = tmp.path().join("rgb.jpg");
        let mut bytes = std::fs::read(&rec.rgb_path).map_err(|e| Error::io(&rec.rgb_path, e))?;
        bytes.push(0);
        std::fs::write(&other_rgb, bytes).map_err(|e| Error::io(&other_rgb, e))?;
        let e = check_input_frame(&dir, rec, &frame, &other_rgb).unwrap_err();
        assert!(e.to_string().contains("differs from the input"), "{e}");
        Ok(())
    }

    #[test]
    fn compares_an_estimate_with_its_truth() -> Result<()> {
        let gt = GroundTruth::open(&sample())?;
        let g = &gt.records[1];
        let exact = g.oriented_box();
        let c = TruthComparison::new(g, Some(&exact));
        assert_eq!(c.pose(), exact);
        assert!(c.rotation_error_deg.is_some_and(|d| d.abs() < 1e-6));
        assert_eq!(c.translation_error_cm, Some(0.0));
        assert_eq!(c.size_error_cm, Some(0.0));
        assert!(c.iou.is_some_and(|v| (v - 1.0).abs() < 1e-6));
        // 2 cm off along x and 1 cm too long in y.
        let moved = Pose9D::new(
            exact.rotation,
            exact.translation + DVec3::new(0.02, 0.0, 0.0),
            exact.size + DVec3::new(0.0, 0.01, 0.0),
        );
        let c = TruthComparison::new(g, Some(&moved));
        assert!(
            c.translation_error_cm
                .is_some_and(|d| (d - 2.0).abs() < 1e-9)
        );
        assert!(c.size_error_cm.is_some_and(|d| (d - 1.0).abs() < 1e-9));
        assert!(c.iou.is_some_and(|v| v < 0.9));
        let none = TruthComparison::new(g, None);
        assert_eq!(
            (none.rotation_error_deg, none.iou, none.class_name.as_str()),
            (None, None, "mug")
        );
        Ok(())
    }
}
