//! Interpolation exactly as PyTorch computes it on the CPU (CONVENTIONS §3):
//!
//! - bicubic resize (`F.interpolate(mode="bicubic", align_corners=False)`), both with
//!   `scale_factor=` (DINOv2's position-embedding interpolation, where the *scale factor*, not the
//!   size ratio, drives the coordinate mapping) and with `size=`, without or with `antialias=True`
//!   (the register variants). Without antialias the cubic kernel has A = −0.75; torch's antialiased
//!   bicubic filter uses A = −0.5 (PIL's choice) with the support widened by the down-scale factor
//!   and the weights normalized to sum 1;
//! - bilinear sampling at fractional grid locations with zeros outside
//!   (`F.grid_sample(mode="bilinear", padding_mode="zeros", align_corners=False)`), given directly in
//!   grid units (integer = cell centre).
//!
//! Images are channels-last `[H, W, C]` f32 slices; the summation order follows torch's kernels.

/// One output sample along one axis: source indices and their weights.
#[derive(Clone, Debug, PartialEq)]
pub struct Taps {
    pub index: Vec<usize>,
    pub weight: Vec<f32>,
}

fn cubic_convolution1(x: f32, a: f32) -> f32 {
    ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
}

fn cubic_convolution2(x: f32, a: f32) -> f32 {
    ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
}

/// The four bicubic coefficients for fractional offset `t` (torch's
/// `get_cubic_upsample_coefficients`, A = −0.75).
pub fn cubic_coefficients(t: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let x1 = t;
    let x2 = 1.0 - t;
    [
        cubic_convolution2(x1 + 1.0, A),
        cubic_convolution1(x1, A),
        cubic_convolution1(x2, A),
        cubic_convolution2(x2 + 1.0, A),
    ]
}

/// torch's `area_pixel_compute_scale` (align_corners = False): `1 / scale_factor` when a scale
/// factor is given, else `in / out`; computed as torch does for f32 tensors.
fn compute_scale(in_size: usize, out_size: usize, scale_factor: Option<f64>) -> f32 {
    match scale_factor {
        Some(s) if s > 0.0 => (1.0 / s) as f32,
        _ => in_size as f32 / out_size as f32,
    }
}

/// Taps of the plain (non-antialiased) bicubic resize along one axis.
pub fn bicubic_taps(in_size: usize, out_size: usize, scale_factor: Option<f64>) -> Vec<Taps> {
    let scale = compute_scale(in_size, out_size, scale_factor);
    let last = in_size as i64 - 1;
    (0..out_size)
        .map(|i| {
            let real = scale * (i as f32 + 0.5) - 0.5;
            // guard_index_and_lambda
            let idx = (real.floor() as i64).min(last);
            let lambda = (real - idx as f32).clamp(0.0, 1.0);
            let w = cubic_coefficients(lambda);
            Taps {
                index: (0..4)
                    .map(|j| (idx - 1 + j as i64).clamp(0, last) as usize)
                    .collect(),
                weight: w.to_vec(),
            }
        })
        .collect()
}

/// torch's antialias filter for bicubic (A = −0.5).
fn aa_cubic_filter(x: f32) -> f32 {
    let x = x.abs();
    if x < 1.0 {
        cubic_convolution1(x, -0.5)
    } else if x < 2.0 {
        cubic_convolution2(x, -0.5)
    } else {
        0.0
    }
}

/// Taps of the antialiased bicubic resize along one axis (torch's `_compute_weights_aa`).
pub fn bicubic_aa_taps(in_size: usize, out_size: usize, scale_factor: Option<f64>) -> Vec<Taps> {
    let scale = compute_scale(in_size, out_size, scale_factor);
    let interp_size = 4.0f32;
    let support = if scale >= 1.0 {
        interp_size * 0.5 * scale
    } else {
        interp_size * 0.5
    };
    let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    (0..out_size)
        .map(|i| {
            let center = scale * (i as f32 + 0.5);
            // C++ casts truncate toward zero.
            let xmin = ((center - support + 0.5) as i64).max(0);
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64);
            let xsize = (xmax - xmin).max(0);
            let mut w: Vec<f32> = (0..xsize)
                .map(|j| aa_cubic_filter((j as f32 + xmin as f32 - center + 0.5) * invscale))
                .collect();
            let total: f32 = w.iter().fold(0.0, |a, &b| a + b);
            if total != 0.0 {
                for v in &mut w {
                    *v /= total;
                }
            }
            Taps {
                index: (0..xsize).map(|j| (xmin + j) as usize).collect(),
                weight: w,
            }
        })
        .collect()
}

/// How a bicubic resize picks its output size and coordinate mapping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Resize {
    /// `scale_factor=(sy, sx)`: output `⌊in · s⌋`, mapping driven by `1/s`.
    ScaleFactor { sy: f64, sx: f64 },
    /// `size=(h, w)`: mapping driven by `in / out`.
    Size { h: usize, w: usize },
}

/// Bicubic resize of a channels-last `[h, w, c]` image; returns `(out, out_h, out_w)`.
pub fn bicubic_hwc(
    src: &[f32],
    h: usize,
    w: usize,
    c: usize,
    resize: Resize,
    antialias: bool,
) -> (Vec<f32>, usize, usize) {
    let (oh, ow, sfy, sfx) = match resize {
        Resize::ScaleFactor { sy, sx } => (
            (h as f64 * sy).floor() as usize,
            (w as f64 * sx).floor() as usize,
            Some(sy),
            Some(sx),
        ),
        Resize::Size { h: oh, w: ow } => (oh, ow, None, None),
    };
    if antialias {
        let ty = bicubic_aa_taps(h, oh, sfy);
        let tx = bicubic_aa_taps(w, ow, sfx);
        // Separable, horizontal pass first (torch's separable kernel).
        let mut tmp = vec![0f32; h * ow * c];
        for y in 0..h {
            for (ox, t) in tx.iter().enumerate() {
                let dst = &mut tmp[(y * ow + ox) * c..(y * ow + ox + 1) * c];
                accumulate_taps(dst, t, |ix| &src[(y * w + ix) * c..(y * w + ix + 1) * c]);
            }
        }
        let mut out = vec![0f32; oh * ow * c];
        for (oy, t) in ty.iter().enumerate() {
            for ox in 0..ow {
                let dst = &mut out[(oy * ow + ox) * c..(oy * ow + ox + 1) * c];
                accumulate_taps(dst, t, |iy| {
                    &tmp[(iy * ow + ox) * c..(iy * ow + ox + 1) * c]
                });
            }
        }
        (out, oh, ow)
    } else {
        let ty = bicubic_taps(h, oh, sfy);
        let tx = bicubic_taps(w, ow, sfx);
        // torch's generic Nd kernel: out = Σ_j wy_j · (Σ_k wx_k · in[y_j, x_k]).
        let mut out = vec![0f32; oh * ow * c];
        let mut row = vec![0f32; c];
        for (oy, t_y) in ty.iter().enumerate() {
            for (ox, t_x) in tx.iter().enumerate() {
                let dst = &mut out[(oy * ow + ox) * c..(oy * ow + ox + 1) * c];
                for (j, (&iy, &wy)) in t_y.index.iter().zip(&t_y.weight).enumerate() {
                    accumulate_taps(&mut row, t_x, |ix| {
                        &src[(iy * w + ix) * c..(iy * w + ix + 1) * c]
                    });
                    for (d, &r) in dst.iter_mut().zip(&row) {
                        if j == 0 {
                            *d = r * wy;
                        } else {
                            *d += r * wy;
                        }
                    }
                }
            }
        }
        (out, oh, ow)
    }
}

/// `dst = Σ_j w_j · pixel(index_j)` in tap order.
fn accumulate_taps<'a>(dst: &mut [f32], t: &Taps, pixel: impl Fn(usize) -> &'a [f32]) {
    for (j, (&i, &wt)) in t.index.iter().zip(&t.weight).enumerate() {
        let p = pixel(i);
        if j == 0 {
            for (d, &v) in dst.iter_mut().zip(p) {
                *d = v * wt;
            }
        } else {
            for (d, &v) in dst.iter_mut().zip(p) {
                *d += v * wt;
            }
        }
    }
    if t.index.is_empty() {
        dst.fill(0.0);
    }
}

/// Bilinear sample of a channels-last `[h, w, c]` grid at `(gx, gy)` in grid units (integer =
/// cell centre), zeros outside; writes `c` values to `dst` (torch `grid_sample`, align_corners =
/// False, padding "zeros").
pub fn bilinear_sample_hwc(
    src: &[f32],
    h: usize,
    w: usize,
    c: usize,
    gx: f32,
    gy: f32,
    dst: &mut [f32],
) {
    let x0 = gx.floor();
    let y0 = gy.floor();
    let x1 = x0 + 1.0;
    let y1 = y0 + 1.0;
    let nw = (x1 - gx) * (y1 - gy);
    let ne = (gx - x0) * (y1 - gy);
    let sw = (x1 - gx) * (gy - y0);
    let se = (gx - x0) * (gy - y0);
    dst.fill(0.0);
    let corners = [(x0, y0, nw), (x1, y0, ne), (x0, y1, sw), (x1, y1, se)];
    for (cx, cy, wt) in corners {
        if cx >= 0.0 && cy >= 0.0 && (cx as usize) < w && (cy as usize) < h {
            let (ix, iy) = (cx as usize, cy as usize);
            let p = &src[(iy * w + ix) * c..(iy * w + ix + 1) * c];
            for (d, &v) in dst.iter_mut().zip(p) {
                *d += v * wt;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_coefficients_by_hand() {
        // t = 0: the kernel interpolates, weights (0, 1, 0, 0).
        assert_eq!(cubic_coefficients(0.0), [0.0, 1.0, 0.0, 0.0]);
        // t = 0.5, A = -0.75: w1 = w2 = ((1.25·0.5 − 2.25)·0.25) + 1 = 0.59375,
        // w0 = w3 = ((−0.75·1.5 + 3.75)·1.5 − 6)·1.5 + 3 = −0.09375.
        let w = cubic_coefficients(0.5);
        assert_eq!(w, [-0.09375, 0.59375, 0.59375, -0.09375]);
        for t in [0.1f32, 0.37, 0.9] {
            let s: f32 = cubic_coefficients(t).iter().sum();
            assert!((s - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn dinov2_scale_factor_mapping() {
        // 37 → 16 with scale_factor 16.1/37: the source index of output i is
        // (37/16.1)(i + 0.5) − 0.5, not (37/16)(i + 0.5) − 0.5.
        let sf = 16.1 / 37.0;
        let taps = bicubic_taps(37, 16, Some(sf));
        let real = (1.0 / sf) as f32 * 0.5 - 0.5; // i = 0: 0.649068…
        assert_eq!(taps[0].index, vec![0, 0, 1, 2]);
        let w = cubic_coefficients(real);
        assert_eq!(taps[0].weight, w.to_vec());
        // i = 15: real = 2.298137·15.5 − 0.5 = 35.1211 → floor 35, taps 34..37 clamped at 36.
        assert_eq!(taps[15].index, vec![34, 35, 36, 36]);
        let (_, oh, ow) = bicubic_hwc(
            &[0.0; 37 * 37],
            37,
            37,
            1,
            Resize::ScaleFactor { sy: sf, sx: sf },
            false,
        );
        assert_eq!((oh, ow), (16, 16));
    }

    #[test]
    fn constant_image_stays_constant() {
        let src = vec![2.5f32; 9 * 7 * 2];
        for aa in [false, true] {
            let (out, oh, ow) = bicubic_hwc(&src, 9, 7, 2, Resize::Size { h: 4, w: 5 }, aa);
            assert_eq!((oh, ow), (4, 5));
            for v in out {
                assert!((v - 2.5).abs() < 1e-5, "{v}");
            }
        }
    }

    #[test]
    fn antialias_taps_by_hand() {
        // 4 → 2: scale 2, support 4, invscale 0.5; output 0 has centre 1, xmin = max(⌊1−4+0.5⌋,0)=0
        // (truncation of −2.5 gives −2), xmax = min(⌊5.5⌋, 4) = 4; offsets (j − 0.5)·0.5.
        let taps = bicubic_aa_taps(4, 2, None);
        assert_eq!(taps[0].index, vec![0, 1, 2, 3]);
        let raw: Vec<f32> = [-0.25f32, 0.25, 0.75, 1.25]
            .iter()
            .map(|&x| aa_cubic_filter(x))
            .collect();
        let total: f32 = raw.iter().sum();
        for (a, b) in taps[0].weight.iter().zip(&raw) {
            assert!((a - b / total).abs() < 1e-7);
        }
        // filter(0.25) with A = −0.5: (1.5·0.25 − 2.5)·0.0625 + 1 = 0.8671875
        assert_eq!(aa_cubic_filter(0.25), 0.8671875);
    }

    #[test]
    fn bilinear_matches_hand_values() {
        // 2×2 grid, one channel: [[1, 2], [3, 4]].
        let src = [1.0f32, 2.0, 3.0, 4.0];
        let mut d = [0f32];
        bilinear_sample_hwc(&src, 2, 2, 1, 0.5, 0.5, &mut d);
        assert_eq!(d[0], 2.5);
        bilinear_sample_hwc(&src, 2, 2, 1, 0.0, 0.0, &mut d);
        assert_eq!(d[0], 1.0);
        // Half a cell outside on the left: zeros padding halves the edge value.
        bilinear_sample_hwc(&src, 2, 2, 1, -0.5, 0.0, &mut d);
        assert_eq!(d[0], 0.5);
        bilinear_sample_hwc(&src, 2, 2, 1, 5.0, 0.0, &mut d);
        assert_eq!(d[0], 0.0);
    }
}
