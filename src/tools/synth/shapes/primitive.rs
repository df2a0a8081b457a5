//! The analytic primitives of the object models (oriented boxes, cone-frustum surfaces of
//! revolution, annuli, capsules): their bounds, the normalisation into the canonical frame and
//! boundary samples for the diameter. Ray intersection is the renderer's (`super::super::render`).

use glam::{DMat3, DVec3};

/// An analytic surface primitive, in the frame where it is stored (build metres or NOCS units).
#[derive(Clone, Debug, PartialEq)]
pub enum Primitive {
    /// Oriented box: points `center + rot · l` with `|l_i| ≤ half_i`.
    Cuboid {
        center: DVec3,
        rot: DMat3,
        half: DVec3,
    },
    /// Lateral surface of a cone frustum about the vertical line through `base`: radius `r0` at
    /// height `base.y + y0`, `r1` at `base.y + y1` (`y0 < y1`), linear in between; open ends.
    Frustum {
        base: DVec3,
        y0: f64,
        y1: f64,
        r0: f64,
        r1: f64,
    },
    /// Horizontal annulus (or disk when `r_in = 0`) at height `base.y + y`, centred on `base`'s vertical.
    Disk {
        base: DVec3,
        y: f64,
        r_in: f64,
        r_out: f64,
    },
    /// All points within `r` of the segment `a`–`b`.
    Capsule { a: DVec3, b: DVec3, r: f64 },
}

impl Primitive {
    /// Axis-aligned bounds `(min, max)` — exact for every primitive kind.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match *self {
            Primitive::Cuboid { center, rot, half } => {
                let ext = rot.x_axis.abs() * half.x
                    + rot.y_axis.abs() * half.y
                    + rot.z_axis.abs() * half.z;
                (center - ext, center + ext)
            }
            Primitive::Frustum {
                base,
                y0,
                y1,
                r0,
                r1,
            } => {
                let r = r0.max(r1);
                (
                    DVec3::new(base.x - r, base.y + y0, base.z - r),
                    DVec3::new(base.x + r, base.y + y1, base.z + r),
                )
            }
            Primitive::Disk { base, y, r_out, .. } => (
                DVec3::new(base.x - r_out, base.y + y, base.z - r_out),
                DVec3::new(base.x + r_out, base.y + y, base.z + r_out),
            ),
            Primitive::Capsule { a, b, r } => {
                (a.min(b) - DVec3::splat(r), a.max(b) + DVec3::splat(r))
            }
        }
    }

    /// The same primitive after `p ↦ (p − shift) · scale`.
    pub(super) fn transformed(&self, shift: DVec3, scale: f64) -> Primitive {
        let map = |p: DVec3| (p - shift) * scale;
        match *self {
            Primitive::Cuboid { center, rot, half } => Primitive::Cuboid {
                center: map(center),
                rot,
                half: half * scale,
            },
            Primitive::Frustum {
                base,
                y0,
                y1,
                r0,
                r1,
            } => Primitive::Frustum {
                base: map(base),
                y0: y0 * scale,
                y1: y1 * scale,
                r0: r0 * scale,
                r1: r1 * scale,
            },
            Primitive::Disk {
                base,
                y,
                r_in,
                r_out,
            } => Primitive::Disk {
                base: map(base),
                y: y * scale,
                r_in: r_in * scale,
                r_out: r_out * scale,
            },
            Primitive::Capsule { a, b, r } => Primitive::Capsule {
                a: map(a),
                b: map(b),
                r: r * scale,
            },
        }
    }

    /// Points on the primitive's boundary that include its extreme points (for the diameter).
    pub(super) fn boundary_points(&self, out: &mut Vec<DVec3>) {
        const N: usize = 48;
        let ring = |out: &mut Vec<DVec3>, c: DVec3, r: f64| {
            for i in 0..N {
                let a = i as f64 * std::f64::consts::TAU / N as f64;
                out.push(c + DVec3::new(r * a.cos(), 0.0, r * a.sin()));
            }
        };
        match *self {
            Primitive::Cuboid { center, rot, half } => {
                for i in 0..8 {
                    let s = DVec3::new(
                        if i & 1 == 0 { -1.0 } else { 1.0 },
                        if i & 2 == 0 { -1.0 } else { 1.0 },
                        if i & 4 == 0 { -1.0 } else { 1.0 },
                    );
                    out.push(center + rot * (s * half));
                }
            }
            Primitive::Frustum {
                base,
                y0,
                y1,
                r0,
                r1,
            } => {
                ring(out, base + DVec3::Y * y0, r0);
                ring(out, base + DVec3::Y * y1, r1);
            }
            Primitive::Disk { base, y, r_out, .. } => ring(out, base + DVec3::Y * y, r_out),
            Primitive::Capsule { a, b, r } => {
                for c in [a, b] {
                    for d in [DVec3::X, DVec3::Y, DVec3::Z] {
                        out.push(c + d * r);
                        out.push(c - d * r);
                    }
                }
            }
        }
    }
}
