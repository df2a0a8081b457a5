//! Dataset readers (paper §4 and supplement "Dataset Details"): the BOP
//! layout ([`bop`]) and the NOCS REAL275/CAMERA layout ([`nocs`]), both turned into the same typed
//! records — a [`Dataset`] of [`FrameRecord`]s, each with its [`ObjectRecord`]s — plus a reader for
//! detection files ([`detections`]) that supply masks instead of the ground truth.
//!
//! Opening a dataset reads only the metadata (JSON, text); images are read when a frame or a mask
//! is loaded. Problems are never fatal for the whole dataset: a scene whose metadata cannot be
//! read is listed in [`Dataset::problems`], a frame whose camera or ground-truth entry is broken
//! carries the problem and [`FrameRecord::load`] returns it; every error names the file.
//! `docs/DATASETS.md` documents the layouts and our NOCS ground-truth sidecar.

pub mod bop;
pub mod detections;
pub mod nocs;

use crate::geometry::Symmetry;
use crate::io::{self, CameraEntry, Frame, Mask};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Which on-disk layout a dataset uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Bop,
    Nocs,
}

impl std::str::FromStr for Format {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "bop" => Ok(Format::Bop),
            "nocs" => Ok(Format::Nocs),
            _ => Err(Error::invalid(
                "dataset format",
                format!("{s:?} (expected bop or nocs)"),
            )),
        }
    }
}

/// Options for opening a dataset.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DatasetOptions {
    /// Intrinsics to use when the dataset has none (NOCS: when no `intrinsics.json` is found).
    pub intrinsics: Option<io::Intrinsics>,
    /// Depth scale (mm per unit) overriding the dataset's.
    pub depth_scale: Option<f64>,
}

/// A rigid `camera_from_object` transform: `p_cam = R p_obj + t` (CONVENTIONS §1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigidPose {
    /// Rotation, row-major rows.
    pub rotation: [[f64; 3]; 3],
    /// Translation (m).
    pub translation: [f64; 3],
}

/// Where an object's mask comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskSource {
    /// A binary mask image (any nonzero pixel), e.g. BOP `mask_visib/{im}_{gt}.png`.
    File(PathBuf),
    /// The pixels equal to `id` in an instance-id image (NOCS `_mask.png`).
    InstanceId { path: PathBuf, id: u16 },
    /// A COCO run-length encoding (uncompressed counts, column-major, starting with background).
    Rle {
        height: usize,
        width: usize,
        counts: Vec<u32>,
    },
    /// A filled `[x, y, w, h]` box (pixels), when a detector gives no mask.
    Bbox([f64; 4]),
}

impl MaskSource {
    /// Loads or builds the mask; `(width, height)` is the frame size (for RLE and boxes).
    pub fn load(&self, width: usize, height: usize) -> Result<Mask> {
        match self {
            MaskSource::File(p) => io::load_mask_sized(p, width, height),
            MaskSource::InstanceId { path, id } => io::load_mask_id_sized(path, *id, width, height),
            MaskSource::Rle {
                height: h,
                width: w,
                counts,
            } => {
                if (*w, *h) != (width, height) {
                    return Err(Error::ShapeMismatch {
                        message: format!("RLE mask is {w}x{h} but the frame is {width}x{height}"),
                    });
                }
                detections::rle_to_mask(*w, *h, counts)
            }
            MaskSource::Bbox([x, y, w, h]) => {
                // Clip in f64 first, so extreme values cannot overflow.
                let clip = |a: f64, n: usize| a.clamp(0.0, n as f64) as i64;
                let (x0, y0) = (clip(x.floor(), width), clip(y.floor(), height));
                let (x1, y1) = (clip((x + w).ceil(), width), clip((y + h).ceil(), height));
                Ok(Mask::from_bbox(width, height, x0, y0, x1 - x0, y1 - y0)
                    .with_source(format!("<bbox {x} {y} {w} {h}>")))
            }
        }
    }
}

/// One object of a frame, with whatever ground truth the dataset has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectRecord {
    /// Position of the object in the frame's list (BOP: the ground-truth index in `scene_gt.json`).
    pub index: usize,
    /// BOP `obj_id`; NOCS: the class id.
    pub obj_id: u64,
    /// NOCS instance id in `_mask.png` (BOP: none).
    pub inst_id: Option<u16>,
    /// Category name, where the dataset gives one (NOCS class, synthetic category).
    pub category: Option<String>,
    /// Model name (NOCS `_meta.txt`).
    pub model_name: Option<String>,
    /// Ground-truth pose.
    pub camera_from_object: Option<RigidPose>,
    /// Ground-truth full box extents (m): from `models_info.json` (BOP) or the sidecar (NOCS).
    pub size: Option<[f64; 3]>,
    /// NOCS mug handle visibility (sidecar), for the NOCS symmetric-class rule.
    pub handle_visible: Option<bool>,
    /// BOP `bbox_visib` `[x, y, w, h]`.
    pub bbox_visib: Option<[i64; 4]>,
    /// BOP `visib_fract`.
    pub visib_fract: Option<f64>,
    /// BOP `px_count_visib`.
    pub px_count_visib: Option<u64>,
    /// The object's mask.
    pub mask: MaskSource,
}

/// One frame of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// The layout the frame comes from.
    pub format: Format,
    /// Numeric scene id (BOP folder number; NOCS: the digits of the folder name).
    pub scene_id: u64,
    /// The scene folder's name.
    pub scene: String,
    /// Image id within the scene.
    pub im_id: u64,
    pub rgb_path: PathBuf,
    pub depth_path: PathBuf,
    /// Camera intrinsics and depth scale, when readable.
    pub camera: Option<CameraEntry>,
    /// The objects (ground truth; empty when the dataset has none).
    pub objects: Vec<ObjectRecord>,
    /// A problem with this frame's metadata (file, message); [`FrameRecord::load`] returns it.
    pub problem: Option<(PathBuf, String)>,
}

impl FrameRecord {
    /// Loads the RGB-D frame.
    pub fn load(&self) -> Result<Frame> {
        if let Some((path, message)) = &self.problem {
            return Err(Error::bad_file(path, message.clone()));
        }
        let cam = self
            .camera
            .ok_or_else(|| Error::bad_file(&self.rgb_path, "no camera entry for this frame"))?;
        let rgb = io::load_rgb(&self.rgb_path)?;
        let depth = if self.depth_path.extension().is_some_and(|e| e == "npy") {
            io::load_depth(&self.depth_path, cam.depth_scale)?
        } else {
            // NOCS CAMERA depth may be the 3-channel 8-bit encoding; BOP depth is 16-bit only.
            io::load_depth_png_with(
                &self.depth_path,
                cam.depth_scale,
                self.format == Format::Nocs,
            )?
        };
        Frame::new(rgb, depth, cam.intrinsics)
    }

    /// Loads the mask of object `index` (its position in [`FrameRecord::objects`]).
    pub fn load_mask(&self, index: usize, width: usize, height: usize) -> Result<Mask> {
        let obj = self.objects.get(index).ok_or_else(|| {
            Error::invalid(
                format!("object index for scene {} image {}", self.scene, self.im_id),
                format!("{index} (the frame has {} objects)", self.objects.len()),
            )
        })?;
        obj.mask.load(width, height)
    }
}

/// Per-object model information (BOP `models_info.json`, converted to metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    /// Diameter (m).
    pub diameter: Option<f64>,
    /// Box minimum corner (m).
    pub min: Option<[f64; 3]>,
    /// Box extents (m).
    pub size: Option<[f64; 3]>,
    /// Symmetries (BOP `symmetries_discrete` rotations, `symmetries_continuous` axes; the
    /// offsets are dropped, see [`Symmetry`]).
    pub symmetry: Symmetry,
    /// Category name (not BOP; our synthetic generator writes it).
    pub category: Option<String>,
}

/// A dataset opened from disk.
#[derive(Debug)]
pub struct Dataset {
    pub format: Format,
    pub root: PathBuf,
    /// Frames ordered by (scene id, scene name, image id).
    pub frames: Vec<FrameRecord>,
    /// Object models by `obj_id` (BOP `models_info.json`; empty when absent).
    pub models: BTreeMap<u64, ModelInfo>,
    /// Problems that made whole scenes unreadable (each names the file).
    pub problems: Vec<Error>,
}

impl Dataset {
    /// Opens a dataset in the given layout.
    pub fn open(root: impl AsRef<Path>, format: Format, options: &DatasetOptions) -> Result<Self> {
        match format {
            Format::Bop => bop::open(root.as_ref(), options),
            Format::Nocs => nocs::open(root.as_ref(), options),
        }
    }

    /// Number of objects over all frames.
    pub fn num_objects(&self) -> usize {
        self.frames.iter().map(|f| f.objects.len()).sum()
    }

    /// The frame with the given scene and image id.
    pub fn frame(&self, scene_id: u64, im_id: u64) -> Option<&FrameRecord> {
        self.frames
            .iter()
            .find(|f| f.scene_id == scene_id && f.im_id == im_id)
    }
}

// ----------------------------------------------------------------------------- shared helpers

pub(crate) fn read_json(path: &Path) -> Result<serde_json::Value> {
    let bytes = io::read_file(path)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::bad_file(path, format!("invalid JSON: {e}")))
}

/// A fixed-length list of numbers.
pub(crate) fn numbers<const N: usize>(
    v: Option<&serde_json::Value>,
    what: &str,
) -> std::result::Result<[f64; N], String> {
    let arr = v
        .and_then(|v| v.as_array())
        .ok_or_else(|| format!("{what} is missing or not a list"))?;
    if arr.len() != N {
        return Err(format!("{what} must have {N} numbers, found {}", arr.len()));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{what} has a non-number {x}"))?;
    }
    Ok(out)
}

pub(crate) fn rows(m: [f64; 9]) -> [[f64; 3]; 3] {
    [[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]]
}

/// The message of an error without its leading `path: ` (for [`FrameRecord::problem`]).
pub(crate) fn message_of(e: &Error, path: &Path) -> String {
    let s = e.to_string();
    s.strip_prefix(&format!("{}: ", path.display()))
        .map(str::to_string)
        .unwrap_or(s)
}

/// Digits in a folder name as a number (`"000012"` → 12, `"scene_3"` → 3); 0 if none.
pub(crate) fn digits_of(name: &str) -> u64 {
    let d: String = name.chars().filter(char::is_ascii_digit).collect();
    d.parse().unwrap_or(0)
}

/// Sorted subdirectories of `dir`.
pub(crate) fn subdirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    out.sort();
    Ok(out)
}
