//! Procedural object models for the synthetic generator: ten categories built from analytic
//! primitives (oriented boxes, cone-frustum surfaces of revolution, annuli, capsules), each with a
//! canonical frame, a declared symmetry and a solid texture.
//!
//! Canonical frame (CONVENTIONS §1): the object's tight axis-aligned box is centred at the origin; `+y` is
//! up (the revolution axis of revolved shapes, and the table normal when the object stands on it);
//! `+z` is the front (the glyph side of boxes, the screen side of laptops, the open side of chairs);
//! `+x = y × z`. The geometry is stored in NOCS units — the tight box scaled so its longest side is 1 —
//! so a ray hit point in this frame *is* the NOCS coordinate; `gamma` (metres per unit, `γ = max(s)`)
//! turns it into metres.
//!
//! Symmetries follow BOP `models_info.json`: `None`, a list of discrete rotations (the non-identity
//! elements of the group), or continuous rotation about the `y` axis through the origin. Textures are
//! chosen so that the declared symmetry is exact for colour too (revolved objects only get
//! textures that depend on height and radius; the brick gets a texture that depends on |x|, |y|, |z|),
//! and asymmetric objects get marks that make their front recognisable.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::RngExt;
use crate::geometry::Symmetry;

/// Object categories of the generator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Cuboid package with an asymmetric glyph on its front face (no symmetry).
    Box,
    /// Cuboid with a mirror-symmetric checker texture (180° rotations about x, y and z).
    Brick,
    /// Cylinder with caps (continuous about y).
    Can,
    /// Revolved bottle profile with shoulder, neck and cap (continuous about y).
    Bottle,
    /// Thin revolved shell (continuous about y).
    Bowl,
    /// Revolved cup with a handle on +x (no symmetry).
    Mug,
    /// Base and lid boxes hinged at the back, screen facing +z (no symmetry).
    Laptop,
    /// Cone with a base disk (continuous about y).
    Cone,
    /// Seat, four legs and a backrest at −z (no symmetry).
    Chair,
    /// L-shaped part: a plate along x and an upright plate at +x of different lengths (no symmetry).
    LBracket,
}

impl Category {
    /// All categories, in a fixed order (the order used for random draws).
    pub const ALL: [Category; 10] = [
        Category::Box,
        Category::Brick,
        Category::Can,
        Category::Bottle,
        Category::Bowl,
        Category::Mug,
        Category::Laptop,
        Category::Cone,
        Category::Chair,
        Category::LBracket,
    ];

    /// The snake_case name used in files.
    pub fn name(self) -> &'static str {
        match self {
            Category::Box => "box",
            Category::Brick => "brick",
            Category::Can => "can",
            Category::Bottle => "bottle",
            Category::Bowl => "bowl",
            Category::Mug => "mug",
            Category::Laptop => "laptop",
            Category::Cone => "cone",
            Category::Chair => "chair",
            Category::LBracket => "l_bracket",
        }
    }

    /// The symmetry every object of this category has (geometry and texture).
    pub fn symmetry(self) -> Symmetry {
        use std::f64::consts::PI;
        match self {
            Category::Can | Category::Bottle | Category::Bowl | Category::Cone => {
                Symmetry::y_continuous()
            }
            Category::Brick => Symmetry::discrete(&[
                DMat3::from_rotation_x(PI),
                DMat3::from_rotation_y(PI),
                DMat3::from_rotation_z(PI),
            ]),
            _ => Symmetry::none(),
        }
    }
}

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
    fn transformed(&self, shift: DVec3, scale: f64) -> Primitive {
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
    fn boundary_points(&self, out: &mut Vec<DVec3>) {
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

/// A solid texture, evaluated at a point of the part's texture frame (build metres).
#[derive(Clone, Debug, PartialEq)]
pub enum Texture {
    /// One colour.
    Solid(DVec3),
    /// Colour bands along `y`: `colors[i]` below `breaks[i]`, the last colour above every break.
    BandsY {
        breaks: Vec<f64>,
        colors: Vec<DVec3>,
    },
    /// Concentric rings in the radius `√(x² + z²)`, alternating `a`, `b` every `period`.
    Rings { a: DVec3, b: DVec3, period: f64 },
    /// 3D checker of |x|, |y|, |z| (symmetric under 180° rotations about every axis).
    MirrorChecker { a: DVec3, b: DVec3, cell: f64 },
    /// Per-face colours of a box with half extents `half` (+x, −x, +y, −y, +z, −z) and, when
    /// `glyph` is set, an "F" glyph of that colour on the +z face (asymmetric under any rotation).
    Faces {
        half: DVec3,
        colors: [DVec3; 6],
        glyph: Option<DVec3>,
    },
    /// Laptop base: a key grid on the +y face, `body` elsewhere.
    Keyboard {
        half: DVec3,
        body: DVec3,
        key: DVec3,
    },
    /// Laptop lid: a screen with a vertical gradient on the −y face, `body` elsewhere, and a small
    /// logo mark on the +y face.
    Screen {
        half: DVec3,
        body: DVec3,
        top: DVec3,
        bottom: DVec3,
    },
    /// Smooth value noise between `a` and `b` (only used on asymmetric objects).
    Speckle {
        a: DVec3,
        b: DVec3,
        scale: f64,
        seed: u32,
    },
}

impl Texture {
    /// The albedo at `q` (texture-frame point) in [0, 1]³.
    pub fn albedo(&self, q: DVec3) -> DVec3 {
        match self {
            Texture::Solid(c) => *c,
            Texture::BandsY { breaks, colors } => {
                let i = breaks.iter().take_while(|&&b| q.y >= b).count();
                colors[i.min(colors.len().saturating_sub(1))]
            }
            Texture::Rings { a, b, period } => {
                let r = (q.x * q.x + q.z * q.z).sqrt();
                if ((r / period).floor() as i64) % 2 == 0 {
                    *a
                } else {
                    *b
                }
            }
            Texture::MirrorChecker { a, b, cell } => {
                let k = |v: f64| (v.abs() / cell).floor() as i64;
                if (k(q.x) + k(q.y) + k(q.z)) % 2 == 0 {
                    *a
                } else {
                    *b
                }
            }
            Texture::Faces {
                half,
                colors,
                glyph,
            } => {
                let (face, u, v) = face_coords(q, *half);
                if face == 4
                    && let Some(g) = glyph
                    && in_glyph(u, v)
                {
                    return *g;
                }
                colors[face]
            }
            Texture::Keyboard { half, body, key } => {
                let (face, _, _) = face_coords(q, *half);
                if face == 2 {
                    // Keys on the front 55% of the deck (z > −0.1 · depth), 14 × 5 grid.
                    let u = (q.x / half.x + 1.0) * 0.5;
                    let w = (q.z / half.z + 1.0) * 0.5;
                    if (0.06..0.94).contains(&u) && (0.35..0.75).contains(&w) {
                        let fu = (u - 0.06) / 0.88 * 14.0;
                        let fw = (w - 0.35) / 0.4 * 5.0;
                        if fu.fract() > 0.12 && fw.fract() > 0.15 {
                            return *key;
                        }
                    }
                    if (0.35..0.65).contains(&u) && (0.8..0.95).contains(&w) {
                        return *body * 0.8; // touchpad
                    }
                }
                *body
            }
            Texture::Screen {
                half,
                body,
                top,
                bottom,
            } => {
                let (face, u, v) = face_coords(q, *half);
                if face == 3 && u.abs() < 0.92 && v.abs() < 0.9 {
                    // Lid-local z runs from the hinge (−) to the top edge (+).
                    let s = (q.z / half.z + 1.0) * 0.5;
                    return bottom.lerp(*top, s.clamp(0.0, 1.0));
                }
                if face == 2 && (q.x / half.x).hypot(q.z / half.z) < 0.12 {
                    return DVec3::splat(0.85);
                }
                *body
            }
            Texture::Speckle { a, b, scale, seed } => {
                let n = value_noise3(q / *scale, *seed);
                a.lerp(*b, n)
            }
        }
    }
}

/// Which face of a box with half extents `half` the local point `q` lies on (+x, −x, +y, −y, +z, −z
/// = 0..6), with face coordinates `(u, v)` in [−1, 1] (for ±z faces: u = x, v = y; for ±y: u = x,
/// v = z; for ±x: u = z, v = y).
fn face_coords(q: DVec3, half: DVec3) -> (usize, f64, f64) {
    let n = q / half;
    let a = n.abs();
    if a.x >= a.y && a.x >= a.z {
        (if n.x > 0.0 { 0 } else { 1 }, n.z, n.y)
    } else if a.y >= a.z {
        (if n.y > 0.0 { 2 } else { 3 }, n.x, n.z)
    } else {
        (if n.z > 0.0 { 4 } else { 5 }, n.x, n.y)
    }
}

/// An "F" in face coordinates (u right, v up).
fn in_glyph(u: f64, v: f64) -> bool {
    let stem = (-0.55..-0.25).contains(&u) && (-0.7..0.7).contains(&v);
    let top = (-0.55..0.55).contains(&u) && (0.4..0.7).contains(&v);
    let mid = (-0.55..0.25).contains(&u) && (-0.12..0.16).contains(&v);
    stem || top || mid
}

/// Integer hash to [0, 1).
pub(crate) fn hash01(x: i64, y: i64, z: i64, seed: u32) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ (seed as u64).wrapping_mul(0x27D4_EB2F_1656_67C5);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    h = h.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth (trilinear, smoothstep-weighted) value noise in [0, 1].
pub(crate) fn value_noise3(p: DVec3, seed: u32) -> f64 {
    let f = p.floor();
    let (ix, iy, iz) = (f.x as i64, f.y as i64, f.z as i64);
    let t = p - f;
    let s = t * t * (DVec3::splat(3.0) - 2.0 * t);
    let mut acc = 0.0;
    for c in 0..8 {
        let (dx, dy, dz) = ((c & 1) as i64, ((c >> 1) & 1) as i64, ((c >> 2) & 1) as i64);
        let w = (if dx == 1 { s.x } else { 1.0 - s.x })
            * (if dy == 1 { s.y } else { 1.0 - s.y })
            * (if dz == 1 { s.z } else { 1.0 - s.z });
        acc += w * hash01(ix + dx, iy + dy, iz + dz, seed);
    }
    acc
}

/// One textured primitive of a shape.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    /// Geometry in NOCS units (canonical frame).
    pub prim: Primitive,
    pub texture: Texture,
    /// Texture frame in build metres: `q = tex_rot^T (p_build − tex_origin)`.
    tex_origin: DVec3,
    tex_rot: DMat3,
    /// Specular strength of the material.
    pub shininess: f64,
}

/// A finished object model in its canonical frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Shape {
    pub category: Category,
    pub parts: Vec<Part>,
    /// Tight-box extents in NOCS units (largest component exactly 1).
    pub extent: DVec3,
    /// Metres per NOCS unit, `γ = max(size_m)`.
    pub gamma: f64,
    pub symmetry: Symmetry,
    /// `p_build = p_nocs · build_scale + build_offset` (texture coordinates).
    build_scale: f64,
    build_offset: DVec3,
}

impl Shape {
    /// Full metric extents of the tight box along the object axes (m).
    pub fn size_m(&self) -> DVec3 {
        self.extent * self.gamma
    }

    /// Albedo of part `part` at the canonical (NOCS) point `p`.
    pub fn albedo(&self, part: usize, p: DVec3) -> DVec3 {
        let Some(pt) = self.parts.get(part) else {
            return DVec3::splat(0.5);
        };
        let pb = p * self.build_scale + self.build_offset;
        pt.texture
            .albedo(pt.tex_rot.transpose() * (pb - pt.tex_origin))
    }

    /// Largest distance between two boundary points, in metres (BOP `diameter`, up to sampling).
    pub fn diameter_m(&self) -> f64 {
        let mut pts = Vec::new();
        for p in &self.parts {
            p.prim.boundary_points(&mut pts);
        }
        let mut best: f64 = 0.0;
        for (i, a) in pts.iter().enumerate() {
            for b in &pts[i + 1..] {
                best = best.max(a.distance_squared(*b));
            }
        }
        best.sqrt() * self.gamma
    }

    /// Draws a random object of `category` (sizes in metres, longest side within 3–60 cm).
    pub fn random<R: RngExt + ?Sized>(category: Category, rng: &mut R) -> Shape {
        let mut b = Builder::default();
        match category {
            Category::Box => build_box(&mut b, rng),
            Category::Brick => build_brick(&mut b, rng),
            Category::Can => build_can(&mut b, rng),
            Category::Bottle => build_bottle(&mut b, rng),
            Category::Bowl => build_bowl(&mut b, rng),
            Category::Mug => build_mug(&mut b, rng),
            Category::Laptop => build_laptop(&mut b, rng),
            Category::Cone => build_cone(&mut b, rng),
            Category::Chair => build_chair(&mut b, rng),
            Category::LBracket => build_lbracket(&mut b, rng),
        }
        b.finish(category)
    }
}

/// Collects parts in build metres, then normalises them into the canonical frame.
#[derive(Default)]
struct Builder {
    parts: Vec<(Primitive, Texture, DVec3, DMat3, f64)>,
    shininess: f64,
}

impl Builder {
    fn cuboid(&mut self, center: DVec3, rot: DMat3, half: DVec3, tex: Texture) {
        self.parts.push((
            Primitive::Cuboid { center, rot, half },
            tex,
            center,
            rot,
            self.shininess,
        ));
    }

    /// Surfaces of revolution through the profile `(radius, height)` about the vertical through
    /// `base`: a frustum per sloped segment, an annulus per horizontal one; `tex(i)` textures segment i.
    fn profile(&mut self, base: DVec3, pts: &[(f64, f64)], tex: &dyn Fn(usize) -> Texture) {
        for (i, w) in pts.windows(2).enumerate() {
            let ((ra, ya), (rb, yb)) = (w[0], w[1]);
            let prim = if (ya - yb).abs() < 1e-12 {
                if (ra - rb).abs() < 1e-12 {
                    continue;
                }
                Primitive::Disk {
                    base,
                    y: ya,
                    r_in: ra.min(rb),
                    r_out: ra.max(rb),
                }
            } else if ya < yb {
                Primitive::Frustum {
                    base,
                    y0: ya,
                    y1: yb,
                    r0: ra,
                    r1: rb,
                }
            } else {
                Primitive::Frustum {
                    base,
                    y0: yb,
                    y1: ya,
                    r0: rb,
                    r1: ra,
                }
            };
            self.parts
                .push((prim, tex(i), base, DMat3::IDENTITY, self.shininess));
        }
    }

    fn capsule(&mut self, a: DVec3, b: DVec3, r: f64, tex: Texture) {
        self.parts.push((
            Primitive::Capsule { a, b, r },
            tex,
            DVec3::ZERO,
            DMat3::IDENTITY,
            self.shininess,
        ));
    }

    fn finish(self, category: Category) -> Shape {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for (p, ..) in &self.parts {
            let (a, b) = p.bounds();
            lo = lo.min(a);
            hi = hi.max(b);
        }
        let center = (lo + hi) * 0.5;
        let gamma = (hi - lo).max_element();
        let scale = 1.0 / gamma;
        let parts = self
            .parts
            .into_iter()
            .map(|(prim, texture, tex_origin, tex_rot, shininess)| Part {
                prim: prim.transformed(center, scale),
                texture,
                tex_origin,
                tex_rot,
                shininess,
            })
            .collect();
        Shape {
            category,
            parts,
            extent: (hi - lo) * scale,
            gamma,
            symmetry: category.symmetry(),
            build_scale: gamma,
            build_offset: center,
        }
    }
}

/// A saturated random colour (HSV with the given saturation/value ranges).
fn color<R: RngExt + ?Sized>(rng: &mut R, s: (f64, f64), v: (f64, f64)) -> DVec3 {
    let h = rng.uniform(0.0, 6.0);
    let s = rng.uniform(s.0, s.1);
    let v = rng.uniform(v.0, v.1);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    DVec3::new(r, g, b) + DVec3::splat(v - c)
}

fn bright<R: RngExt + ?Sized>(rng: &mut R) -> DVec3 {
    color(rng, (0.45, 0.95), (0.45, 0.95))
}

fn neutral<R: RngExt + ?Sized>(rng: &mut R) -> DVec3 {
    color(rng, (0.0, 0.2), (0.15, 0.9))
}

fn build_box<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let l = rng.uniform(0.05, 0.35);
    let half = DVec3::new(l, l * rng.uniform(0.3, 1.0), l * rng.uniform(0.25, 1.0)) * 0.5;
    let base = bright(rng);
    let colors = [
        base * 0.85,
        base * 0.75,
        base.lerp(DVec3::ONE, 0.5),
        base * 0.5,
        base,
        base * 0.6,
    ];
    let glyph = Some(DVec3::ONE - base * 0.9);
    b.shininess = rng.uniform(0.0, 0.3);
    b.cuboid(
        DVec3::ZERO,
        DMat3::IDENTITY,
        half,
        Texture::Faces {
            half,
            colors,
            glyph,
        },
    );
}

fn build_brick<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    // Three clearly different extents so the symmetry group is exactly the three 180° rotations.
    let l = rng.uniform(0.04, 0.25);
    let sy = rng.uniform(0.3, 0.55);
    let sz = rng.uniform(0.65, 0.85);
    let half = DVec3::new(l, l * sy, l * sz) * 0.5;
    b.shininess = 0.05;
    b.cuboid(
        DVec3::ZERO,
        DMat3::IDENTITY,
        half,
        Texture::MirrorChecker {
            a: bright(rng),
            b: neutral(rng),
            cell: l * rng.uniform(0.12, 0.3),
        },
    );
}

fn build_can<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let h = rng.uniform(0.06, 0.2);
    let r = rng.uniform(0.025, 0.06).min(h * 0.8);
    let label = bright(rng);
    let label2 = bright(rng);
    let metal = DVec3::splat(rng.uniform(0.6, 0.85));
    b.shininess = rng.uniform(0.3, 0.8);
    let body = Texture::BandsY {
        breaks: vec![0.08 * h, 0.45 * h, 0.55 * h, 0.92 * h],
        colors: vec![metal, label, label2, label, metal],
    };
    b.profile(DVec3::ZERO, &[(r, 0.0), (r, h)], &|_| body.clone());
    b.profile(DVec3::ZERO, &[(0.0, h), (r, h)], &|_| Texture::Rings {
        a: metal,
        b: metal * 0.7,
        period: r * 0.22,
    });
    b.profile(DVec3::ZERO, &[(0.0, 0.0), (r, 0.0)], &|_| {
        Texture::Solid(metal * 0.6)
    });
}

fn build_bottle<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let h = rng.uniform(0.12, 0.35);
    let r = rng.uniform(0.025, 0.05).min(h * 0.3);
    let rn = r * rng.uniform(0.3, 0.45);
    let rc = rn * 1.15;
    let y_body = h * rng.uniform(0.5, 0.65);
    let y_neck = h * rng.uniform(0.75, 0.82);
    let y_cap = h * 0.9;
    let glass = color(rng, (0.2, 0.7), (0.25, 0.7));
    let label = bright(rng);
    let cap = bright(rng);
    b.shininess = 0.9;
    let pts = [
        (0.0, 0.0),
        (r * 0.9, 0.0),
        (r, 0.01 * h),
        (r, y_body),
        ((r + rn) * 0.5, (y_body + y_neck) * 0.5 + 0.02 * h),
        (rn, y_neck),
        (rn, y_cap),
        (rc, y_cap),
        (rc, h),
        (0.0, h),
    ];
    let tex = Texture::BandsY {
        breaks: vec![0.2 * h, 0.5 * h, y_cap],
        colors: vec![glass, label, glass, cap],
    };
    b.profile(DVec3::ZERO, &pts, &|_| tex.clone());
}

fn build_bowl<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let rr = rng.uniform(0.05, 0.15);
    let h = rr * rng.uniform(0.4, 0.8);
    let rb = rr * rng.uniform(0.35, 0.55);
    let th = (rr * 0.04).max(0.002);
    let outside = bright(rng);
    let inside = outside.lerp(DVec3::ONE, rng.uniform(0.2, 0.8));
    b.shininess = rng.uniform(0.2, 0.7);
    const K: usize = 8;
    let prof = |y: f64, off: f64| rb + (rr - rb) * (y / h).powf(0.6) - off;
    let mut outer = vec![(0.0, 0.0), (rb, 0.0)];
    let mut inner = vec![(0.0, th), (prof(th, th), th)];
    for i in 1..=K {
        let y = h * i as f64 / K as f64;
        outer.push((prof(y, 0.0), y));
        let yi = th + (h - th) * i as f64 / K as f64;
        inner.push((prof(yi, th), yi));
    }
    let band = Texture::BandsY {
        breaks: vec![0.85 * h],
        colors: vec![outside, outside * 0.6],
    };
    b.profile(DVec3::ZERO, &outer, &|_| band.clone());
    b.profile(DVec3::ZERO, &inner, &|_| Texture::Solid(inside));
    b.profile(DVec3::ZERO, &[(rr - th, h), (rr, h)], &|_| {
        Texture::Solid(outside * 0.6)
    });
}

fn build_mug<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let h = rng.uniform(0.07, 0.14);
    let ro = rng.uniform(0.03, 0.05);
    let th = ro * 0.1;
    let ri = ro - th;
    let body = bright(rng);
    let band = neutral(rng);
    let inside = body.lerp(DVec3::ONE, 0.6);
    b.shininess = rng.uniform(0.3, 0.8);
    let outer_tex = Texture::BandsY {
        breaks: vec![0.6 * h, 0.72 * h],
        colors: vec![body, band, body],
    };
    b.profile(
        DVec3::ZERO,
        &[(0.0, 0.0), (ro, 0.0), (ro, h), (ri, h)],
        &|i| {
            if i == 0 {
                Texture::Solid(body * 0.7)
            } else {
                outer_tex.clone()
            }
        },
    );
    b.profile(DVec3::ZERO, &[(ri, h), (ri, th), (0.0, th)], &|_| {
        Texture::Solid(inside)
    });
    // Handle: a half ring of capsules in the x–y plane on the +x side.
    let a = h * rng.uniform(0.25, 0.35);
    let rh = h * rng.uniform(0.05, 0.08);
    // The end spheres sit in the wall without poking into the cup: x_end − rh ≥ ri.
    let c = DVec3::new((ri + rh).max(ro - 0.5 * rh), h * 0.5, 0.0);
    const SEG: usize = 6;
    let pt = |i: usize| {
        let ang = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * i as f64 / SEG as f64;
        c + DVec3::new(a * 1.1 * ang.cos(), a * ang.sin(), 0.0)
    };
    for i in 0..SEG {
        b.capsule(pt(i), pt(i + 1), rh, Texture::Solid(body * 0.9));
    }
}

fn build_laptop<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let w = rng.uniform(0.25, 0.4);
    let d = w * rng.uniform(0.62, 0.72);
    let hb = rng.uniform(0.01, 0.02);
    let tl = rng.uniform(0.005, 0.01);
    let open = rng.uniform(95.0f64, 130.0).to_radians();
    let body = neutral(rng);
    let key = body * 0.3;
    b.shininess = 0.2;
    let half_b = DVec3::new(w * 0.5, hb * 0.5, d * 0.5);
    b.cuboid(
        DVec3::new(0.0, hb * 0.5, 0.0),
        DMat3::IDENTITY,
        half_b,
        Texture::Keyboard {
            half: half_b,
            body,
            key,
        },
    );
    let rot = DMat3::from_rotation_x(-open);
    let hinge = DVec3::new(0.0, hb, -d * 0.5);
    let half_l = DVec3::new(w * 0.5, tl * 0.5, d * 0.5);
    let top = color(rng, (0.3, 0.9), (0.3, 0.9));
    let bottom = color(rng, (0.3, 0.9), (0.1, 0.5));
    b.cuboid(
        hinge + rot * DVec3::new(0.0, tl * 0.5, d * 0.5),
        rot,
        half_l,
        Texture::Screen {
            half: half_l,
            body,
            top,
            bottom,
        },
    );
}

fn build_cone<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let r = rng.uniform(0.03, 0.15);
    let h = (r * rng.uniform(1.2, 3.0)).min(0.45);
    let a = bright(rng);
    let c = DVec3::splat(rng.uniform(0.8, 0.95));
    let n = 2 + rng.below(3);
    let mut breaks = Vec::new();
    let mut colors = vec![a];
    for i in 0..n {
        let y0 = h * (0.2 + 0.6 * i as f64 / n as f64);
        breaks.push(y0);
        colors.push(c);
        breaks.push(y0 + 0.3 * h / n as f64);
        colors.push(a);
    }
    b.shininess = 0.15;
    let tex = Texture::BandsY { breaks, colors };
    b.profile(DVec3::ZERO, &[(r, 0.0), (0.0, h)], &|_| tex.clone());
    b.profile(DVec3::ZERO, &[(0.0, 0.0), (r, 0.0)], &|_| {
        Texture::Solid(a * 0.5)
    });
}

fn build_chair<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let total = rng.uniform(0.15, 0.6);
    let seat_h = total * rng.uniform(0.45, 0.55);
    let w = total * rng.uniform(0.45, 0.6);
    let d = w * rng.uniform(0.85, 1.1);
    let t = total * 0.04;
    let leg = total * 0.035;
    let wood = color(rng, (0.3, 0.7), (0.3, 0.8));
    let cushion = bright(rng);
    b.shininess = 0.1;
    let id = DMat3::IDENTITY;
    let seat_half = DVec3::new(w * 0.5, t * 0.5, d * 0.5);
    b.cuboid(
        DVec3::new(0.0, seat_h - t * 0.5, 0.0),
        id,
        seat_half,
        Texture::Faces {
            half: seat_half,
            colors: [wood, wood, cushion, wood * 0.7, wood * 1.1, wood * 0.8],
            glyph: None,
        },
    );
    let lh = seat_h - t;
    for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let c = DVec3::new(
            sx * (w * 0.5 - leg * 0.5),
            lh * 0.5,
            sz * (d * 0.5 - leg * 0.5),
        );
        b.cuboid(
            c,
            id,
            DVec3::new(leg, lh, leg) * 0.5,
            Texture::Solid(wood * 0.8),
        );
    }
    // Backrest on the −z side: two posts and a panel.
    let bh = total - seat_h;
    let panel_half = DVec3::new(w * 0.5, bh * 0.25, t * 0.5);
    b.cuboid(
        DVec3::new(0.0, total - bh * 0.25, -d * 0.5 + t * 0.5),
        id,
        panel_half,
        Texture::Faces {
            half: panel_half,
            colors: [wood, wood, wood, wood, cushion, wood * 0.7],
            glyph: None,
        },
    );
    for sx in [-1.0, 1.0] {
        b.cuboid(
            DVec3::new(
                sx * (w * 0.5 - leg * 0.5),
                seat_h + bh * 0.5,
                -d * 0.5 + leg * 0.5,
            ),
            id,
            DVec3::new(leg, bh, leg) * 0.5,
            Texture::Solid(wood * 0.9),
        );
    }
}

fn build_lbracket<R: RngExt + ?Sized>(b: &mut Builder, rng: &mut R) {
    let lx = rng.uniform(0.06, 0.2);
    let ly = lx * rng.uniform(0.4, 0.75);
    let dz = lx * rng.uniform(0.3, 0.8);
    let t = lx * rng.uniform(0.08, 0.15);
    let c = bright(rng);
    let mark = DVec3::ONE - c * 0.8;
    b.shininess = rng.uniform(0.1, 0.6);
    let id = DMat3::IDENTITY;
    let h1 = DVec3::new(lx * 0.5, t * 0.5, dz * 0.5);
    b.cuboid(
        DVec3::new(lx * 0.5, t * 0.5, 0.0),
        id,
        h1,
        Texture::Faces {
            half: h1,
            colors: [c, c * 0.8, c.lerp(DVec3::ONE, 0.3), c * 0.5, c, c * 0.7],
            glyph: Some(mark),
        },
    );
    let h2 = DVec3::new(t * 0.5, (ly - t) * 0.5, dz * 0.5);
    b.cuboid(
        DVec3::new(lx - t * 0.5, t + (ly - t) * 0.5, 0.0),
        id,
        h2,
        Texture::Faces {
            half: h2,
            colors: [
                c * 0.9,
                c * 0.6,
                c.lerp(DVec3::ONE, 0.3),
                c * 0.5,
                c * 0.95,
                c * 0.7,
            ],
            glyph: Some(mark),
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    #[test]
    fn every_category_is_centred_and_within_3_to_60_cm() {
        let mut rng = seeded(3);
        for cat in Category::ALL {
            for _ in 0..50 {
                let s = Shape::random(cat, &mut rng);
                let mut lo = DVec3::splat(f64::INFINITY);
                let mut hi = DVec3::splat(f64::NEG_INFINITY);
                for p in &s.parts {
                    let (a, b) = p.prim.bounds();
                    lo = lo.min(a);
                    hi = hi.max(b);
                }
                assert!((lo + hi).abs().max_element() < 1e-12, "{cat:?} not centred");
                assert!(((hi - lo).max_element() - 1.0).abs() < 1e-12);
                assert!((s.extent - (hi - lo)).abs().max_element() < 1e-12);
                let l = s.size_m().max_element();
                assert!((0.03..=0.6).contains(&l), "{cat:?} longest side {l}");
                assert!((s.gamma - l).abs() < 1e-12);
                let diam = s.diameter_m();
                assert!(diam >= l - 1e-9 && diam <= s.size_m().length() + 1e-9);
            }
        }
    }

    #[test]
    fn glyph_is_asymmetric() {
        assert!(in_glyph(-0.4, 0.0));
        assert!(!in_glyph(0.4, 0.0));
        assert!(in_glyph(0.4, 0.5));
        assert!(!in_glyph(0.4, -0.5));
    }
}
