//! Pose overlays: each object's 3D box projected into the RGB image with
//! its axes from the box centre (red x, green y, blue z), pinhole projection with the frame's
//! intrinsics (CONVENTIONS §1: OpenCV camera, pixel centres at integer coordinates).

use glam::DVec3;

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

/// Line thickness in pixels (odd; 1 for tiny images).
fn thickness(img: &RgbImage) -> i64 {
    if img.width.min(img.height) >= 320 {
        3
    } else {
        1
    }
}

/// The 8 box corners in the camera frame, index bits (x, y, z) → sign (−, +).
pub fn box_corners(pose: &Pose9D) -> [DVec3; 8] {
    let h = pose.size * 0.5;
    std::array::from_fn(|i| {
        let s = DVec3::new(
            if i & 1 == 0 { -h.x } else { h.x },
            if i & 2 == 0 { -h.y } else { h.y },
            if i & 4 == 0 { -h.z } else { h.z },
        );
        pose.rotation * s + pose.translation
    })
}

/// Draws every pose (box in a per-object colour, axes of half the longest side) onto a copy of
/// `rgb`. Points behind the camera are clipped.
pub fn draw_poses(rgb: &RgbImage, k: &Intrinsics, poses: &[Pose9D]) -> RgbImage {
    let mut img = rgb.clone();
    let w = thickness(&img);
    for (i, pose) in poses.iter().enumerate() {
        let c = box_corners(pose);
        let colour = BOX_COLOURS[i % BOX_COLOURS.len()];
        for a in 0..8usize {
            for bit in [1usize, 2, 4] {
                let b = a | bit;
                if b != a {
                    segment(&mut img, k, c[a], c[b], colour, w);
                }
            }
        }
        let len = 0.5 * pose.size.max_element().max(1e-3);
        let axes = [
            (pose.rotation.x_axis, [255, 0, 0]),
            (pose.rotation.y_axis, [0, 255, 0]),
            (pose.rotation.z_axis, [0, 0, 255]),
        ];
        for (axis, colour) in axes {
            segment(
                &mut img,
                k,
                pose.translation,
                pose.translation + axis * len,
                colour,
                w,
            );
        }
    }
    img
}

/// Opacity of the hypothesis of rank `r ≥ 1` in [`draw_hypotheses`]: 0.75, 0.45, 0.27, …
pub fn hypothesis_alpha(r: usize) -> f64 {
    0.75 * 0.6f64.powi(r.saturating_sub(1) as i32)
}

/// Draws ranked pose hypotheses: for each object (`objects[i]`, best first), the lower-ranked
/// hypotheses as box outlines in the object's colour, fading with rank
/// ([`hypothesis_alpha`], blended over the image), then the top hypotheses exactly as
/// [`draw_poses`] draws them. With one hypothesis per object this is [`draw_poses`].
pub fn draw_hypotheses(rgb: &RgbImage, k: &Intrinsics, objects: &[Vec<Pose9D>]) -> RgbImage {
    let mut img = rgb.clone();
    let w = thickness(&img);
    for (i, hyps) in objects.iter().enumerate() {
        let colour = BOX_COLOURS[i % BOX_COLOURS.len()];
        for (r, pose) in hyps.iter().enumerate().skip(1).rev() {
            let mut layer = img.clone();
            let c = box_corners(pose);
            for a in 0..8usize {
                for bit in [1usize, 2, 4] {
                    if a & bit == 0 {
                        segment(&mut layer, k, c[a], c[a | bit], colour, w);
                    }
                }
            }
            let alpha = hypothesis_alpha(r);
            for (d, l) in img.data.iter_mut().zip(&layer.data) {
                if d != l {
                    *d = (f64::from(*d) * (1.0 - alpha) + f64::from(*l) * alpha).round() as u8;
                }
            }
        }
    }
    let tops: Vec<Pose9D> = objects.iter().filter_map(|h| h.first().copied()).collect();
    draw_poses(&img, k, &tops)
}

/// A 3D segment, clipped to `z ≥ 1 cm`, projected and drawn.
fn segment(img: &mut RgbImage, k: &Intrinsics, a: DVec3, b: DVec3, c: [u8; 3], w: i64) {
    const ZMIN: f64 = 0.01;
    let (mut a, mut b) = (a, b);
    if !(a.is_finite() && b.is_finite()) || (a.z < ZMIN && b.z < ZMIN) {
        return;
    }
    if a.z < ZMIN {
        a = a + (b - a) * ((ZMIN - a.z) / (b.z - a.z));
    } else if b.z < ZMIN {
        b = b + (a - b) * ((ZMIN - b.z) / (a.z - b.z));
    }
    let p = |q: DVec3| (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy);
    line(img, p(a), p(b), c, w);
}

/// A 2D line, clipped to the image (Liang–Barsky), drawn as `w × w` squares every half pixel.
fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3], w: i64) {
    let (dx, dy) = (x1 - x0, y1 - y0);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let pad = w as f64;
    let bounds = [
        (-dx, x0 + pad),
        (dx, img.width as f64 - 1.0 + pad - x0),
        (-dy, y0 + pad),
        (dy, img.height as f64 - 1.0 + pad - y0),
    ];
    for (p, q) in bounds {
        if p == 0.0 {
            if q < 0.0 {
                return;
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
    if t0 > t1 {
        return;
    }
    let len = ((dx * dx + dy * dy).sqrt() * (t1 - t0)).max(1.0);
    let steps = (2.0 * len).ceil() as usize;
    let half = w / 2;
    for s in 0..=steps {
        let t = t0 + (t1 - t0) * s as f64 / steps as f64;
        let (x, y) = ((x0 + dx * t).round() as i64, (y0 + dy * t).round() as i64);
        for yy in y - half..=y + half {
            for xx in x - half..=x + half {
                if xx >= 0 && yy >= 0 && (xx as usize) < img.width && (yy as usize) < img.height {
                    let i = (yy as usize * img.width + xx as usize) * 3;
                    img.data[i..i + 3].copy_from_slice(&c);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    #[test]
    fn draws_box_and_axes_in_view() {
        let rgb = RgbImage::from_raw(64, 48, vec![0; 64 * 48 * 3]).unwrap();
        let k = Intrinsics::new(60.0, 60.0, 31.5, 23.5).unwrap();
        let pose = Pose9D::new(
            DMat3::IDENTITY,
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.3, 0.2, 0.1),
        );
        let out = draw_poses(&rgb, &k, &[pose]);
        assert_ne!(out.data, rgb.data);
        // The x axis runs from the centre (31.5, 23.5) to the right in red.
        assert_eq!(out.pixel(36, 24), [255, 0, 0]);
        // A pose behind the camera draws nothing.
        let behind = Pose9D::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, -1.0), pose.size);
        assert_eq!(draw_poses(&rgb, &k, &[behind]).data, rgb.data);
    }

    #[test]
    fn hypotheses_fade_behind_the_top_pose() {
        let rgb = RgbImage::from_raw(64, 48, vec![0; 64 * 48 * 3]).unwrap();
        let k = Intrinsics::new(60.0, 60.0, 31.5, 23.5).unwrap();
        let top = Pose9D::new(
            DMat3::IDENTITY,
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.3, 0.2, 0.1),
        );
        // One hypothesis per object: exactly draw_poses.
        let one = draw_hypotheses(&rgb, &k, &[vec![top]]);
        assert_eq!(one.data, draw_poses(&rgb, &k, &[top]).data);
        // A second, shifted hypothesis: its far edge is the object colour at 75 % over black.
        let alt = Pose9D::new(DMat3::IDENTITY, DVec3::new(0.25, 0.0, 1.0), top.size);
        let two = draw_hypotheses(&rgb, &k, &[vec![top, alt]]);
        // Right edge of alt: x = 31.5 + 60 · 0.4 / 1.05 ≈ 54.4 (front face at z = 1.05).
        let c = BOX_COLOURS[0];
        let faded = c.map(|v| (f64::from(v) * 0.75).round() as u8);
        assert_eq!(two.pixel(54, 23), faded);
        assert_eq!(one.pixel(54, 23), [0, 0, 0]);
    }
}
