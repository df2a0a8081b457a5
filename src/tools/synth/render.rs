//! Exact ray casting of a synthetic scene (objects on a table over a floor) into colour, depth,
//! instance ids, NOCS coordinates and per-object full silhouettes.
//!
//! Every primitive is intersected analytically (slab test for boxes, a quadratic per cone frustum,
//! planes for annuli, the closed-form capsule test), so depth, masks and NOCS are exact up to f64
//! rounding. Camera rays use the CONVENTIONS §1 pixel convention: the ray of pixel (u, v) passes through
//! `((u − cx)/fx, (v − cy)/fy, 1)`, so the hit parameter *is* the depth `z`. Rays are mapped into an
//! object's canonical frame as `o' = Rᵀ(o − t)/γ`, `d' = Rᵀd/γ` (same parameter), where the hit
//! point is the NOCS coordinate directly.
//!
//! Shading: Lambert + Blinn–Phong from one directional light with cast shadows from the objects,
//! plus ambient; edges of objects are supersampled 3×3 for the colour image only.

use glam::{DMat3, DVec3};

use super::shapes::{Primitive, Shape, hash01, value_noise3};

/// Pinhole intrinsics (pixels) and image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// Row-major 3×3 camera matrix.
    pub fn k_row_major(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// Ray direction (z = 1) through pixel coordinates (u, v) (pixel centres at integers).
    pub fn ray(&self, u: f64, v: f64) -> DVec3 {
        DVec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Projects a camera-frame point to pixel coordinates.
    pub fn project(&self, p: DVec3) -> (f64, f64) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }
}

/// An object placed in the camera frame: `p_cam = rotation · p_obj + translation` (metres).
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedObject {
    pub shape: Shape,
    pub rotation: DMat3,
    pub translation: DVec3,
}

/// The table, floor and lighting, in the camera frame of one view.
#[derive(Clone, Debug, PartialEq)]
pub struct Environment {
    /// `camera_from_world` rotation and translation; the world frame has the table top at `y = 0`
    /// and `+y` up.
    pub rotation: DMat3,
    pub translation: DVec3,
    /// Half extents of the table top along world x and z (m).
    pub table_half: (f64, f64),
    /// World height of the floor (negative, m).
    pub floor_y: f64,
    pub table_a: DVec3,
    pub table_b: DVec3,
    /// Table texture: 0 wood, 1 tiles, 2 speckle.
    pub table_kind: u32,
    pub floor_color: DVec3,
    pub background: DVec3,
    /// Direction towards the light, camera frame, unit.
    pub light_dir: DVec3,
    pub light_color: DVec3,
    pub ambient: f64,
    pub seed: u32,
}

/// What one view renders to (row-major, `width · height` entries each).
#[derive(Clone, Debug, PartialEq)]
pub struct RenderBuffers {
    pub width: u32,
    pub height: u32,
    /// Linear-ish colour in [0, 1].
    pub rgb: Vec<[f32; 3]>,
    /// Exact depth `z` (m); 0 where the ray hits nothing.
    pub depth: Vec<f32>,
    /// 0 for background, k + 1 for object k.
    pub instance: Vec<u16>,
    /// NOCS coordinate of the visible surface (zeros off objects).
    pub nocs: Vec<[f32; 3]>,
    /// |cos| of the angle between the surface normal and the viewing ray (0 off surfaces).
    pub cos_view: Vec<f32>,
    /// True where a structured-light projector offset by the baseline cannot see the surface.
    pub projector_shadow: Vec<bool>,
    /// Unoccluded silhouette of every object (including the part outside the image).
    pub full: Vec<Silhouette>,
}

/// An object's unoccluded silhouette on a pixel rectangle that may extend outside the image.
#[derive(Clone, Debug, PartialEq)]
pub struct Silhouette {
    pub x0: i64,
    pub y0: i64,
    pub w: i64,
    pub h: i64,
    pub bits: Vec<bool>,
}

impl Silhouette {
    /// Whether pixel (u, v) is covered.
    pub fn get(&self, u: i64, v: i64) -> bool {
        let (x, y) = (u - self.x0, v - self.y0);
        x >= 0 && y >= 0 && x < self.w && y < self.h && self.bits[(y * self.w + x) as usize]
    }

    /// Tight bounding box `[x, y, w, h]` of the covered pixels (unclipped), or `[-1, -1, 0, 0]`.
    pub fn bbox(&self) -> [i64; 4] {
        let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for y in 0..self.h {
            for x in 0..self.w {
                if self.bits[(y * self.w + x) as usize] {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
        if x0 > x1 {
            return [-1, -1, 0, 0];
        }
        [self.x0 + x0, self.y0 + y0, x1 - x0 + 1, y1 - y0 + 1]
    }

    /// Number of covered pixels (inside and outside the image).
    pub fn count(&self) -> usize {
        self.bits.iter().filter(|&&b| b).count()
    }
}

/// Nearest intersection of the ray `o + t d` (t in (tmin, tmax)) with a primitive: `(t, normal)`
/// with the normal facing the ray origin (surfaces are two-sided).
pub fn intersect(
    prim: &Primitive,
    o: DVec3,
    d: DVec3,
    tmin: f64,
    tmax: f64,
) -> Option<(f64, DVec3)> {
    let hit = match *prim {
        Primitive::Cuboid { center, rot, half } => {
            let rt = rot.transpose();
            let ol = rt * (o - center);
            let dl = rt * d;
            let mut t0 = f64::NEG_INFINITY;
            let mut t1 = f64::INFINITY;
            let mut n0 = DVec3::ZERO;
            let mut n1 = DVec3::ZERO;
            for i in 0..3 {
                let (oi, di, hi) = (ol[i], dl[i], half[i]);
                let mut axis = DVec3::ZERO;
                axis[i] = 1.0;
                if di.abs() < 1e-300 {
                    if oi.abs() > hi {
                        return None;
                    }
                    continue;
                }
                let ta = (-hi - oi) / di;
                let tb = (hi - oi) / di;
                let (tn, tf, nn) = if ta < tb {
                    (ta, tb, -axis)
                } else {
                    (tb, ta, axis)
                };
                if tn > t0 {
                    t0 = tn;
                    n0 = nn;
                }
                if tf < t1 {
                    t1 = tf;
                    n1 = -nn;
                }
            }
            if t0 > t1 {
                return None;
            }
            if t0 > tmin && t0 < tmax {
                Some((t0, rot * n0))
            } else if t1 > tmin && t1 < tmax {
                Some((t1, rot * n1))
            } else {
                None
            }
        }
        Primitive::Frustum {
            base,
            y0,
            y1,
            r0,
            r1,
        } => {
            let ol = o - base;
            let k = (r1 - r0) / (y1 - y0);
            let c = r0 - k * y0;
            let ry = k * ol.y + c;
            let a = d.x * d.x + d.z * d.z - k * k * d.y * d.y;
            let b = 2.0 * (ol.x * d.x + ol.z * d.z - k * d.y * ry);
            let cc = ol.x * ol.x + ol.z * ol.z - ry * ry;
            let mut roots = [f64::NAN; 2];
            if a.abs() < 1e-14 * (d.length_squared() + 1e-300) {
                if b.abs() > 0.0 {
                    roots[0] = -cc / b;
                }
            } else {
                let disc = b * b - 4.0 * a * cc;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                // Numerically stable pair of roots.
                let q = -0.5 * (b + b.signum() * sq);
                let (ra, rb) = (q / a, if q != 0.0 { cc / q } else { -b / (2.0 * a) });
                roots = if ra < rb { [ra, rb] } else { [rb, ra] };
            }
            let mut out = None;
            for t in roots {
                if !(t > tmin && t < tmax) {
                    continue;
                }
                let p = ol + d * t;
                if p.y < y0 || p.y > y1 {
                    continue;
                }
                let rr = k * p.y + c;
                if rr < 0.0 {
                    continue;
                }
                out = Some((t, DVec3::new(p.x, -k * rr, p.z)));
                break;
            }
            out
        }
        Primitive::Disk {
            base,
            y,
            r_in,
            r_out,
        } => {
            if d.y.abs() < 1e-300 {
                return None;
            }
            let t = (base.y + y - o.y) / d.y;
            if !(t > tmin && t < tmax) {
                return None;
            }
            let p = o + d * t - base;
            let r2 = p.x * p.x + p.z * p.z;
            if r2 > r_out * r_out || r2 < r_in * r_in {
                return None;
            }
            Some((t, DVec3::Y))
        }
        Primitive::Capsule { a, b, r } => capsule(o, d, a, b, r, tmin, tmax),
    };
    hit.map(|(t, n)| {
        let n = n.normalize_or(DVec3::Y);
        (t, if n.dot(d) > 0.0 { -n } else { n })
    })
}

/// Ray–capsule intersection (closed form: the cylinder body, then the end spheres).
fn capsule(
    o: DVec3,
    d: DVec3,
    pa: DVec3,
    pb: DVec3,
    r: f64,
    tmin: f64,
    tmax: f64,
) -> Option<(f64, DVec3)> {
    let ba = pb - pa;
    let oa = o - pa;
    let baba = ba.dot(ba);
    let bard = ba.dot(d);
    let baoa = ba.dot(oa);
    let rdoa = d.dot(oa);
    let oaoa = oa.dot(oa);
    let dd = d.dot(d);
    let a = baba * dd - bard * bard;
    let b = baba * rdoa - baoa * bard;
    let c = baba * oaoa - baoa * baoa - r * r * baba;
    let mut best: Option<(f64, DVec3)> = None;
    let mut consider = |t: f64, n: DVec3| {
        if t > tmin && t < tmax && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, n));
        }
    };
    if a > 0.0 {
        let h = b * b - a * c;
        if h >= 0.0 {
            let sq = h.sqrt();
            for t in [(-b - sq) / a, (-b + sq) / a] {
                let y = baoa + t * bard;
                if y > 0.0 && y < baba {
                    let p = oa + d * t;
                    consider(t, p - ba * (y / baba));
                }
            }
        }
    }
    for centre in [pa, pb] {
        let oc = o - centre;
        let bq = oc.dot(d);
        let cq = oc.dot(oc) - r * r;
        let h = bq * bq - dd * cq;
        if h >= 0.0 {
            let sq = h.sqrt();
            for t in [(-bq - sq) / dd, (-bq + sq) / dd] {
                consider(t, oc + d * t);
            }
        }
    }
    best
}

/// Nearest hit of a ray (canonical frame of a shape) with any of its parts: `(t, part, normal)`.
pub fn intersect_shape(
    shape: &Shape,
    o: DVec3,
    d: DVec3,
    tmin: f64,
    tmax: f64,
) -> Option<(f64, usize, DVec3)> {
    let mut best: Option<(f64, usize, DVec3)> = None;
    let mut limit = tmax;
    for (i, part) in shape.parts.iter().enumerate() {
        if let Some((t, n)) = intersect(&part.prim, o, d, tmin, limit) {
            limit = t;
            best = Some((t, i, n));
        }
    }
    best
}

/// Per-object data precomputed for one view.
struct Prepared<'a> {
    obj: &'a PlacedObject,
    /// `Rᵀ / γ`: camera direction → canonical direction.
    inv: DMat3,
    /// Pixel rectangle `[x0, x1) × [y0, y1)` that contains the silhouette (may leave the image).
    rect: (i64, i64, i64, i64),
    /// Squared bounding-sphere radius in canonical units (slightly enlarged).
    radius2: f64,
}

impl Prepared<'_> {
    fn hit(&self, o: DVec3, d: DVec3, tmin: f64, tmax: f64) -> Option<(f64, usize, DVec3)> {
        let oo = self.inv * (o - self.obj.translation);
        let dd = self.inv * d;
        // Bounding-sphere rejection (the tight box fits in a sphere of radius |extent| / 2).
        let a = dd.length_squared();
        let b = oo.dot(dd);
        let c = oo.length_squared() - self.radius2;
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        if (-b + sq) / a <= tmin || (-b - sq) / a >= tmax {
            return None;
        }
        intersect_shape(&self.obj.shape, oo, dd, tmin, tmax)
            .map(|(t, part, n)| (t, part, self.obj.rotation * n))
    }
}

/// Result of tracing one camera ray.
struct Sample {
    depth: f64,
    /// 0 = nothing, 1 = table/floor, 2 + k = object k.
    id: u32,
    part: usize,
    nocs: DVec3,
    color: DVec3,
    cos: f64,
    shadowed_proj: bool,
}

struct Tracer<'a> {
    k: Intrinsics,
    env: &'a Environment,
    objs: Vec<Prepared<'a>>,
    baseline: f64,
}

impl Tracer<'_> {
    fn any_object_hit(&self, o: DVec3, d: DVec3, tmax: f64) -> bool {
        self.objs.iter().any(|p| p.hit(o, d, 1e-9, tmax).is_some())
    }

    /// Traces pixel position (u, v); `candidates` lists objects whose rectangle contains the pixel.
    /// `full` receives every object the ray hits (for silhouettes).
    fn trace(
        &self,
        u: f64,
        v: f64,
        candidates: &[usize],
        full: &mut Vec<usize>,
        shade: bool,
        proj: bool,
    ) -> Sample {
        let d = self.k.ray(u, v);
        let mut best: Option<(f64, usize, usize, DVec3)> = None;
        for &i in candidates {
            if let Some((t, part, n)) = self.objs[i].hit(DVec3::ZERO, d, 1e-9, f64::INFINITY) {
                full.push(i);
                if best.is_none_or(|b| t < b.0) {
                    best = Some((t, i, part, n));
                }
            }
        }
        let dn = d.normalize();
        let env = self.env;
        if let Some((t, i, part, n)) = best {
            let obj = self.objs[i].obj;
            let p_cam = d * t;
            let nocs = self.objs[i].inv * (p_cam - obj.translation);
            let mut sample = Sample {
                depth: t,
                id: 2 + i as u32,
                part,
                nocs,
                color: DVec3::ZERO,
                cos: n.dot(dn).abs(),
                shadowed_proj: false,
            };
            if shade {
                let albedo = obj.shape.albedo(part, nocs);
                let shininess = obj.shape.parts[part].shininess;
                sample.color = self.shade(p_cam, n, dn, albedo, shininess);
            }
            if proj && self.baseline > 0.0 {
                let proj = DVec3::new(self.baseline, 0.0, 0.0);
                let o = p_cam + n * 1e-5;
                sample.shadowed_proj = self.any_object_hit(o, proj - o, 1.0);
            }
            return sample;
        }
        // Table top, then floor, in the world frame.
        let rt = env.rotation.transpose();
        let ow = rt * (-env.translation);
        let dw = rt * d;
        let mut plane_hit = None;
        if dw.y < 0.0 {
            let t = -ow.y / dw.y;
            let p = ow + dw * t;
            if p.x.abs() <= env.table_half.0 && p.z.abs() <= env.table_half.1 {
                plane_hit = Some((t, p, true));
            } else {
                let t = (env.floor_y - ow.y) / dw.y;
                plane_hit = Some((t, ow + dw * t, false));
            }
        }
        let Some((t, pw, on_table)) = plane_hit else {
            return Sample {
                depth: 0.0,
                id: 0,
                part: 0,
                nocs: DVec3::ZERO,
                color: env.background * (0.8 + 0.2 * (v / self.k.height as f64)),
                cos: 0.0,
                shadowed_proj: false,
            };
        };
        let n = env.rotation * DVec3::Y;
        let p_cam = d * t;
        let mut sample = Sample {
            depth: t,
            id: 1,
            part: usize::from(on_table),
            nocs: DVec3::ZERO,
            color: DVec3::ZERO,
            cos: n.dot(dn).abs(),
            shadowed_proj: false,
        };
        if shade {
            let albedo = if on_table {
                self.table_albedo(pw)
            } else {
                self.floor_albedo(pw)
            };
            sample.color = self.shade(p_cam, n, dn, albedo, if on_table { 0.15 } else { 0.05 });
        }
        if proj && self.baseline > 0.0 {
            let proj = DVec3::new(self.baseline, 0.0, 0.0);
            let o = p_cam + n * 1e-5;
            sample.shadowed_proj = self.any_object_hit(o, proj - o, 1.0);
        }
        sample
    }

    fn shade(&self, p: DVec3, n: DVec3, view: DVec3, albedo: DVec3, shininess: f64) -> DVec3 {
        let env = self.env;
        let l = env.light_dir;
        let ndl = n.dot(l);
        let mut direct = 0.0;
        let mut spec = 0.0;
        if ndl > 0.0 && !self.any_object_hit(p + n * 1e-5, l, f64::INFINITY) {
            direct = ndl;
            let h = (l - view).normalize_or(l);
            spec = shininess * n.dot(h).max(0.0).powf(40.0);
        }
        albedo * (env.light_color * direct + DVec3::splat(env.ambient)) + env.light_color * spec
    }

    fn table_albedo(&self, p: DVec3) -> DVec3 {
        let env = self.env;
        match env.table_kind {
            0 => {
                let warp = value_noise3(DVec3::new(p.x * 3.0, 0.0, p.z * 12.0), env.seed);
                let g = (std::f64::consts::TAU * (p.z * 18.0 + warp * 2.5)).sin() * 0.5 + 0.5;
                let fine = value_noise3(DVec3::new(p.x * 40.0, 1.0, p.z * 300.0), env.seed ^ 7);
                env.table_a.lerp(env.table_b, g * 0.7 + fine * 0.3)
            }
            1 => {
                let c = 0.12;
                let (i, j) = ((p.x / c).floor() as i64, (p.z / c).floor() as i64);
                let fx = (p.x / c).fract().abs();
                let fz = (p.z / c).fract().abs();
                if fx < 0.04 || fz < 0.04 {
                    return env.table_a * 0.4;
                }
                let h = hash01(i, j, 0, env.seed);
                env.table_a.lerp(env.table_b, h)
            }
            _ => {
                let n = value_noise3(DVec3::new(p.x * 60.0, 0.5, p.z * 60.0), env.seed);
                let m = value_noise3(DVec3::new(p.x * 5.0, 0.5, p.z * 5.0), env.seed ^ 3);
                env.table_a.lerp(env.table_b, 0.6 * n + 0.4 * m)
            }
        }
    }

    fn floor_albedo(&self, p: DVec3) -> DVec3 {
        let c = 0.5;
        let k = ((p.x / c).floor() as i64 + (p.z / c).floor() as i64).rem_euclid(2);
        self.env.floor_color * if k == 0 { 1.0 } else { 0.8 }
    }
}

/// Renders one view. `projector_baseline` (m, 0 = off) enables the structured-light shadow test.
pub fn render(
    k: Intrinsics,
    env: &Environment,
    objects: &[PlacedObject],
    projector_baseline: f64,
) -> RenderBuffers {
    let (w, h) = (k.width as i64, k.height as i64);
    let objs: Vec<Prepared> = objects
        .iter()
        .map(|obj| {
            let inv = obj.rotation.transpose() / obj.shape.gamma;
            let half = obj.shape.extent * 0.5 * obj.shape.gamma;
            let mut rect = (-w, 2 * w, -h, 2 * h);
            let mut all_front = true;
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for c in 0..8 {
                let s = DVec3::new(
                    if c & 1 == 0 { -1.0 } else { 1.0 },
                    if c & 2 == 0 { -1.0 } else { 1.0 },
                    if c & 4 == 0 { -1.0 } else { 1.0 },
                );
                let p = obj.rotation * (s * half) + obj.translation;
                if p.z < 1e-3 {
                    all_front = false;
                    break;
                }
                let (u, v) = k.project(p);
                x0 = x0.min(u);
                x1 = x1.max(u);
                y0 = y0.min(v);
                y1 = y1.max(v);
            }
            if all_front {
                rect = (
                    (x0.floor() as i64 - 1).max(-w),
                    (x1.ceil() as i64 + 2).min(2 * w),
                    (y0.floor() as i64 - 1).max(-h),
                    (y1.ceil() as i64 + 2).min(2 * h),
                );
            }
            Prepared {
                obj,
                inv,
                rect,
                radius2: (obj.shape.extent.length() * 0.5 * 1.001).powi(2),
            }
        })
        .collect();
    let tracer = Tracer {
        k,
        env,
        objs,
        baseline: projector_baseline,
    };
    let n = (w * h) as usize;
    let mut out = RenderBuffers {
        width: k.width,
        height: k.height,
        rgb: vec![[0.0; 3]; n],
        depth: vec![0.0; n],
        instance: vec![0; n],
        nocs: vec![[0.0; 3]; n],
        cos_view: vec![0.0; n],
        projector_shadow: vec![false; n],
        full: Vec::new(),
    };
    let mut full: Vec<Silhouette> = tracer
        .objs
        .iter()
        .map(|p| {
            let (x0, x1, y0, y1) = p.rect;
            let (sw, sh) = ((x1 - x0).max(0), (y1 - y0).max(0));
            Silhouette {
                x0,
                y0,
                w: sw,
                h: sh,
                bits: vec![false; (sw * sh) as usize],
            }
        })
        .collect();
    let mut ids = vec![(0u32, 0usize); n];
    let mut cands = Vec::new();
    let mut hits = Vec::new();
    for v in 0..h {
        for u in 0..w {
            cands.clear();
            for (i, p) in tracer.objs.iter().enumerate() {
                let (x0, x1, y0, y1) = p.rect;
                if u >= x0 && u < x1 && v >= y0 && v < y1 {
                    cands.push(i);
                }
            }
            hits.clear();
            let s = tracer.trace(u as f64, v as f64, &cands, &mut hits, true, true);
            for &i in &hits {
                let f = &mut full[i];
                f.bits[((v - f.y0) * f.w + (u - f.x0)) as usize] = true;
            }
            let idx = (v * w + u) as usize;
            out.rgb[idx] = [s.color.x as f32, s.color.y as f32, s.color.z as f32];
            out.depth[idx] = s.depth as f32;
            out.instance[idx] = if s.id >= 2 { (s.id - 1) as u16 } else { 0 };
            if s.id >= 2 {
                out.nocs[idx] = [s.nocs.x as f32, s.nocs.y as f32, s.nocs.z as f32];
            }
            out.cos_view[idx] = s.cos as f32;
            out.projector_shadow[idx] = s.shadowed_proj;
            ids[idx] = (s.id, s.part);
        }
    }
    // Silhouette pixels outside the image.
    for (i, p) in tracer.objs.iter().enumerate() {
        let (x0, x1, y0, y1) = p.rect;
        for v in y0..y1 {
            for u in x0..x1 {
                if u >= 0 && u < w && v >= 0 && v < h {
                    continue;
                }
                if p.hit(DVec3::ZERO, k.ray(u as f64, v as f64), 1e-9, f64::INFINITY)
                    .is_some()
                {
                    let f = &mut full[i];
                    f.bits[((v - f.y0) * f.w + (u - f.x0)) as usize] = true;
                }
            }
        }
    }
    // Supersample the colour of pixels at id/part boundaries (3×3 sub-pixel grid).
    for v in 0..h {
        for u in 0..w {
            let idx = (v * w + u) as usize;
            let me = ids[idx];
            let edge = [(-1, 0), (1, 0), (0, -1), (0, 1)].iter().any(|&(du, dv)| {
                let (uu, vv) = (u + du, v + dv);
                uu >= 0 && vv >= 0 && uu < w && vv < h && ids[(vv * w + uu) as usize] != me
            });
            if !edge {
                continue;
            }
            let mut acc = DVec3::ZERO;
            for sy in 0..3 {
                for sx in 0..3 {
                    let (fu, fv) = (
                        u as f64 + (sx as f64 - 1.0) / 3.0,
                        v as f64 + (sy as f64 - 1.0) / 3.0,
                    );
                    cands.clear();
                    cands.extend(0..tracer.objs.len());
                    hits.clear();
                    acc += tracer.trace(fu, fv, &cands, &mut hits, true, false).color;
                }
            }
            acc /= 9.0;
            out.rgb[idx] = [acc.x as f32, acc.y as f32, acc.z as f32];
        }
    }
    out.full = full;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frustum_cylinder_hit() {
        let prim = Primitive::Frustum {
            base: DVec3::ZERO,
            y0: -1.0,
            y1: 1.0,
            r0: 0.5,
            r1: 0.5,
        };
        let (t, n) = intersect(
            &prim,
            DVec3::new(0.0, 0.0, -5.0),
            DVec3::Z,
            0.0,
            f64::INFINITY,
        )
        .unwrap();
        assert!((t - 4.5).abs() < 1e-12);
        assert!((n - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
        // A cone r = 1 − y (y in [0, 1]): the ray along x at y = 0.5 hits x = −0.5.
        let cone = Primitive::Frustum {
            base: DVec3::ZERO,
            y0: 0.0,
            y1: 1.0,
            r0: 1.0,
            r1: 0.0,
        };
        let (t, _) = intersect(
            &cone,
            DVec3::new(-3.0, 0.5, 0.0),
            DVec3::X,
            0.0,
            f64::INFINITY,
        )
        .unwrap();
        assert!((t - 2.5).abs() < 1e-12);
        // The other nappe (y > 1) is not part of the frustum.
        assert!(
            intersect(
                &cone,
                DVec3::new(-3.0, 1.5, 0.0),
                DVec3::X,
                0.0,
                f64::INFINITY
            )
            .is_none()
        );
    }

    #[test]
    fn box_disk_capsule_hits() {
        let b = Primitive::Cuboid {
            center: DVec3::new(0.0, 0.0, 2.0),
            rot: DMat3::from_rotation_y(0.3),
            half: DVec3::new(0.5, 0.5, 0.5),
        };
        let (t, n) = intersect(&b, DVec3::ZERO, DVec3::Z, 0.0, f64::INFINITY).unwrap();
        assert!((t - (2.0 - 0.5 / 0.3f64.cos())).abs() < 1e-12);
        assert!((n - DMat3::from_rotation_y(0.3) * DVec3::NEG_Z).length() < 1e-12);
        let disk = Primitive::Disk {
            base: DVec3::ZERO,
            y: 1.0,
            r_in: 0.2,
            r_out: 0.5,
        };
        assert!(intersect(&disk, DVec3::new(0.3, 0.0, 0.0), DVec3::Y, 0.0, 10.0).is_some());
        assert!(intersect(&disk, DVec3::new(0.1, 0.0, 0.0), DVec3::Y, 0.0, 10.0).is_none());
        let cap = Primitive::Capsule {
            a: DVec3::new(-1.0, 0.0, 0.0),
            b: DVec3::new(1.0, 0.0, 0.0),
            r: 0.25,
        };
        let (t, _) = intersect(&cap, DVec3::new(0.5, 0.0, -2.0), DVec3::Z, 0.0, 10.0).unwrap();
        assert!((t - 1.75).abs() < 1e-12);
        let (t, _) = intersect(&cap, DVec3::new(-3.0, 0.0, 0.0), DVec3::X, 0.0, 10.0).unwrap();
        assert!((t - 1.75).abs() < 1e-12);
    }

    fn dist_to_surface(prim: &Primitive, p: DVec3) -> f64 {
        match *prim {
            Primitive::Cuboid { center, rot, half } => {
                let l = rot.transpose() * (p - center);
                let q = l.abs() - half;
                // On the surface: max component of q is 0 and no component is positive.
                q.max_element().abs()
            }
            Primitive::Frustum {
                base,
                y0,
                y1,
                r0,
                r1,
            } => {
                let l = p - base;
                let r = r0 + (r1 - r0) * (l.y - y0) / (y1 - y0);
                let outside_y = (y0 - l.y).max(l.y - y1).max(0.0);
                (l.x.hypot(l.z) - r).abs() + outside_y
            }
            Primitive::Disk { .. } => 0.0,
            Primitive::Capsule { a, b, r } => {
                let ba = b - a;
                let h = ((p - a).dot(ba) / ba.dot(ba)).clamp(0.0, 1.0);
                ((p - a - ba * h).length() - r).abs()
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn hits_lie_on_the_surface_and_face_the_ray(
            kind in 0usize..3,
            a in proptest::array::uniform3(-1.0f64..1.0),
            b in proptest::array::uniform3(0.1f64..1.0),
            ang in -3.0f64..3.0,
            o in proptest::array::uniform3(-3.0f64..3.0),
            aim in proptest::array::uniform3(-0.5f64..0.5),
        ) {
            let prim = match kind {
                0 => Primitive::Cuboid { center: DVec3::from(a) * 0.2, rot: DMat3::from_rotation_y(ang) * DMat3::from_rotation_x(ang * 0.7), half: DVec3::from(b) },
                1 => Primitive::Frustum { base: DVec3::from(a) * 0.2, y0: -b[0], y1: b[1], r0: b[2], r1: b[0] * 0.5 },
                _ => Primitive::Capsule { a: DVec3::from(a) * 0.3, b: -DVec3::from(a) * 0.3, r: b[1] * 0.5 },
            };
            let o = DVec3::from(o) + DVec3::new(0.0, 0.0, -4.0);
            let d = DVec3::from(aim) - o;
            if let Some((t, n)) = intersect(&prim, o, d, 1e-9, f64::INFINITY) {
                let p = o + d * t;
                proptest::prop_assert!(dist_to_surface(&prim, p) < 1e-9, "hit off the surface");
                proptest::prop_assert!(n.dot(d) <= 0.0);
                proptest::prop_assert!((n.length() - 1.0).abs() < 1e-12);
                // Nothing nearer: re-casting from just before the hit finds the same point.
                let again = intersect(&prim, o, d, 1e-9, t * (1.0 - 1e-9));
                proptest::prop_assert!(again.is_none(), "a nearer hit exists");
            }
        }
    }
}
