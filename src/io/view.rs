//! Borrowed, validated views of one frame (`docs/EMBEDDING.md`): what a camera callback hands
//! over, used in place without a copy.
//!
//! - [`RgbView`]: 8-bit RGB, H×W×3, rows `stride` bytes apart (`stride ≥ 3·W`).
//! - [`DepthView`]: H×W depth, rows `stride` values apart, either `f32` metres (0 or non-finite =
//!   no reading) or raw `u16` sensor units with a scale in millimetres per unit (0 and 65535 = no
//!   reading), converted per pixel exactly as a 16-bit depth PNG is (`docs/CONVENTIONS.md §1`).
//! - [`MaskView`]: H×W instance mask, rows `stride` values apart: `bool`, any-nonzero `u8`, or the
//!   pixels of an instance-id map equal to one id (`u8`, `u16` or `u32` ids).
//! - [`FrameView`]: RGB + depth of the same size and finite pinhole intrinsics.
//!
//! Every constructor checks the buffer's extent against the size and stride, so the pipeline
//! never indexes out of bounds; a bad buffer is an [`Error::ShapeMismatch`] or
//! [`Error::InvalidInput`]. The owned [`Frame`], [`Mask`], [`RgbImage`] and [`DepthMap`] give
//! views with `view()`.

use std::borrow::Cow;

use super::image::{check_depth_scale, units_to_metres_k};
use super::{BUFFER, DepthMap, Frame, Intrinsics, Mask, RgbImage};
use crate::{Error, Result};

/// Checks that `len` values hold `height` rows of `row` values, `stride ≥ row` apart.
fn check_extent(
    what: &str,
    source: &str,
    len: usize,
    (width, height): (usize, usize),
    per_pixel: usize,
    stride: usize,
) -> Result<()> {
    let shape = |m: String| Err(Error::ShapeMismatch { message: m });
    if width == 0 || height == 0 {
        return shape(format!("{what} {source} is {width}x{height}: empty"));
    }
    let Some(row) = width.checked_mul(per_pixel) else {
        return shape(format!("{what} {source}: width {width} overflows"));
    };
    if stride < row {
        return shape(format!(
            "{what} {source}: row stride {stride} is less than {width} pixels × {per_pixel}"
        ));
    }
    let need = (height - 1)
        .checked_mul(stride)
        .and_then(|n| n.checked_add(row));
    match need {
        Some(need) if len >= need => Ok(()),
        Some(need) => shape(format!(
            "{what} {source} has {len} values, {width}x{height} with row stride {stride} needs {need}"
        )),
        None => shape(format!(
            "{what} {source}: {height} rows of stride {stride} overflow"
        )),
    }
}

/// A borrowed 8-bit RGB image, H×W×3; pixel (u, v) channel c is `data[v·stride + 3u + c]`.
#[derive(Clone, Copy, Debug)]
pub struct RgbView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
    source: &'a str,
}

impl<'a> RgbView<'a> {
    /// A view of `height` rows of `3·width` bytes, `stride` bytes apart (`3·width` when packed).
    ///
    /// ```
    /// use unipose9d::RgbView;
    /// let buf = vec![0u8; 4 * 16]; // 4 rows of 5 pixels, padded to 16 bytes
    /// let rgb = RgbView::new(&buf, 5, 4, 16)?;
    /// assert_eq!(rgb.pixel(4, 3), [0, 0, 0]);
    /// assert!(RgbView::new(&buf, 6, 4, 16).is_err()); // 18 bytes do not fit a 16-byte row
    /// # Ok::<(), unipose9d::Error>(())
    /// ```
    pub fn new(data: &'a [u8], width: usize, height: usize, stride: usize) -> Result<Self> {
        check_extent("RGB", BUFFER, data.len(), (width, height), 3, stride)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
            source: BUFFER,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Where the image came from (a path or `<buffer>`), for error messages.
    pub fn source(&self) -> &'a str {
        self.source
    }

    /// Channel `c` of pixel (u, v).
    #[inline]
    pub fn at(&self, u: usize, v: usize, c: usize) -> u8 {
        self.data[v * self.stride + u * 3 + c]
    }

    /// The pixel at column `u`, row `v`.
    pub fn pixel(&self, u: usize, v: usize) -> [u8; 3] {
        let i = v * self.stride + u * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

#[derive(Clone, Copy, Debug)]
enum DepthData<'a> {
    Metres(&'a [f32]),
    /// Raw units and the metres per unit as `f32` (`(scale_mm / 1000) as f32`).
    Units(&'a [u16], f32),
}

/// A borrowed H×W depth map: `f32` metres or `u16` units with a scale (module docs).
#[derive(Clone, Copy, Debug)]
pub struct DepthView<'a> {
    data: DepthData<'a>,
    width: usize,
    height: usize,
    stride: usize,
    source: &'a str,
}

impl<'a> DepthView<'a> {
    /// Depth in metres, rows `stride` values apart (0 or non-finite = no reading).
    pub fn metres(data: &'a [f32], width: usize, height: usize, stride: usize) -> Result<Self> {
        check_extent("depth", BUFFER, data.len(), (width, height), 1, stride)?;
        Ok(Self {
            data: DepthData::Metres(data),
            width,
            height,
            stride,
            source: BUFFER,
        })
    }

    /// Raw sensor units, `scale_mm` millimetres per unit (1.0 for plain millimetres; BOP's
    /// `depth_scale`), rows `stride` values apart; 0 and 65535 mean "no reading".
    ///
    /// ```
    /// use unipose9d::DepthView;
    /// let raw = [0u16, 1000, 2500, 65535];
    /// let d = DepthView::units(&raw, 2, 2, 2, 1.0)?;
    /// assert_eq!((d.metres_at(0, 0), d.metres_at(1, 0), d.metres_at(1, 1)), (0.0, 1.0, 0.0));
    /// assert!(DepthView::units(&raw, 2, 2, 2, f64::NAN).is_err());
    /// # Ok::<(), unipose9d::Error>(())
    /// ```
    pub fn units(
        data: &'a [u16],
        width: usize,
        height: usize,
        stride: usize,
        scale_mm: f64,
    ) -> Result<Self> {
        check_depth_scale(scale_mm, BUFFER)?;
        check_extent("depth", BUFFER, data.len(), (width, height), 1, stride)?;
        Ok(Self {
            data: DepthData::Units(data, (scale_mm / 1000.0) as f32),
            width,
            height,
            stride,
            source: BUFFER,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Where the depth came from (a path or `<buffer>`), for error messages.
    pub fn source(&self) -> &'a str {
        self.source
    }

    /// Depth (m) at column `u`, row `v`; 0 or non-finite means no reading.
    #[inline]
    pub fn metres_at(&self, u: usize, v: usize) -> f32 {
        let i = v * self.stride + u;
        match self.data {
            DepthData::Metres(d) => d[i],
            DepthData::Units(d, k) => units_to_metres_k(d[i], k),
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum MaskData<'a> {
    Bool(&'a [bool]),
    Nonzero(&'a [u8]),
    Id8(&'a [u8], u8),
    Id16(&'a [u16], u16),
    Id32(&'a [u32], u32),
}

/// The pixel type of an instance-id map: `u8`, `u16` or `u32` ([`MaskView::from_ids`]).
pub trait IdPixel: Copy + Into<u64> + sealed::IdData {}
impl IdPixel for u8 {}
impl IdPixel for u16 {}
impl IdPixel for u32 {}

mod sealed {
    use super::MaskData;

    /// An id map as a view holds it (opaque outside the crate).
    pub struct IdMap<'a>(pub(super) MaskData<'a>);

    /// How a view holds an id map of this pixel type (not implementable outside the crate).
    pub trait IdData: Sized {
        fn id_data(data: &[Self], id: Self) -> IdMap<'_>;
    }
    impl IdData for u8 {
        fn id_data(data: &[u8], id: u8) -> IdMap<'_> {
            IdMap(MaskData::Id8(data, id))
        }
    }
    impl IdData for u16 {
        fn id_data(data: &[u16], id: u16) -> IdMap<'_> {
            IdMap(MaskData::Id16(data, id))
        }
    }
    impl IdData for u32 {
        fn id_data(data: &[u32], id: u32) -> IdMap<'_> {
            IdMap(MaskData::Id32(data, id))
        }
    }
}

/// A borrowed H×W instance mask (module docs).
#[derive(Clone, Debug)]
pub struct MaskView<'a> {
    data: MaskData<'a>,
    width: usize,
    height: usize,
    stride: usize,
    source: Cow<'a, str>,
}

impl<'a> MaskView<'a> {
    fn checked(data: MaskData<'a>, len: usize, w: usize, h: usize, stride: usize) -> Result<Self> {
        check_extent("mask", BUFFER, len, (w, h), 1, stride)?;
        Ok(Self {
            data,
            width: w,
            height: h,
            stride,
            source: Cow::Borrowed(BUFFER),
        })
    }

    /// A `bool` mask, rows `stride` values apart.
    pub fn from_bools(
        data: &'a [bool],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self> {
        Self::checked(MaskData::Bool(data), data.len(), width, height, stride)
    }

    /// A `u8` mask: any nonzero value is in the mask (0/1 and 0/255 both work).
    pub fn from_bytes(data: &'a [u8], width: usize, height: usize, stride: usize) -> Result<Self> {
        Self::checked(MaskData::Nonzero(data), data.len(), width, height, stride)
    }

    /// The pixels of an instance-id map (`u8`, `u16` or `u32` ids) equal to `id`.
    ///
    /// ```
    /// use unipose9d::MaskView;
    /// let ids = [0u16, 7, 7, 3];
    /// let m = MaskView::from_ids(&ids, 2, 2, 2, 7)?;
    /// assert_eq!(m.count(), 2);
    /// assert_eq!(m.bbox(), Some([0, 1, 0, 1]));
    /// # Ok::<(), unipose9d::Error>(())
    /// ```
    pub fn from_ids<T: IdPixel>(
        data: &'a [T],
        width: usize,
        height: usize,
        stride: usize,
        id: T,
    ) -> Result<Self> {
        Self::checked(T::id_data(data, id).0, data.len(), width, height, stride)
            .map(|m| m.with_id_source(id.into()))
    }

    fn with_id_source(mut self, id: u64) -> Self {
        self.source = Cow::Owned(format!("{BUFFER}#{id}"));
        self
    }

    /// Sets the name used for this mask in error messages (e.g. a topic or a file).
    pub fn with_source(mut self, source: impl Into<String>) -> Self {
        self.source = Cow::Owned(source.into());
        self
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The mask's name in error messages.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Whether pixel (u, v) is in the mask.
    #[inline]
    pub fn get(&self, u: usize, v: usize) -> bool {
        let i = v * self.stride + u;
        match self.data {
            MaskData::Bool(d) => d[i],
            MaskData::Nonzero(d) => d[i] != 0,
            MaskData::Id8(d, id) => d[i] == id,
            MaskData::Id16(d, id) => d[i] == id,
            MaskData::Id32(d, id) => d[i] == id,
        }
    }

    /// Number of set pixels.
    pub fn count(&self) -> usize {
        (0..self.height)
            .map(|v| (0..self.width).filter(|&u| self.get(u, v)).count())
            .sum()
    }

    /// Inclusive bounding box `[xmin, xmax, ymin, ymax]` of the set pixels, `None` if empty.
    pub fn bbox(&self) -> Option<[usize; 4]> {
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (usize::MAX, 0, usize::MAX, 0);
        for v in 0..self.height {
            let first = (0..self.width).find(|&u| self.get(u, v));
            if let Some(a) = first {
                let b = (a..self.width).rev().find(|&u| self.get(u, v)).unwrap_or(a);
                xmin = xmin.min(a);
                xmax = xmax.max(b);
                ymin = ymin.min(v);
                ymax = v;
            }
        }
        (xmin != usize::MAX).then_some([xmin, xmax, ymin, ymax])
    }
}

/// A borrowed RGB-D frame: RGB and depth of the same size, finite intrinsics (module docs).
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    rgb: RgbView<'a>,
    depth: DepthView<'a>,
    intrinsics: Intrinsics,
    depth_predicted: bool,
}

impl<'a> FrameView<'a> {
    /// Checks that RGB and depth have the same size and the intrinsics are finite with positive
    /// focal lengths.
    ///
    /// ```
    /// use unipose9d::{DepthView, FrameView, Intrinsics, RgbView};
    /// let (w, h) = (4, 3);
    /// let rgb = vec![128u8; w * h * 3];
    /// let depth = vec![800u16; w * h]; // 0.8 m at 1 mm per unit
    /// let k = Intrinsics { fx: 500.0, fy: 500.0, cx: 2.0, cy: 1.5 };
    /// let frame = FrameView::new(
    ///     RgbView::new(&rgb, w, h, 3 * w)?,
    ///     DepthView::units(&depth, w, h, w, 1.0)?,
    ///     k,
    /// )?;
    /// assert_eq!((frame.width(), frame.height()), (4, 3));
    /// let bad = Intrinsics { fx: f64::NAN, ..k };
    /// assert!(FrameView::new(RgbView::new(&rgb, w, h, 3 * w)?, DepthView::units(&depth, w, h, w, 1.0)?, bad).is_err());
    /// # Ok::<(), unipose9d::Error>(())
    /// ```
    pub fn new(rgb: RgbView<'a>, depth: DepthView<'a>, intrinsics: Intrinsics) -> Result<Self> {
        if (rgb.width, rgb.height) != (depth.width, depth.height) {
            return Err(Error::ShapeMismatch {
                message: format!(
                    "RGB {} is {}x{} but depth {} is {}x{}",
                    rgb.source, rgb.width, rgb.height, depth.source, depth.width, depth.height
                ),
            });
        }
        intrinsics.validate("of the frame")?;
        Ok(Self {
            rgb,
            depth,
            intrinsics,
            depth_predicted: false,
        })
    }

    /// Marks the depth as predicted (e.g. by a monocular metric-depth network).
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

    /// The colour image.
    pub fn rgb(&self) -> &RgbView<'a> {
        &self.rgb
    }

    /// The depth map.
    pub fn depth(&self) -> &DepthView<'a> {
        &self.depth
    }

    /// The pinhole intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Whether the depth is a prediction rather than a sensor reading.
    pub fn depth_predicted(&self) -> bool {
        self.depth_predicted
    }

    /// Checks that a mask has the frame's size.
    pub fn check_mask(&self, mask: &MaskView<'_>) -> Result<()> {
        if (mask.width, mask.height) != (self.width(), self.height()) {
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

impl RgbImage {
    /// A checked view of the image (its public fields may have been set inconsistently).
    pub fn view(&self) -> Result<RgbView<'_>> {
        check_extent(
            "RGB",
            &self.source,
            self.data.len(),
            (self.width, self.height),
            3,
            3 * self.width,
        )?;
        Ok(RgbView {
            data: &self.data,
            width: self.width,
            height: self.height,
            stride: 3 * self.width,
            source: &self.source,
        })
    }
}

impl DepthMap {
    /// A checked view of the depth map (metres).
    pub fn view(&self) -> Result<DepthView<'_>> {
        check_extent(
            "depth",
            &self.source,
            self.data.len(),
            (self.width, self.height),
            1,
            self.width,
        )?;
        Ok(DepthView {
            data: DepthData::Metres(&self.data),
            width: self.width,
            height: self.height,
            stride: self.width,
            source: &self.source,
        })
    }
}

impl Mask {
    /// A checked view of the mask.
    pub fn view(&self) -> Result<MaskView<'_>> {
        check_extent(
            "mask",
            &self.source,
            self.data.len(),
            (self.width, self.height),
            1,
            self.width,
        )?;
        Ok(MaskView {
            data: MaskData::Bool(&self.data),
            width: self.width,
            height: self.height,
            stride: self.width,
            source: Cow::Borrowed(&self.source),
        })
    }
}

impl Frame {
    /// A checked view of the frame: buffer lengths, equal sizes, finite intrinsics.
    pub fn view(&self) -> Result<FrameView<'_>> {
        Ok(
            FrameView::new(self.rgb.view()?, self.depth.view()?, self.intrinsics)?
                .with_depth_predicted(self.depth_predicted),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_views_read_the_right_pixels() {
        // 2×2 RGB with 2 padding bytes per row; depth with one padding value per row.
        let rgb = [1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0];
        let v = RgbView::new(&rgb, 2, 2, 8).unwrap();
        assert_eq!(v.pixel(1, 1), [10, 11, 12]);
        assert_eq!(v.at(0, 1, 2), 9);
        let d = [0.5f32, 1.0, -1.0, 2.0, 3.0, -1.0];
        let dv = DepthView::metres(&d, 2, 2, 3).unwrap();
        assert_eq!(dv.metres_at(1, 1), 3.0);
        let m = [0u8, 0, 9, 1, 0, 9];
        let mv = MaskView::from_bytes(&m, 2, 2, 3).unwrap();
        assert_eq!(mv.count(), 1);
        assert_eq!(mv.bbox(), Some([0, 0, 1, 1]));
    }

    #[test]
    fn units_convert_like_a_depth_png() {
        let raw = [0u16, 1, 1234, 65534, 65535, 40000];
        let d = DepthView::units(&raw, 6, 1, 6, 0.1).unwrap();
        let png = super::super::image::units_to_metres(raw.iter().copied(), 0.1);
        for (u, want) in png.iter().enumerate() {
            assert_eq!(d.metres_at(u, 0).to_bits(), want.to_bits());
        }
    }

    #[test]
    fn bad_extents_are_errors_not_panics() {
        let buf = [0u8; 10];
        assert!(RgbView::new(&buf, 2, 2, 6).is_err()); // needs 12
        assert!(RgbView::new(&buf, 0, 2, 6).is_err());
        assert!(RgbView::new(&buf, 2, 1, 5).is_err()); // stride below 6
        assert!(RgbView::new(&buf, usize::MAX, 1, 6).is_err());
        assert!(RgbView::new(&buf, 1, usize::MAX, usize::MAX).is_err());
        assert!(MaskView::from_bytes(&buf, 4, 3, 4).is_err());
        let bad = Mask {
            width: 4,
            height: 4,
            data: vec![true; 3],
            source: "m.png".into(),
        };
        let e = bad.view().unwrap_err().to_string();
        assert!(e.contains("m.png"), "{e}");
    }
}
