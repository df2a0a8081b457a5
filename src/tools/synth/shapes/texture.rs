//! Solid textures of the object models, evaluated in a part's texture frame (build metres), and
//! the lattice hash and value noise they share with the renderer. Each texture respects the
//! symmetry its category declares (module docs of [`super`]).

use glam::DVec3;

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glyph_is_asymmetric() {
        assert!(in_glyph(-0.4, 0.0));
        assert!(!in_glyph(0.4, 0.0));
        assert!(in_glyph(0.4, 0.5));
        assert!(!in_glyph(0.4, -0.5));
    }
}
