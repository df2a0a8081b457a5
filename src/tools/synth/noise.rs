//! Sensor model for the synthetic generator: turns the exact rendered depth and colour into what
//! a structured-light / active-stereo RGB-D camera delivers.
//!
//! Depth, in this order (each step configurable in [`NoiseConfig`]):
//! 1. projector shadows — surfaces the projector (offset by the baseline along +x) cannot see get no
//!    reading (computed exactly by the renderer with a second ray);
//! 2. grazing dropout — `P(drop) = 1 − |cos θ| / grazing_cos` below `grazing_cos`;
//! 3. edge artefacts — at a depth discontinuity (jump to a 4-neighbour above `edge_jump_m + 0.02 z`)
//!    the pixel is dropped with probability `edge_dropout`, else becomes a flying pixel (a uniform
//!    mix of its depth and the neighbour's) with probability `flying_pixel`;
//! 4. holes — smooth value-noise blobs covering `hole_fraction` of the image, plus independent
//!    speckle dropouts;
//! 5. axial noise `N(0, σ(z)²)`, `σ(z) = sigma0 + sigma_z2 · z²`, then (active stereo) the
//!    inverse depth rounded to a multiple of `inverse_depth_step` and one per-view scale factor
//!    `1 + depth_scale_sigma · N(0, 1)` (both off unless set, e.g. by [`NoiseConfig::d4xx`]);
//! 6. range limits. 0 means "no reading" (CONVENTIONS §1).
//!
//! Colour: exposure jitter, optional 3×3 optical blur, Gaussian noise, clamp and 8-bit quantisation.

use super::render::RenderBuffers;
use super::shapes::hash01;
use super::{NoiseConfig, RngExt};

/// Sensor depth in metres (0 = no reading) from the exact rendering.
pub fn sensor_depth<R: RngExt + ?Sized>(
    r: &RenderBuffers,
    cfg: &NoiseConfig,
    rng: &mut R,
) -> Vec<f32> {
    if !cfg.enabled {
        return r.depth.clone();
    }
    let (w, h) = (r.width as usize, r.height as usize);
    let exact = &r.depth;
    let mut out = exact.clone();
    // 1–3: per-pixel decisions from the exact depth.
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let z = exact[i] as f64;
            if z <= 0.0 {
                continue;
            }
            if r.projector_shadow[i] {
                out[i] = 0.0;
                continue;
            }
            let c = r.cos_view[i] as f64;
            if c < cfg.grazing_cos && rng.chance(1.0 - c / cfg.grazing_cos.max(1e-12)) {
                out[i] = 0.0;
                continue;
            }
            let thr = cfg.edge_jump_m + 0.02 * z;
            let mut far: Option<f64> = None;
            for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (uu, vv) = (u as i64 + du, v as i64 + dv);
                if uu < 0 || vv < 0 || uu >= w as i64 || vv >= h as i64 {
                    continue;
                }
                let zn = exact[vv as usize * w + uu as usize] as f64;
                let jump = if zn <= 0.0 {
                    f64::INFINITY
                } else {
                    (zn - z).abs()
                };
                if jump > thr && far.is_none_or(|f| jump > (f - z).abs()) {
                    far = Some(if zn > 0.0 { zn } else { z });
                }
            }
            if let Some(zf) = far {
                if rng.chance(cfg.edge_dropout) {
                    out[i] = 0.0;
                    continue;
                }
                if rng.chance(cfg.flying_pixel) {
                    let a = rng.unit();
                    out[i] = (z + (zf - z) * a) as f32;
                }
            }
        }
    }
    // 4: smooth holes. A value-noise field thresholded at its (1 − hole_fraction) quantile.
    if cfg.hole_fraction > 0.0 {
        let seed = (rng.unit() * u32::MAX as f64) as u32;
        let cell = cfg.hole_cell_px;
        let field: Vec<f64> = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f64 / cell, (i / w) as f64 / cell);
                smooth_noise2(u, v, seed) * 0.7 + smooth_noise2(u * 2.3, v * 2.3, seed ^ 0x55) * 0.3
            })
            .collect();
        let mut sorted = field.clone();
        let k = (((1.0 - cfg.hole_fraction) * (w * h) as f64) as usize).min(w * h - 1);
        let (_, thr, _) = sorted.select_nth_unstable_by(k, f64::total_cmp);
        let thr = *thr;
        for (o, f) in out.iter_mut().zip(&field) {
            if *f > thr {
                *o = 0.0;
            }
        }
    }
    // 4b–6: speckle, axial noise, quantisation, scale, range. The scale factor is drawn only when
    // it is on, so configurations without it keep their random stream.
    let scale = if cfg.depth_scale_sigma > 0.0 {
        1.0 + cfg.depth_scale_sigma * rng.normal()
    } else {
        1.0
    };
    for o in out.iter_mut() {
        let z = *o as f64;
        if z <= 0.0 {
            continue;
        }
        if rng.chance(cfg.speckle_dropout) {
            *o = 0.0;
            continue;
        }
        let sigma = cfg.depth_sigma0_m + cfg.depth_sigma_z2 * z * z;
        let mut zn = z + sigma * rng.normal();
        if cfg.inverse_depth_step > 0.0 && zn > 0.0 {
            let step = cfg.inverse_depth_step;
            let d = (1.0 / (zn * step)).round().max(1.0) * step;
            zn = 1.0 / d;
        }
        zn *= scale;
        *o = if zn < cfg.min_range_m || zn > cfg.max_range_m {
            0.0
        } else {
            zn as f32
        };
    }
    out
}

/// 2D value noise in [0, 1] (bilinear with smoothstep weights over hashed lattice values).
fn smooth_noise2(x: f64, y: f64, seed: u32) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = hash01(ix, iy, 0, seed);
    let b = hash01(ix + 1, iy, 0, seed);
    let c = hash01(ix, iy + 1, 0, seed);
    let d = hash01(ix + 1, iy + 1, 0, seed);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// Sensor colour (8-bit RGB, row-major) from the rendered colour.
pub fn sensor_rgb<R: RngExt + ?Sized>(
    r: &RenderBuffers,
    cfg: &NoiseConfig,
    rng: &mut R,
) -> Vec<[u8; 3]> {
    let q = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    if !cfg.enabled {
        return r
            .rgb
            .iter()
            .map(|c| [q(c[0] as f64), q(c[1] as f64), q(c[2] as f64)])
            .collect();
    }
    let (w, h) = (r.width as usize, r.height as usize);
    let gain = 1.0 + cfg.exposure_jitter * (2.0 * rng.unit() - 1.0);
    let tint = [
        1.0 + 0.03 * rng.normal(),
        1.0 + 0.03 * rng.normal(),
        1.0 + 0.03 * rng.normal(),
    ];
    let src = &r.rgb;
    let mut out = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let mut c = [0.0f64; 3];
            if cfg.rgb_blur {
                let mut wsum = 0.0;
                for dv in -1i64..=1 {
                    for du in -1i64..=1 {
                        let (uu, vv) = (u as i64 + du, v as i64 + dv);
                        if uu < 0 || vv < 0 || uu >= w as i64 || vv >= h as i64 {
                            continue;
                        }
                        let wt = if du == 0 && dv == 0 {
                            4.0
                        } else if du == 0 || dv == 0 {
                            1.0
                        } else {
                            0.5
                        };
                        let s = src[vv as usize * w + uu as usize];
                        for ch in 0..3 {
                            c[ch] += wt * s[ch] as f64;
                        }
                        wsum += wt;
                    }
                }
                for x in &mut c {
                    *x /= wsum;
                }
            } else {
                let s = src[v * w + u];
                c = [s[0] as f64, s[1] as f64, s[2] as f64];
            }
            let mut px = [0u8; 3];
            for ch in 0..3 {
                px[ch] = q(c[ch] * gain * tint[ch] + cfg.rgb_sigma * rng.normal());
            }
            out.push(px);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::synth::NoiseConfig;

    /// A counter-based stand-in for the generator's random stream.
    struct Lcg(u64);
    impl RngExt for Lcg {
        fn unit(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// A flat wall at `z` metres facing the camera: no edges, no shadows.
    fn wall(w: u32, h: u32, z: f32) -> RenderBuffers {
        let n = (w * h) as usize;
        RenderBuffers {
            width: w,
            height: h,
            rgb: vec![[0.5; 3]; n],
            depth: vec![z; n],
            instance: vec![1; n],
            nocs: vec![[0.0; 3]; n],
            cos_view: vec![1.0; n],
            projector_shadow: vec![false; n],
            full: Vec::new(),
        }
    }

    fn only_axial(cfg: NoiseConfig) -> NoiseConfig {
        NoiseConfig {
            hole_fraction: 0.0,
            speckle_dropout: 0.0,
            ..cfg
        }
    }

    #[test]
    fn d4xx_quantises_inverse_depth_and_the_step_grows_with_z_squared() {
        for z in [0.5f32, 1.0, 2.0] {
            let cfg = only_axial(NoiseConfig {
                depth_scale_sigma: 0.0,
                ..NoiseConfig::d4xx()
            });
            let out = sensor_depth(&wall(64, 64, z), &cfg, &mut Lcg(7));
            let step = cfg.inverse_depth_step;
            let mut levels: Vec<f64> = out
                .iter()
                .filter(|&&d| d > 0.0)
                .map(|&d| {
                    let k = 1.0 / (d as f64 * step);
                    assert!(
                        (k - k.round()).abs() < 1e-3,
                        "1/z = {k} steps is not a level"
                    );
                    k.round()
                })
                .collect();
            levels.sort_by(f64::total_cmp);
            levels.dedup();
            // The depth gap between neighbouring levels is ≈ step · z².
            let zs: Vec<f64> = levels.iter().rev().map(|k| 1.0 / (k * step)).collect();
            let gap = zs
                .windows(2)
                .map(|p| p[1] - p[0])
                .fold(f64::INFINITY, f64::min);
            let want = step * (z as f64) * (z as f64);
            assert!((gap / want - 1.0).abs() < 0.1, "z {z}: gap {gap} vs {want}");
        }
    }

    #[test]
    fn d4xx_scale_error_is_one_factor_per_view() {
        let cfg = only_axial(NoiseConfig {
            depth_sigma0_m: 0.0,
            depth_sigma_z2: 0.0,
            inverse_depth_step: 0.0,
            ..NoiseConfig::d4xx()
        });
        let mut means = Vec::new();
        for seed in 0..40 {
            let out = sensor_depth(&wall(16, 16, 1.0), &cfg, &mut Lcg(seed));
            let first = out[0];
            assert!(out.iter().all(|&d| d == first), "one factor per view");
            means.push(first as f64 - 1.0);
        }
        let sd = (means.iter().map(|e| e * e).sum::<f64>() / means.len() as f64).sqrt();
        assert!((0.01..0.035).contains(&sd), "scale error sd {sd}");
    }

    #[test]
    fn default_noise_is_unchanged_by_the_stereo_terms() {
        let cfg = NoiseConfig::default();
        assert_eq!(cfg.inverse_depth_step, 0.0);
        assert_eq!(cfg.depth_scale_sigma, 0.0);
    }
}
