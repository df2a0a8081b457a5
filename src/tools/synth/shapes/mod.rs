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
//!
//! - this file: the catalogue ([`Category`], with each category's symmetry) and the finished
//!   model ([`Shape`], its parts, size, diameter and albedo);
//! - [`primitive`]: the analytic primitives and their bounds;
//! - [`texture`]: the solid textures and the hash / value noise they (and the renderer) use;
//! - `builders`: one builder per category, in build metres, normalised into the canonical frame.

mod builders;
pub mod primitive;
pub mod texture;

pub use primitive::Primitive;
pub use texture::Texture;
pub(crate) use texture::{hash01, value_noise3};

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
        builders::build(category, rng)
    }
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
}
