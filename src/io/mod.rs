//! Input loading (CONVENTIONS §1): RGB images, depth maps, instance masks and
//! camera intrinsics, from files or from in-memory buffers, validated into a [`Frame`].
//!
//! - RGB: PNG or JPEG, 8-bit (grey and RGBA are converted; 16-bit PNG is reduced to 8 bits) →
//!   [`RgbImage`] (H×W×3 `u8`, row-major).
//! - Depth: 16-bit PNG with a BOP depth scale (millimetres per unit; 0 and 65535 mean "no
//!   reading"), or a `.npy` array (`<f4`/`<f8` in metres, `<u2` in depth units) → [`DepthMap`]
//!   (`f32` metres, 0 = no reading). CONVENTIONS §1.
//! - Masks: any-nonzero PNG (0/255 or any value), or an instance-id PNG with one id → [`Mask`].
//! - Intrinsics: JSON with `fx, fy, cx, cy`, a 3×3 `K`/`cam_K` (row-major 9-list or nested), or one
//!   entry of a BOP `scene_camera.json` selected by image id → [`Intrinsics`], [`CameraEntry`].
//!
//! Every error names the file it concerns, or `<buffer>` for in-memory input.

mod atomic;
mod image;
mod intrinsics;
pub mod npy;
pub mod sha256;
mod view;

pub use self::atomic::{check_output_paths, write_atomic, write_atomic_with};
pub use self::image::{
    MAX_FILE_BYTES, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, decode_depth_png, decode_mask,
    decode_mask_id, decode_rgb, image_size, load_depth, load_depth_png, load_depth_png_with,
    load_depth_units, load_mask, load_mask_id, load_mask_id_sized, load_mask_sized, load_rgb,
    read_file,
};
pub use self::intrinsics::{
    CameraEntry, load_intrinsics, load_scene_camera, parse_camera_entry, parse_intrinsics,
    parse_scene_camera,
};
pub use self::view::{DepthView, FrameView, IdPixel, MaskView, RgbView};

use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Name used in errors for input that came from memory rather than from a file.
pub const BUFFER: &str = "<buffer>";

/// An 8-bit RGB image, H×W×3, row-major (`data[(v·width + u)·3 + c]`).
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
    /// Where the image came from (a path, or [`BUFFER`]); used in error messages.
    pub source: String,
}

impl RgbImage {
    /// Wraps raw H×W×3 bytes; the length must be `width·height·3`.
    pub fn from_raw(width: usize, height: usize, data: Vec<u8>) -> Result<Self> {
        if data.len() != width * height * 3 {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "RGB buffer has {} bytes, {width}x{height}x3 needs {}",
                    data.len(),
                    width * height * 3
                ),
            });
        }
        Ok(Self {
            width,
            height,
            data,
            source: BUFFER.to_string(),
        })
    }

    /// The pixel at column `u`, row `v`.
    pub fn pixel(&self, u: usize, v: usize) -> [u8; 3] {
        let i = (v * self.width + u) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// A depth map in metres, H×W row-major; 0 (or any non-finite value) means "no reading".
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
    /// Where the depth came from (a path, or [`BUFFER`]); used in error messages.
    pub source: String,
}

impl DepthMap {
    /// Wraps raw depth in metres; the length must be `width·height`.
    pub fn from_raw(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != width * height {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "depth buffer has {} values, {width}x{height} needs {}",
                    data.len(),
                    width * height
                ),
            });
        }
        Ok(Self {
            width,
            height,
            data,
            source: BUFFER.to_string(),
        })
    }

    /// Depth (m) at column `u`, row `v`.
    pub fn at(&self, u: usize, v: usize) -> f32 {
        self.data[v * self.width + u]
    }
}

/// A binary instance mask, H×W row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
    /// Where the mask came from (a path, `path#id`, or [`BUFFER`]); used in error messages.
    pub source: String,
}

impl Mask {
    /// Wraps raw mask values; the length must be `width·height`.
    pub fn from_raw(width: usize, height: usize, data: Vec<bool>) -> Result<Self> {
        if data.len() != width * height {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "mask buffer has {} values, {width}x{height} needs {}",
                    data.len(),
                    width * height
                ),
            });
        }
        Ok(Self {
            width,
            height,
            data,
            source: BUFFER.to_string(),
        })
    }

    /// A mask that is set inside the box `[x, x + w) × [y, y + h)` (clipped to the image).
    pub fn from_bbox(width: usize, height: usize, x: i64, y: i64, w: i64, h: i64) -> Self {
        let mut data = vec![false; width * height];
        let x1 = (x.saturating_add(w)).clamp(0, width as i64) as usize;
        let y1 = (y.saturating_add(h)).clamp(0, height as i64) as usize;
        let x0 = (x.clamp(0, width as i64) as usize).min(x1);
        let y0 = y.clamp(0, height as i64) as usize;
        for v in y0..y1 {
            data[v * width + x0..v * width + x1].fill(true);
        }
        Self {
            width,
            height,
            data,
            source: BUFFER.to_string(),
        }
    }

    /// Whether pixel (u, v) is in the mask.
    pub fn get(&self, u: usize, v: usize) -> bool {
        self.data[v * self.width + u]
    }

    /// Number of set pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Inclusive bounding box `[xmin, xmax] × [ymin, ymax]` of the set pixels, `None` if empty.
    pub fn bbox(&self) -> Option<[usize; 4]> {
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (usize::MAX, 0, usize::MAX, 0);
        for v in 0..self.height {
            let row = &self.data[v * self.width..(v + 1) * self.width];
            if let (Some(a), Some(b)) = (row.iter().position(|&x| x), row.iter().rposition(|&x| x))
            {
                xmin = xmin.min(a);
                xmax = xmax.max(b);
                ymin = ymin.min(v);
                ymax = v;
            }
        }
        (xmin != usize::MAX).then_some([xmin, xmax, ymin, ymax])
    }

    /// Sets the mask's source name (for error messages).
    pub fn with_source(mut self, source: impl Into<String>) -> Self {
        self.source = source.into();
        self
    }
}

/// Plausible focal lengths, as multiples of the image's longer side: 0.05 (a fisheye's 170°) to
/// 100 (a 0.6° telephoto).
pub const PLAUSIBLE_FOCAL: (f64, f64) = (0.05, 100.0);

/// Plausible median object depth, metres: 1 cm to 100 m.
pub const PLAUSIBLE_DEPTH_M: (f64, f64) = (0.01, 100.0);

/// Pinhole intrinsics in pixels (OpenCV convention, CONVENTIONS §1): `u = fx X/Z + cx`, `v = fy Y/Z + cy`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Builds and validates intrinsics (finite, `fx, fy > 0`).
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self> {
        let k = Self { fx, fy, cx, cy };
        k.validate(BUFFER)?;
        Ok(k)
    }

    /// Checks that every value is finite and the focal lengths are positive; `source` names the
    /// file in the error.
    pub fn validate(&self, source: &str) -> Result<()> {
        for (name, v) in [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
        ] {
            if !v.is_finite() {
                return Err(Error::invalid(
                    format!("intrinsics {source}"),
                    format!("{name} = {v} is not finite"),
                ));
            }
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if v <= 0.0 {
                return Err(Error::invalid(
                    format!("intrinsics {source}"),
                    format!("{name} = {v} must be positive"),
                ));
            }
        }
        Ok(())
    }

    /// Checks that the intrinsics are plausible for a `width`×`height` image: the principal point
    /// within half an image of the image (`cx ∈ [−w/2, 3w/2]`, `cy ∈ [−h/2, 3h/2]`) and the focal
    /// lengths within [`PLAUSIBLE_FOCAL`] times the longer side. `source` names the file.
    pub fn check_plausible(&self, width: usize, height: usize, source: &str) -> Result<()> {
        self.validate(source)?;
        let (w, h) = (width as f64, height as f64);
        let what = || format!("intrinsics for {source} ({width}x{height})");
        for (name, c, n) in [("cx", self.cx, w), ("cy", self.cy, h)] {
            if !(-0.5 * n..=1.5 * n).contains(&c) {
                return Err(Error::Implausible {
                    what: what(),
                    message: format!(
                        "principal point {name} = {c} px is far outside the image [0, {n}]"
                    ),
                });
            }
        }
        let side = w.max(h);
        let (lo, hi) = PLAUSIBLE_FOCAL;
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(lo * side..=hi * side).contains(&f) {
                return Err(Error::Implausible {
                    what: what(),
                    message: format!(
                        "focal length {name} = {f} px is absurd for a {side} px wide image \
                         (plausible: {} to {} px)",
                        lo * side,
                        hi * side
                    ),
                });
            }
        }
        Ok(())
    }

    /// The 3×3 camera matrix, row-major.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Back-projects pixel (u, v) at depth `z` (m) into the camera frame (CONVENTIONS §1):
    /// `X = (u − cx)·z / fx`, `Y = (v − cy)·z / fy`, `Z = z`, computed in f64 and rounded to f32
    /// (as the PyTorch reference does).
    pub fn back_project(&self, u: f64, v: f64, z: f32) -> [f32; 3] {
        let z = z as f64;
        [
            ((u - self.cx) * z / self.fx) as f32,
            ((v - self.cy) * z / self.fy) as f32,
            z as f32,
        ]
    }

    /// Projects a camera-frame point (m) to pixel coordinates; `None` when `Z ≤ 0`.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 0.0).then(|| {
            [
                self.fx * p[0] / p[2] + self.cx,
                self.fy * p[1] / p[2] + self.cy,
            ]
        })
    }

    /// The NOCS REAL275 camera (640×480).
    pub fn nocs_real() -> Self {
        Self {
            fx: 591.0125,
            fy: 590.16775,
            cx: 322.525,
            cy: 244.11084,
        }
    }

    /// The NOCS CAMERA (synthetic) camera (640×480).
    pub fn nocs_camera() -> Self {
        Self {
            fx: 577.5,
            fy: 577.5,
            cx: 319.5,
            cy: 239.5,
        }
    }
}

/// One RGB-D frame: colour, metric depth of the same size, and the intrinsics.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub rgb: RgbImage,
    pub depth: DepthMap,
    pub intrinsics: Intrinsics,
    /// The depth is a prediction (e.g. a monocular metric-depth network), not a sensor reading.
    pub depth_predicted: bool,
}

impl Frame {
    /// Builds a frame, checking that RGB and depth have the same size and the intrinsics are valid.
    pub fn new(rgb: RgbImage, depth: DepthMap, intrinsics: Intrinsics) -> Result<Self> {
        let frame = Self {
            rgb,
            depth,
            intrinsics,
            depth_predicted: false,
        };
        frame.validate()?;
        Ok(frame)
    }

    /// Loads a frame from files: an RGB image, a depth map (`.png` with `depth_scale` mm per unit,
    /// or `.npy`) and an intrinsics JSON (see [`load_intrinsics`]; `image_id` selects a BOP
    /// `scene_camera.json` entry).
    pub fn load(
        rgb: impl AsRef<std::path::Path>,
        depth: impl AsRef<std::path::Path>,
        depth_scale: f64,
        intrinsics: impl AsRef<std::path::Path>,
        image_id: Option<u64>,
    ) -> Result<Self> {
        let rgb = load_rgb(rgb)?;
        let what = format!("the RGB image {}", rgb.source);
        let depth = self::image::load_depth_sized(
            depth.as_ref(),
            depth_scale,
            Some((rgb.width, rgb.height, &what)),
        )?;
        let intrinsics = load_intrinsics(intrinsics, image_id)?;
        Self::new(rgb, depth, intrinsics)
    }

    /// Marks the depth as predicted.
    pub fn with_depth_predicted(mut self, predicted: bool) -> Self {
        self.depth_predicted = predicted;
        self
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.rgb.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.rgb.height
    }

    /// Checks sizes and intrinsics.
    pub fn validate(&self) -> Result<()> {
        if self.rgb.data.len() != self.rgb.width * self.rgb.height * 3 {
            return Err(Error::ShapeMismatch {
                message: format!("RGB {} has a buffer of the wrong length", self.rgb.source),
            });
        }
        if self.depth.data.len() != self.depth.width * self.depth.height {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "depth {} has a buffer of the wrong length",
                    self.depth.source
                ),
            });
        }
        if (self.rgb.width, self.rgb.height) != (self.depth.width, self.depth.height) {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "RGB {} is {}x{} but depth {} is {}x{}",
                    self.rgb.source,
                    self.rgb.width,
                    self.rgb.height,
                    self.depth.source,
                    self.depth.width,
                    self.depth.height
                ),
            });
        }
        self.intrinsics.validate("of the frame")
    }

    /// Checks that the intrinsics are plausible for the image size (see
    /// [`Intrinsics::check_plausible`]).
    pub fn check_plausible(&self) -> Result<()> {
        self.intrinsics
            .check_plausible(self.width(), self.height(), &self.rgb.source)
    }

    /// Checks that the median valid depth inside `mask` lies in [`PLAUSIBLE_DEPTH_M`] (a wrong
    /// depth scale puts objects micrometres or kilometres away). A mask without valid depth passes
    /// (the estimator reports it).
    pub fn check_depth_plausible(&self, mask: &Mask) -> Result<()> {
        self.check_mask(mask)?;
        let mut d: Vec<f32> = self
            .depth
            .data
            .iter()
            .zip(&mask.data)
            .filter(|&(&z, &m)| m && z.is_finite() && z > 0.0)
            .map(|(&z, _)| z)
            .collect();
        if d.is_empty() {
            return Ok(());
        }
        let mid = d.len() / 2;
        let (_, &mut median, _) = d.select_nth_unstable_by(mid, f32::total_cmp);
        let (lo, hi) = PLAUSIBLE_DEPTH_M;
        if !(lo..=hi).contains(&f64::from(median)) {
            return Err(Error::Implausible {
                what: format!("depth {} inside mask {}", self.depth.source, mask.source),
                message: format!(
                    "the median valid depth is {median} m, outside {lo}–{hi} m; check the depth \
                     scale (--depth-scale, millimetres per PNG unit)"
                ),
            });
        }
        Ok(())
    }

    /// Checks that a mask has the frame's size.
    pub fn check_mask(&self, mask: &Mask) -> Result<()> {
        if (mask.width, mask.height) != (self.width(), self.height())
            || mask.data.len() != mask.width * mask.height
        {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "mask {} is {}x{} but RGB {} is {}x{}",
                    mask.source,
                    mask.width,
                    mask.height,
                    self.rgb.source,
                    self.width(),
                    self.height()
                ),
            });
        }
        Ok(())
    }
}
