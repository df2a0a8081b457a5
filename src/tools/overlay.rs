//! Pose overlays: each object's 3D box projected into the RGB image (anti-aliased, in a
//! per-object colour), its axes from the box centre (red x, green y, blue z), a text label (index,
//! class when known, RANSAC inlier ratio) and, when the ground truth is known, the true box in a
//! thin grey line. Pinhole projection with the frame's intrinsics (`docs/CONVENTIONS.md` §1:
//! OpenCV camera, pixel centres at integer coordinates); lines are clipped to `z ≥ 1 cm` and to
//! the image. Drawing uses `imageproc` (Wu's anti-aliased lines) and the embedded font
//! ([`super::font`]).

use ab_glyph::PxScale;
use glam::DVec3;
use image::Rgb;
use imageproc::drawing::{draw_antialiased_line_segment_mut, draw_text_mut, text_size};
use imageproc::pixelops::interpolate;

use crate::geometry::Pose9D;
use crate::io::{Intrinsics, RgbImage};

/// Box edge colours, cycled over objects.
pub const BOX_COLOURS: [[u8; 3]; 6] = [
    [255, 220, 0],
    [0, 230, 230],
    [255, 0, 255],
    [255, 140, 0],
    [160, 255, 80],
    [255, 255, 255],
];

/// Colour of the ground-truth boxes.
pub const TRUTH_COLOUR: [u8; 3] = [170, 170, 170];

/// One object of an overlay.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OverlayObject {
    /// The estimated box; `None` when the estimate failed (then only the label and the truth are
    /// drawn, the label at the truth's box).
    pub pose: Option<Pose9D>,
    /// The ground-truth box, drawn first, in a thin grey line.
    pub truth: Option<Pose9D>,
    /// The label text ([`label`]); empty for none.
    pub label: String,
    /// Lower-ranked pose hypotheses, drawn under the estimate in thin lines of the object's
    /// colour, fading with rank (75 %, 45 %, 27 %, … of the colour).
    pub alternatives: Vec<Pose9D>,
}

/// The label of object `index`: `#index`, then the class when known, then the RANSAC inlier
/// ratio when known, e.g. `#0 mug, 62% inliers`.
pub fn label(index: usize, class: Option<&str>, inlier_ratio: Option<f64>) -> String {
    let mut s = format!("#{index}");
    if let Some(c) = class.filter(|c| !c.is_empty()) {
        s.push(' ');
        s.push_str(c);
    }
    if let Some(r) = inlier_ratio.filter(|r| r.is_finite()) {
        s.push_str(&format!(", {:.0}% inliers", 100.0 * r));
    }
    s
}

/// The box edges as pairs of [`Pose9D::corners`] indices (corners that differ in one sign).
const EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// Line width in pixels of the estimated boxes: 1 for images under 320 px, else 3.
fn thickness(width: usize, height: usize) -> i32 {
    if width.min(height) >= 320 { 3 } else { 1 }
}

/// Draws the estimated boxes (labelled `#i`) onto a copy of `rgb`.
pub fn draw_poses(rgb: &RgbImage, k: &Intrinsics, poses: &[Pose9D]) -> RgbImage {
    let objects: Vec<OverlayObject> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| OverlayObject {
            pose: Some(*p),
            truth: None,
            label: label(i, None, None),
            alternatives: Vec::new(),
        })
        .collect();
    draw_overlay(rgb, k, &objects)
}

/// Draws every object's ranked pose hypotheses (best first, labelled `#i`) onto a copy of
/// `rgb`: the first as [`draw_poses`] does, the others fading with rank.
pub fn draw_hypotheses(rgb: &RgbImage, k: &Intrinsics, poses: &[Vec<Pose9D>]) -> RgbImage {
    let objects: Vec<OverlayObject> = poses
        .iter()
        .enumerate()
        .map(|(i, v)| OverlayObject {
            pose: v.first().copied(),
            truth: None,
            label: label(i, None, None),
            alternatives: v.iter().skip(1).copied().collect(),
        })
        .collect();
    draw_overlay(rgb, k, &objects)
}

/// Draws every object (truth box, estimated box and axes, label) onto a copy of `rgb`.
pub fn draw_overlay(rgb: &RgbImage, k: &Intrinsics, objects: &[OverlayObject]) -> RgbImage {
    let (w, h) = (rgb.width, rgb.height);
    let Some(mut img) = image::RgbImage::from_raw(w as u32, h as u32, rgb.data.clone()) else {
        return rgb.clone();
    };
    let thick = thickness(w, h);
    for o in objects {
        if let Some(t) = &o.truth {
            draw_box(&mut img, k, t, TRUTH_COLOUR, 1);
        }
    }
    for (i, o) in objects.iter().enumerate() {
        let colour = BOX_COLOURS[i % BOX_COLOURS.len()];
        let mut fade = 0.75;
        for alt in &o.alternatives {
            draw_box(
                &mut img,
                k,
                alt,
                colour.map(|v| (f64::from(v) * fade).round() as u8),
                1,
            );
            fade *= 0.6;
        }
    }
    for (i, o) in objects.iter().enumerate() {
        let Some(p) = &o.pose else { continue };
        let colour = BOX_COLOURS[i % BOX_COLOURS.len()];
        draw_box(&mut img, k, p, colour, thick);
        let len = 0.5 * p.size.max_element().max(1e-3);
        let axes = [
            (p.rotation.x_axis, [255, 0, 0]),
            (p.rotation.y_axis, [0, 200, 0]),
            (p.rotation.z_axis, [40, 80, 255]),
        ];
        for (axis, c) in axes {
            segment(
                &mut img,
                k,
                p.translation,
                p.translation + axis * len,
                c,
                thick,
            );
        }
    }
    let font = super::font::sans();
    let scale = PxScale::from((w.min(h) as f32 / 26.0).clamp(11.0, 28.0));
    for (i, o) in objects.iter().enumerate() {
        let Some(anchor) = o.pose.as_ref().or(o.truth.as_ref()) else {
            continue;
        };
        if o.label.is_empty() {
            continue;
        }
        let colour = if o.pose.is_some() {
            BOX_COLOURS[i % BOX_COLOURS.len()]
        } else {
            TRUTH_COLOUR
        };
        let Some((x, y)) = label_anchor(k, anchor) else {
            continue;
        };
        let (tw, th) = text_size(scale, &font, &o.label);
        let (tw, th) = (tw as i32 + 6, th as i32 + 6);
        let x = (x as i32).clamp(0, (w as i32 - tw).max(0));
        let y = (y as i32 - th - 2).clamp(0, (h as i32 - th).max(0));
        shade(&mut img, x, y, tw, th);
        draw_text_mut(&mut img, Rgb(colour), x + 3, y + 3, scale, &font, &o.label);
    }
    RgbImage {
        width: w,
        height: h,
        data: img.into_raw(),
        source: rgb.source.clone(),
    }
}

/// The top-left of the projected box (its smallest `u` and `v` over corners in front of the
/// camera), or `None` when no corner is in front.
fn label_anchor(k: &Intrinsics, pose: &Pose9D) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> = pose
        .corners()
        .iter()
        .filter(|c| c.is_finite() && c.z >= ZMIN)
        .map(|c| project(k, *c))
        .collect();
    let u = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let v = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    (u.is_finite() && v.is_finite()).then_some((u, v))
}

/// Darkens a rectangle to 40 % so a label reads on any background.
fn shade(img: &mut image::RgbImage, x: i32, y: i32, w: i32, h: i32) {
    for yy in y.max(0)..(y + h).min(img.height() as i32) {
        for xx in x.max(0)..(x + w).min(img.width() as i32) {
            let p = img.get_pixel_mut(xx as u32, yy as u32);
            for c in p.0.iter_mut() {
                *c = (f32::from(*c) * 0.4) as u8;
            }
        }
    }
}

fn draw_box(img: &mut image::RgbImage, k: &Intrinsics, pose: &Pose9D, c: [u8; 3], thick: i32) {
    let corners = pose.corners();
    for (a, b) in EDGES {
        segment(img, k, corners[a], corners[b], c, thick);
    }
}

/// Nearest depth drawn (m): segments are clipped to `z ≥ ZMIN` before projection.
const ZMIN: f64 = 0.01;

fn project(k: &Intrinsics, q: DVec3) -> (f64, f64) {
    (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy)
}

/// A 3D segment, clipped to `z ≥ 1 cm`, projected and drawn.
fn segment(img: &mut image::RgbImage, k: &Intrinsics, a: DVec3, b: DVec3, c: [u8; 3], w: i32) {
    let (mut a, mut b) = (a, b);
    if !(a.is_finite() && b.is_finite()) || (a.z < ZMIN && b.z < ZMIN) {
        return;
    }
    if a.z < ZMIN {
        a = a + (b - a) * ((ZMIN - a.z) / (b.z - a.z));
    } else if b.z < ZMIN {
        b = b + (a - b) * ((ZMIN - b.z) / (a.z - b.z));
    }
    line(img, project(k, a), project(k, b), c, w);
}

/// A 2D anti-aliased line of width `w` (parallel Wu lines), clipped to the image
/// (Liang–Barsky).
fn line(img: &mut image::RgbImage, p0: (f64, f64), p1: (f64, f64), c: [u8; 3], w: i32) {
    let Some((p0, p1)) = clip(p0, p1, img.width() as f64 - 1.0, img.height() as f64 - 1.0) else {
        return;
    };
    let (dx, dy) = (p1.0 - p0.0, p1.1 - p0.1);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 0.5 {
        return;
    }
    let (nx, ny) = (-dy / len, dx / len);
    for o in 0..w {
        let off = f64::from(o) - f64::from(w - 1) / 2.0;
        let q = |p: (f64, f64)| {
            (
                (p.0 + nx * off).round() as i32,
                (p.1 + ny * off).round() as i32,
            )
        };
        let (s, e) = (q(p0), q(p1));
        if s != e {
            draw_antialiased_line_segment_mut(img, s, e, Rgb(c), interpolate);
        }
    }
}

/// The part of the segment inside `[0, xmax] × [0, ymax]`, if any.
fn clip(
    (x0, y0): (f64, f64),
    (x1, y1): (f64, f64),
    xmax: f64,
    ymax: f64,
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (x1 - x0, y1 - y0);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, x0), (dx, xmax - x0), (-dy, y0), (dy, ymax - y0)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1 && t0.is_finite() && t1.is_finite())
        .then_some(((x0 + dx * t0, y0 + dy * t0), (x0 + dx * t1, y0 + dy * t1)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    fn setup() -> (RgbImage, Intrinsics, Pose9D) {
        let rgb = RgbImage::from_raw(64, 48, vec![0; 64 * 48 * 3]).unwrap();
        let k = Intrinsics::new(60.0, 60.0, 31.5, 23.5).unwrap();
        let pose = Pose9D::new(
            DMat3::IDENTITY,
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.3, 0.2, 0.1),
        );
        (rgb, k, pose)
    }

    #[test]
    fn draws_box_and_axes_in_view() {
        let (rgb, k, pose) = setup();
        assert_ne!(draw_poses(&rgb, &k, &[pose]).data, rgb.data);
        // Without a label (which may cover the axes in this small image):
        let out = draw_overlay(
            &rgb,
            &k,
            &[OverlayObject {
                pose: Some(pose),
                ..Default::default()
            }],
        );
        // The x axis runs from the centre (31.5, 23.5) to the right in red.
        // (row 23 or 24: the line's y = 23.5 rounds to 24 in the line drawer)
        let [r, g, b] = [out.pixel(38, 23), out.pixel(38, 24)]
            .into_iter()
            .max_by_key(|p| p[0])
            .unwrap();
        assert!(r > 120 && g < 60 && b < 60, "{:?}", [r, g, b]);
        // A pose behind the camera draws nothing.
        let behind = Pose9D::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -1.0), pose.size);
        assert_eq!(draw_poses(&rgb, &k, &[behind]).data, rgb.data);
    }

    #[test]
    fn lines_are_anti_aliased() {
        let (rgb, k, pose) = setup();
        let tilted = Pose9D::new(DMat3::from_rotation_z(0.3), pose.translation, pose.size);
        let out = draw_overlay(
            &rgb,
            &k,
            &[OverlayObject {
                pose: Some(tilted),
                ..Default::default()
            }],
        );
        // A tilted edge leaves partly covered pixels: values strictly between 0 and full.
        let partial = out
            .data
            .chunks(3)
            .filter(|p| p[0] > 10 && p[0] < 200 && p[2] < 10)
            .count();
        assert!(partial > 10, "{partial} partly covered pixels");
    }

    #[test]
    fn truth_is_grey_and_label_is_drawn() {
        let (rgb, k, pose) = setup();
        let only_truth = draw_overlay(
            &rgb,
            &k,
            &[OverlayObject {
                pose: None,
                truth: Some(pose),
                label: String::new(),
                alternatives: Vec::new(),
            }],
        );
        assert!(only_truth.data.chunks(3).any(|p| p[0] > 100));
        assert!(
            only_truth
                .data
                .chunks(3)
                .all(|p| p[0] == p[1] && p[1] == p[2])
        );
        let labelled = draw_overlay(
            &rgb,
            &k,
            &[OverlayObject {
                pose: None,
                truth: Some(pose),
                label: label(0, Some("mug"), Some(0.62)),
                alternatives: Vec::new(),
            }],
        );
        assert_ne!(labelled.data, only_truth.data);
        assert_eq!(label(3, Some("mug"), Some(0.624)), "#3 mug, 62% inliers");
        assert_eq!(label(2, None, Some(0.5)), "#2, 50% inliers");
        assert_eq!(label(1, None, None), "#1");
    }

    #[test]
    fn hypotheses_fade_behind_the_top_pose() {
        let (rgb, k, top) = setup();
        // One hypothesis per object: exactly draw_poses.
        let one = draw_hypotheses(&rgb, &k, &[vec![top]]);
        assert_eq!(one.data, draw_poses(&rgb, &k, &[top]).data);
        // A second, shifted hypothesis adds dimmer pixels in the object's colour.
        let alt = Pose9D::new(
            top.rotation,
            top.translation + DVec3::new(0.1, 0.0, 0.0),
            top.size,
        );
        let two = draw_hypotheses(&rgb, &k, &[vec![top, alt]]);
        assert_ne!(two.data, one.data);
        let c = BOX_COLOURS[0];
        assert!(
            two.data
                .chunks(3)
                .zip(one.data.chunks(3))
                .any(|(a, b)| a != b && a[0] < c[0] && a[0] > 0)
        );
    }
}
