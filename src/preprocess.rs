//! Preprocessing (paper §3.2, CONVENTIONS §2, in this fixed order): the valid points of a mask, the
//! sampling of `N` of them, their back-projection (CONVENTIONS §1), the square ROI crop resized to
//! `S × S` exactly as PyTorch's `F.interpolate(mode="bilinear", align_corners=False,
//! antialias=False)`, ImageNet normalisation, and the ROI scale `r`.
//!
//! # Point sampling (reproducible)
//! Valid points are the mask pixels with depth in `(0, max_depth]`, listed in row-major order
//! (`v` then `u`, as `torch.nonzero` lists them); the *point indices* index this list. With `M`
//! valid points and `N` wanted, drawn from the crate's ChaCha generator ([`crate::rng`]):
//! - `M ≥ N`: without replacement, a partial Fisher–Yates shuffle of `[0, M)`: for `i` in `0..N`,
//!   `j = i + below(M − i)`, swap entries `i` and `j`; the first `N` entries are the sample.
//! - `M < N`: with replacement, `N` draws `below(M)`.
//!
//! `below(n)` is [`crate::rng::below`] on 64-bit words (Lemire's multiply-and-reject).
//! Explicit indices can be supplied instead ([`preprocess_with_indices`], "replay", CONVENTIONS §9).

use crate::io::{Frame, FrameView, Mask, MaskView, RgbImage, RgbView};
use crate::rng::{Rng, Word};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Preprocessing parameters (CONVENTIONS §2 defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PreprocessConfig {
    /// Points sampled per object, `N`.
    pub num_points: usize,
    /// Largest valid depth (m).
    pub max_depth: f32,
    /// Fewest valid points accepted.
    pub min_points: usize,
    /// Side `S` of the resized square crop (px).
    pub image_size: usize,
    /// Per-channel mean subtracted after `/255` (ImageNet).
    pub mean: [f32; 3],
    /// Per-channel standard deviation divided by after the mean (ImageNet).
    pub std: [f32; 3],
}

/// Largest number of sampled points per object (the PointNet's ball query is quadratic in it).
pub const MAX_POINTS: usize = 16384;

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self {
            num_points: 1024,
            max_depth: 10.0,
            min_points: 32,
            image_size: 224,
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
        }
    }
}

impl PreprocessConfig {
    /// Checks that the values make sense.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config { message: m });
        if self.num_points == 0 || self.num_points > MAX_POINTS {
            return bad(format!(
                "preprocess.num_points must be in 1..={MAX_POINTS}, got {}",
                self.num_points
            ));
        }
        let max_side = crate::model::config::MAX_MODEL_IMAGE_SIZE;
        if self.image_size == 0 || self.image_size > max_side {
            return bad(format!(
                "preprocess.image_size must be in 1..={max_side}, got {}",
                self.image_size
            ));
        }
        if !(self.max_depth.is_finite() && self.max_depth > 0.0) {
            return bad(format!(
                "preprocess.max_depth = {} must be finite and positive",
                self.max_depth
            ));
        }
        if self.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || self.mean.iter().any(|m| !m.is_finite())
        {
            return bad("preprocess.mean must be finite and preprocess.std positive".into());
        }
        Ok(())
    }
}

/// The square region of interest: pixels `[x0, x0 + side) × [y0, y0 + side)` (may leave the image).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roi {
    pub x0: i64,
    pub y0: i64,
    pub side: usize,
}

impl Roi {
    /// The square around an inclusive bounding box `[xmin, xmax, ymin, ymax]` (CONVENTIONS §2.3):
    /// `side = max(w, h)`, `x0 = xmin − ⌊(side − w)/2⌋`, `y0 = ymin − ⌊(side − h)/2⌋`.
    pub fn from_bbox(bbox: [usize; 4]) -> Self {
        let [xmin, xmax, ymin, ymax] = bbox;
        let w = xmax.saturating_sub(xmin) + 1;
        let h = ymax.saturating_sub(ymin) + 1;
        let side = w.max(h);
        Self {
            x0: xmin as i64 - ((side - w) / 2) as i64,
            y0: ymin as i64 - ((side - h) / 2) as i64,
            side,
        }
    }

    /// The square around a mask's set pixels; an error if the mask is empty.
    pub fn from_mask(mask: &Mask) -> Result<Self> {
        Self::from_mask_view(&mask.view()?)
    }

    /// As [`Roi::from_mask`] for a borrowed mask.
    pub fn from_mask_view(mask: &MaskView<'_>) -> Result<Self> {
        mask.bbox()
            .map(Self::from_bbox)
            .ok_or_else(|| Error::invalid(format!("mask {}", mask.source()), "the mask is empty"))
    }
}

/// The result of preprocessing one object.
#[derive(Debug, Clone, PartialEq)]
pub struct Preprocessed {
    /// Normalised crop, CHW, `3 × S × S`.
    pub crop: Vec<f32>,
    /// Crop side `S` (px).
    pub image_size: usize,
    /// Sampled camera-frame points (m).
    pub points: Vec<[f32; 3]>,
    /// Pixel `(u, v)` of each sampled point.
    pub uv: Vec<[f32; 2]>,
    /// ROI top-left column (px; may be negative).
    pub x0: i64,
    /// ROI top-left row (px; may be negative).
    pub y0: i64,
    /// ROI side (px).
    pub side: usize,
    /// `r = max_i ‖p_i − c‖` over the sampled points, `c` their centroid (m).
    pub roi_scale: f32,
    /// Indices of the sampled points in the row-major list of valid points.
    pub point_indices: Vec<usize>,
    /// Number of valid points `M` the sample was drawn from.
    pub num_valid: usize,
}

/// The valid pixels `(u, v)` of a mask (depth in `(0, max_depth]`), in row-major order.
/// Errors: mask/frame size mismatch, empty mask, fewer than `cfg.min_points` valid points.
pub fn valid_pixels(frame: &Frame, mask: &Mask, cfg: &PreprocessConfig) -> Result<Vec<[u32; 2]>> {
    valid_pixels_view(&frame.view()?, &mask.view()?, cfg)
}

/// As [`valid_pixels`] for borrowed views.
pub fn valid_pixels_view(
    frame: &FrameView<'_>,
    mask: &MaskView<'_>,
    cfg: &PreprocessConfig,
) -> Result<Vec<[u32; 2]>> {
    frame.check_mask(mask)?;
    let depth = frame.depth();
    let mut out = Vec::new();
    let mut any = false;
    for v in 0..frame.height() {
        for u in 0..frame.width() {
            if mask.get(u, v) {
                any = true;
                let z = depth.metres_at(u, v);
                if z > 0.0 && z <= cfg.max_depth {
                    out.push([u as u32, v as u32]);
                }
            }
        }
    }
    if !any {
        return Err(Error::invalid(
            format!("mask {}", mask.source()),
            "the mask is empty",
        ));
    }
    if out.len() < cfg.min_points {
        return Err(Error::TooFew {
            what: "valid depth points in the mask (depth in (0, max_depth])",
            found: out.len(),
            needed: cfg.min_points,
        });
    }
    Ok(out)
}

/// Draws `n` indices into `[0, m)`: without replacement when `m ≥ n`, else with (module docs).
pub fn sample_indices<R: Rng + ?Sized>(rng: &mut R, m: usize, n: usize) -> Vec<usize> {
    if m == 0 {
        return Vec::new();
    }
    if m >= n {
        let mut a: Vec<usize> = (0..m).collect();
        for i in 0..n {
            let j = i + crate::rng::below(rng, m - i, Word::U64);
            a.swap(i, j);
        }
        a.truncate(n);
        a
    } else {
        (0..n)
            .map(|_| crate::rng::below(rng, m, Word::U64))
            .collect()
    }
}

/// Per output index: `(i0, i1, λ0, λ1)` as PyTorch's CPU `upsample_bilinear2d` computes them
/// with `align_corners=False` (all in `f32`): `scale = in/out`, `src = max(scale·(dst + 0.5) −
/// 0.5, 0)`, `i0 = min(⌊src⌋, in − 1)`, `i1 = i0 + (i0 < in − 1)`, `λ1 = clamp(src − i0, 0, 1)`,
/// `λ0 = 1 − λ1`; the identity when `in == out`.
pub fn bilinear_weights(input: usize, output: usize) -> Vec<(usize, usize, f32, f32)> {
    if input == output {
        return (0..output).map(|i| (i, i, 1.0, 0.0)).collect();
    }
    let scale = input as f32 / output as f32;
    (0..output)
        .map(|dst| {
            let src = scale * (dst as f32 + 0.5) - 0.5;
            let src = if src < 0.0 { 0.0 } else { src };
            let i0 = (src.floor() as usize).min(input - 1);
            let i1 = i0 + usize::from(i0 < input - 1);
            let l1 = (src - i0 as f32).clamp(0.0, 1.0);
            (i0, i1, 1.0 - l1, l1)
        })
        .collect()
}

/// Bilinear resize of `channels × in_h × in_w` values given by `at(c, y, x)` to
/// `channels × out_h × out_w` (CHW), combining as PyTorch does:
/// `h0·(w0·a + w1·b) + h1·(w0·c + w1·d)`.
pub fn resize_bilinear_with(
    channels: usize,
    in_h: usize,
    in_w: usize,
    out_h: usize,
    out_w: usize,
    at: impl Fn(usize, usize, usize) -> f32,
) -> Vec<f32> {
    let wy = bilinear_weights(in_h, out_h);
    let wx = bilinear_weights(in_w, out_w);
    let mut out = Vec::with_capacity(channels * out_h * out_w);
    for c in 0..channels {
        for &(y0, y1, h0, h1) in &wy {
            for &(x0, x1, w0, w1) in &wx {
                let top = w0 * at(c, y0, x0) + w1 * at(c, y0, x1);
                let bottom = w0 * at(c, y1, x0) + w1 * at(c, y1, x1);
                out.push(h0 * top + h1 * bottom);
            }
        }
    }
    out
}

/// Bilinear resize of a CHW buffer (see [`resize_bilinear_with`]).
pub fn resize_bilinear(
    src: &[f32],
    channels: usize,
    in_h: usize,
    in_w: usize,
    out_h: usize,
    out_w: usize,
) -> Result<Vec<f32>> {
    if src.len() != channels * in_h * in_w || in_h == 0 || in_w == 0 {
        return Err(Error::ShapeMismatch {
            message: format!(
                "resize input has {} values, {channels}x{in_h}x{in_w} expected",
                src.len()
            ),
        });
    }
    Ok(resize_bilinear_with(
        channels,
        in_h,
        in_w,
        out_h,
        out_w,
        |c, y, x| src[(c * in_h + y) * in_w + x],
    ))
}

/// The ROI crop of CONVENTIONS §2.3, before normalisation: the `side × side` square at (`x0`, `y0`) of
/// the RGB image as floats 0..255, zero outside the image and outside the mask, resized to
/// `size × size` (CHW).
/// Errors: a buffer whose length does not match its size, or a mask of another size.
pub fn crop_resized(rgb: &RgbImage, mask: &Mask, roi: Roi, size: usize) -> Result<Vec<f32>> {
    let (rgb, mask) = (rgb.view()?, mask.view()?);
    check_same_size(&rgb, &mask)?;
    Ok(crop_resized_view(&rgb, &mask, roi, size))
}

/// As [`crop_resized`] for borrowed views of the same size.
pub fn crop_resized_view(
    rgb: &RgbView<'_>,
    mask: &MaskView<'_>,
    roi: Roi,
    size: usize,
) -> Vec<f32> {
    let (w, h) = (rgb.width() as i64, rgb.height() as i64);
    resize_bilinear_with(3, roi.side, roi.side, size, size, |c, y, x| {
        let (u, v) = (roi.x0 + x as i64, roi.y0 + y as i64);
        if u < 0 || v < 0 || u >= w || v >= h {
            return 0.0;
        }
        let (u, v) = (u as usize, v as usize);
        if mask.get(u, v) {
            rgb.at(u, v, c) as f32
        } else {
            0.0
        }
    })
}

fn check_same_size(rgb: &RgbView<'_>, mask: &MaskView<'_>) -> Result<()> {
    if (mask.width(), mask.height()) != (rgb.width(), rgb.height()) {
        return Err(Error::ShapeMismatch {
            message: format!(
                "mask {} is {}x{} but RGB {} is {}x{}",
                mask.source(),
                mask.width(),
                mask.height(),
                rgb.source(),
                rgb.width(),
                rgb.height()
            ),
        });
    }
    Ok(())
}

/// The normalised ROI crop (CHW, `3 × S × S`) and its square for a mask (CONVENTIONS §2.3):
/// [`crop_resized`], then `/255`, minus mean, over std per channel.
pub fn roi_crop(rgb: &RgbImage, mask: &Mask, cfg: &PreprocessConfig) -> Result<(Vec<f32>, Roi)> {
    roi_crop_view(&rgb.view()?, &mask.view()?, cfg)
}

/// As [`roi_crop`] for borrowed views.
pub fn roi_crop_view(
    rgb: &RgbView<'_>,
    mask: &MaskView<'_>,
    cfg: &PreprocessConfig,
) -> Result<(Vec<f32>, Roi)> {
    cfg.validate()?;
    check_same_size(rgb, mask)?;
    let roi = Roi::from_mask_view(mask)?;
    let mut crop = crop_resized_view(rgb, mask, roi, cfg.image_size);
    normalize(&mut crop, cfg);
    Ok((crop, roi))
}

/// `/255`, then ImageNet mean/std per channel, in place on a CHW buffer.
pub fn normalize(chw: &mut [f32], cfg: &PreprocessConfig) {
    let plane = cfg.image_size * cfg.image_size;
    for (c, ch) in chw.chunks_mut(plane).enumerate().take(3) {
        let (m, s) = (cfg.mean[c], cfg.std[c]);
        for x in ch {
            *x = (*x / 255.0 - m) / s;
        }
    }
}

/// `r = max_i ‖p_i − c‖`, `c` the centroid (accumulated in f64); 0 for no points.
pub fn roi_scale(points: &[[f32; 3]]) -> f32 {
    if points.is_empty() {
        return 0.0;
    }
    let mut c = [0.0f64; 3];
    for p in points {
        for k in 0..3 {
            c[k] += p[k] as f64;
        }
    }
    let n = points.len() as f64;
    let c = c.map(|x| x / n);
    points
        .iter()
        .map(|p| {
            (0..3)
                .map(|k| (p[k] as f64 - c[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0f64, f64::max) as f32
}

/// Preprocesses one object (CONVENTIONS §2), drawing the point sample from `rng` (module docs).
pub fn preprocess<R: Rng + ?Sized>(
    frame: &Frame,
    mask: &Mask,
    cfg: &PreprocessConfig,
    rng: &mut R,
) -> Result<Preprocessed> {
    preprocess_view(&frame.view()?, &mask.view()?, cfg, rng)
}

/// As [`preprocess`] for borrowed views.
pub fn preprocess_view<R: Rng + ?Sized>(
    frame: &FrameView<'_>,
    mask: &MaskView<'_>,
    cfg: &PreprocessConfig,
    rng: &mut R,
) -> Result<Preprocessed> {
    cfg.validate()?;
    let valid = valid_pixels_view(frame, mask, cfg)?;
    let indices = sample_indices(rng, valid.len(), cfg.num_points);
    finish(frame, mask, cfg, &valid, indices)
}

/// Preprocesses one object with explicit point indices (replay, CONVENTIONS §9): each index points into
/// the row-major list of valid points and must be below its length.
pub fn preprocess_with_indices(
    frame: &Frame,
    mask: &Mask,
    cfg: &PreprocessConfig,
    indices: &[usize],
) -> Result<Preprocessed> {
    preprocess_view_with_indices(&frame.view()?, &mask.view()?, cfg, indices)
}

/// As [`preprocess_with_indices`] for borrowed views.
pub fn preprocess_view_with_indices(
    frame: &FrameView<'_>,
    mask: &MaskView<'_>,
    cfg: &PreprocessConfig,
    indices: &[usize],
) -> Result<Preprocessed> {
    cfg.validate()?;
    let valid = valid_pixels_view(frame, mask, cfg)?;
    if indices.is_empty() {
        return Err(Error::invalid("point indices", "no indices given"));
    }
    if let Some(&bad) = indices.iter().find(|&&i| i >= valid.len()) {
        return Err(Error::invalid(
            "point indices",
            format!(
                "index {bad} is out of range: mask {} has {} valid points",
                mask.source(),
                valid.len()
            ),
        ));
    }
    finish(frame, mask, cfg, &valid, indices.to_vec())
}

fn finish(
    frame: &FrameView<'_>,
    mask: &MaskView<'_>,
    cfg: &PreprocessConfig,
    valid: &[[u32; 2]],
    indices: Vec<usize>,
) -> Result<Preprocessed> {
    let k = frame.intrinsics();
    let mut points = Vec::with_capacity(indices.len());
    let mut uv = Vec::with_capacity(indices.len());
    for &i in &indices {
        let [u, v] = valid[i];
        let z = frame.depth().metres_at(u as usize, v as usize);
        points.push(k.back_project(u as f64, v as f64, z));
        uv.push([u as f32, v as f32]);
    }
    let (crop, roi) = roi_crop_view(frame.rgb(), mask, cfg)?;
    Ok(Preprocessed {
        crop,
        image_size: cfg.image_size,
        roi_scale: roi_scale(&points),
        points,
        uv,
        x0: roi.x0,
        y0: roi.y0,
        side: roi.side,
        point_indices: indices,
        num_valid: valid.len(),
    })
}
