//! One builder per category: parts placed in build metres with random proportions, colours and
//! marks, then normalised into the canonical frame (module docs of [`super`]).

use glam::{DMat3, DVec3};

use super::super::RngExt;
use super::{Category, Part, Primitive, Shape, Texture};

/// A random object of `category` ([`Shape::random`]).
pub(super) fn build<R: RngExt + ?Sized>(category: Category, rng: &mut R) -> Shape {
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
