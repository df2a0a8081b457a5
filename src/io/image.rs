//! Image decoding: RGB, 16-bit depth PNG and masks (CONVENTIONS §1), from files or buffers.

use super::{BUFFER, DepthMap, Mask, RgbImage};
use crate::{Error, Result};
use image::DynamicImage;
use std::path::Path;

/// Largest width or height of an image the crate decodes (pixels).
pub const MAX_IMAGE_SIDE: usize = 16384;
/// Largest image area the crate decodes (pixels): 40 megapixels.
pub const MAX_IMAGE_PIXELS: usize = 40_000_000;
/// Largest input file the crate reads into memory (bytes): 1 GiB.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// Reads a whole file, mapping failures to [`Error::Io`] with the path. A folder, or a file over
/// [`MAX_FILE_BYTES`], is refused before anything is read.
pub fn read_file(path: impl AsRef<Path>) -> Result<Vec<u8>> {
    let path = path.as_ref();
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(Error::bad_file(path, "is a folder, not a file"));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(Error::bad_file(
            path,
            format!(
                "is {} bytes, over the {MAX_FILE_BYTES}-byte limit for an input file",
                meta.len()
            ),
        ));
    }
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

fn source_of(path: &Path) -> String {
    path.display().to_string()
}

/// A reader over PNG or JPEG bytes (other formats refused); `source` names the file in errors.
fn reader_of<'a>(
    bytes: &'a [u8],
    source: &str,
) -> Result<image::ImageReader<std::io::Cursor<&'a [u8]>>> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::bad_file(source, format!("cannot read image: {e}")))?;
    match reader.format() {
        Some(image::ImageFormat::Png | image::ImageFormat::Jpeg) => Ok(reader),
        Some(f) => Err(Error::bad_file(
            source,
            format!("unsupported image format {f:?} (expected PNG or JPEG)"),
        )),
        None => Err(Error::bad_file(
            source,
            "not a PNG or JPEG image (unrecognised header)",
        )),
    }
}

/// Width and height from the image header alone (nothing is decoded), checked against
/// [`MAX_IMAGE_SIDE`] and [`MAX_IMAGE_PIXELS`] and, when given, against the `expected` size
/// (`what` names that size, e.g. "the RGB image a.png").
pub(crate) fn checked_dimensions(
    bytes: &[u8],
    source: &str,
    expected: Option<(usize, usize, &str)>,
) -> Result<(usize, usize)> {
    let (w, h) = reader_of(bytes, source)?
        .into_dimensions()
        .map_err(|e| Error::bad_file(source, format!("corrupt image header: {e}")))?;
    let (w, h) = (w as usize, h as usize);
    if w == 0 || h == 0 {
        return Err(Error::bad_file(source, "image has zero size"));
    }
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE || w * h > MAX_IMAGE_PIXELS {
        return Err(Error::bad_file(
            source,
            format!(
                "image is {w}x{h}, over the limit of {MAX_IMAGE_SIDE} pixels a side and {} megapixels",
                MAX_IMAGE_PIXELS / 1_000_000
            ),
        ));
    }
    if let Some((ew, eh, what)) = expected
        && (w, h) != (ew, eh)
    {
        return Err(Error::ShapeMismatch {
            message: format!("{source} is {w}x{h} but {what} is {ew}x{eh}"),
        });
    }
    Ok((w, h))
}

/// Width and height of a PNG or JPEG file, read from its header (nothing is decoded).
pub fn image_size(path: impl AsRef<Path>) -> Result<(usize, usize)> {
    let path = path.as_ref();
    checked_dimensions(&read_file(path)?, &source_of(path), None)
}

/// Decodes PNG or JPEG bytes; `source` names the file in errors. The size is read from the header
/// and checked (see [`checked_dimensions`]) before anything is decoded.
pub(crate) fn decode_image(
    bytes: &[u8],
    source: &str,
    expected: Option<(usize, usize, &str)>,
) -> Result<DynamicImage> {
    let (w, h) = checked_dimensions(bytes, source, expected)?;
    let mut reader = reader_of(bytes, source)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(w as u32);
    limits.max_image_height = Some(h as u32);
    // 16-bit RGBA is the largest layout decoded: 8 bytes per pixel, plus slack for the decoder.
    limits.max_alloc = Some((w * h * 8 + (1 << 20)) as u64);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| Error::bad_file(source, format!("corrupt image: {e}")))?;
    if img.width() == 0 || img.height() == 0 {
        return Err(Error::bad_file(source, "image has zero size"));
    }
    Ok(img)
}

// ------------------------------------------------------------------------------------------- RGB

pub(crate) fn decode_rgb_named(bytes: &[u8], source: &str) -> Result<RgbImage> {
    let img = decode_image(bytes, source, None)?;
    if matches!(
        img,
        DynamicImage::ImageLuma16(_) | DynamicImage::ImageLumaA16(_)
    ) {
        return Err(Error::bad_file(
            source,
            "is a 16-bit single-channel image (a depth map?), not an 8-bit RGB or grey image",
        ));
    }
    let rgb = img.into_rgb8();
    Ok(RgbImage {
        width: rgb.width() as usize,
        height: rgb.height() as usize,
        data: rgb.into_raw(),
        source: source.to_string(),
    })
}

/// Decodes an 8-bit RGB image (PNG or JPEG) from memory. Grey and RGBA are converted to RGB
/// (alpha dropped); 16-bit colour PNG is reduced to 8 bits; a 16-bit single-channel PNG (a depth
/// map given as RGB) is refused.
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbImage> {
    decode_rgb_named(bytes, BUFFER)
}

/// Loads an RGB image (PNG or JPEG) from a file; see [`decode_rgb`].
pub fn load_rgb(path: impl AsRef<Path>) -> Result<RgbImage> {
    let path = path.as_ref();
    decode_rgb_named(&read_file(path)?, &source_of(path))
}

// ----------------------------------------------------------------------------------------- depth

/// Checks a BOP depth scale (millimetres per unit): finite and positive.
pub(crate) fn check_depth_scale(depth_scale: f64, source: &str) -> Result<()> {
    if !depth_scale.is_finite() || depth_scale <= 0.0 {
        return Err(Error::invalid(
            format!("depth scale for {source}"),
            format!("{depth_scale} must be finite and positive (millimetres per unit)"),
        ));
    }
    Ok(())
}

/// Converts raw depth units to metres: 0 and 65535 → 0 (no reading), else `v · scale / 1000`.
pub(crate) fn units_to_metres(raw: impl Iterator<Item = u16>, depth_scale: f64) -> Vec<f32> {
    let k = (depth_scale / 1000.0) as f32;
    raw.map(|v| units_to_metres_k(v, k)).collect()
}

/// One raw depth value in metres, `k` = metres per unit as `f32`: 0 and 65535 → 0.
#[inline]
pub(crate) fn units_to_metres_k(v: u16, k: f32) -> f32 {
    if v == 0 || v == u16::MAX {
        0.0
    } else {
        v as f32 * k
    }
}

/// Decodes a depth PNG. `allow_rgb` accepts the NOCS CAMERA 3-channel 8-bit encoding
/// (`value = G·256 + B`).
pub(crate) fn decode_depth_png_named(
    bytes: &[u8],
    depth_scale: f64,
    source: &str,
    allow_rgb: bool,
    expected: Option<(usize, usize, &str)>,
) -> Result<DepthMap> {
    check_depth_scale(depth_scale, source)?;
    let img = decode_image(bytes, source, expected)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = match img {
        DynamicImage::ImageLuma16(g) => units_to_metres(g.into_raw().into_iter(), depth_scale),
        DynamicImage::ImageRgb8(c) if allow_rgb => units_to_metres(
            c.into_raw()
                .chunks_exact(3)
                .map(|p| (p[1] as u16) << 8 | p[2] as u16),
            depth_scale,
        ),
        other => {
            return Err(Error::bad_file(
                source,
                format!(
                    "depth PNG must be 16-bit single-channel, found {:?}",
                    other.color()
                ),
            ));
        }
    };
    Ok(DepthMap {
        width: w,
        height: h,
        data,
        source: source.to_string(),
    })
}

/// Decodes a 16-bit depth PNG from memory; `depth_scale` is millimetres per unit (BOP
/// `depth_scale`, 1.0 for plain millimetres). 0 and 65535 become 0 ("no reading").
pub fn decode_depth_png(bytes: &[u8], depth_scale: f64) -> Result<DepthMap> {
    decode_depth_png_named(bytes, depth_scale, BUFFER, false, None)
}

/// Loads a 16-bit depth PNG; see [`decode_depth_png`].
pub fn load_depth_png(path: impl AsRef<Path>, depth_scale: f64) -> Result<DepthMap> {
    let path = path.as_ref();
    decode_depth_png_named(
        &read_file(path)?,
        depth_scale,
        &source_of(path),
        false,
        None,
    )
}

/// Loads a 16-bit single-channel depth PNG as raw units: `(width, height, values)`, row-major,
/// no scaling (for callers that hand the engine a `u16` buffer, [`super::DepthView::units`]).
pub fn load_depth_units(path: impl AsRef<Path>) -> Result<(usize, usize, Vec<u16>)> {
    let path = path.as_ref();
    let source = source_of(path);
    match decode_image(&read_file(path)?, &source, None)? {
        DynamicImage::ImageLuma16(g) => Ok((g.width() as usize, g.height() as usize, g.into_raw())),
        other => Err(Error::bad_file(
            source,
            format!(
                "depth PNG must be 16-bit single-channel, found {:?}",
                other.color()
            ),
        )),
    }
}

/// Loads a depth PNG; with `allow_nocs_rgb` also the NOCS CAMERA 3-channel 8-bit encoding
/// (`value = G·256 + B`).
pub fn load_depth_png_with(
    path: impl AsRef<Path>,
    depth_scale: f64,
    allow_nocs_rgb: bool,
) -> Result<DepthMap> {
    let path = path.as_ref();
    decode_depth_png_named(
        &read_file(path)?,
        depth_scale,
        &source_of(path),
        allow_nocs_rgb,
        None,
    )
}

/// Loads a depth map by extension: `.npy` (see [`super::npy::decode_depth_npy`]; `depth_scale`
/// applies to `<u2` arrays only) or a 16-bit PNG.
pub fn load_depth(path: impl AsRef<Path>, depth_scale: f64) -> Result<DepthMap> {
    load_depth_sized(path.as_ref(), depth_scale, None)
}

/// [`load_depth`], with a PNG's header checked against `expected` before decoding.
pub(crate) fn load_depth_sized(
    path: &Path,
    depth_scale: f64,
    expected: Option<(usize, usize, &str)>,
) -> Result<DepthMap> {
    let is_npy = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    let bytes = read_file(path)?;
    if is_npy {
        super::npy::decode_depth_npy_named(&bytes, depth_scale, &source_of(path))
    } else {
        decode_depth_png_named(&bytes, depth_scale, &source_of(path), false, expected)
    }
}

// ----------------------------------------------------------------------------------------- masks

/// Per-pixel integer values of a mask image: single channel 8/16-bit as is; multi-channel as the
/// maximum over colour channels (alpha ignored).
fn mask_values(img: DynamicImage, source: &str) -> Result<(usize, usize, Vec<u16>, bool)> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (vals, single) = match img {
        DynamicImage::ImageLuma8(g) => (g.into_raw().into_iter().map(u16::from).collect(), true),
        DynamicImage::ImageLuma16(g) => (g.into_raw(), true),
        DynamicImage::ImageLumaA8(g) => (
            g.into_raw().chunks_exact(2).map(|p| p[0] as u16).collect(),
            true,
        ),
        DynamicImage::ImageLumaA16(g) => {
            (g.into_raw().chunks_exact(2).map(|p| p[0]).collect(), true)
        }
        DynamicImage::ImageRgb8(c) => (
            c.into_raw()
                .chunks_exact(3)
                .map(|p| p[0].max(p[1]).max(p[2]) as u16)
                .collect(),
            false,
        ),
        DynamicImage::ImageRgba8(c) => (
            c.into_raw()
                .chunks_exact(4)
                .map(|p| p[0].max(p[1]).max(p[2]) as u16)
                .collect(),
            false,
        ),
        other => {
            let c = other.into_rgb16();
            (
                c.into_raw()
                    .chunks_exact(3)
                    .map(|p| p[0].max(p[1]).max(p[2]))
                    .collect(),
                false,
            )
        }
    };
    if vals.len() != w * h {
        return Err(Error::bad_file(
            source,
            "mask image has an inconsistent size",
        ));
    }
    Ok((w, h, vals, single))
}

pub(crate) fn decode_mask_named(
    bytes: &[u8],
    source: &str,
    expected: Option<(usize, usize, &str)>,
) -> Result<Mask> {
    let (w, h, vals, _) = mask_values(decode_image(bytes, source, expected)?, source)?;
    Ok(Mask {
        width: w,
        height: h,
        data: vals.into_iter().map(|v| v != 0).collect(),
        source: source.to_string(),
    })
}

pub(crate) fn decode_mask_id_named(
    bytes: &[u8],
    id: u16,
    source: &str,
    expected: Option<(usize, usize, &str)>,
) -> Result<Mask> {
    let (w, h, vals, single) = mask_values(decode_image(bytes, source, expected)?, source)?;
    if !single {
        return Err(Error::bad_file(
            source,
            "an instance-id mask must be a single-channel (grey) image",
        ));
    }
    Ok(Mask {
        width: w,
        height: h,
        data: vals.into_iter().map(|v| v == id).collect(),
        source: format!("{source}#{id}"),
    })
}

/// Decodes a binary mask (PNG; any nonzero pixel is in the mask, so 0/255 and 0/1 both work).
pub fn decode_mask(bytes: &[u8]) -> Result<Mask> {
    decode_mask_named(bytes, BUFFER, None)
}

/// Loads a binary mask; see [`decode_mask`].
pub fn load_mask(path: impl AsRef<Path>) -> Result<Mask> {
    let path = path.as_ref();
    decode_mask_named(&read_file(path)?, &source_of(path), None)
}

/// Loads a binary mask that must be `width`×`height` (the frame's size): the header is checked
/// before anything is decoded.
pub fn load_mask_sized(path: impl AsRef<Path>, width: usize, height: usize) -> Result<Mask> {
    let path = path.as_ref();
    decode_mask_named(
        &read_file(path)?,
        &source_of(path),
        Some((width, height, "the frame")),
    )
}

/// Decodes an instance-id mask (8- or 16-bit grey PNG): the pixels equal to `id`.
pub fn decode_mask_id(bytes: &[u8], id: u16) -> Result<Mask> {
    decode_mask_id_named(bytes, id, BUFFER, None)
}

/// Loads an instance-id mask; see [`decode_mask_id`].
pub fn load_mask_id(path: impl AsRef<Path>, id: u16) -> Result<Mask> {
    let path = path.as_ref();
    decode_mask_id_named(&read_file(path)?, id, &source_of(path), None)
}

/// Loads an instance-id mask that must be `width`×`height`; see [`load_mask_sized`].
pub fn load_mask_id_sized(
    path: impl AsRef<Path>,
    id: u16,
    width: usize,
    height: usize,
) -> Result<Mask> {
    let path = path.as_ref();
    decode_mask_id_named(
        &read_file(path)?,
        id,
        &source_of(path),
        Some((width, height, "the frame")),
    )
}
