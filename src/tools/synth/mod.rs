//! Synthetic RGB-D scenes with exact 9D ground truth, written in BOP layout (`docs/SYNTH.md`).
//!
//! Procedural objects of ten categories ([`shapes`]) stand on a textured table; each view is ray
//! cast exactly ([`render`]) into colour, depth, instance masks and NOCS maps, then degraded by a
//! structured-light sensor model ([`noise`]) and written as a BOP scene ([`bop`]). Conventions follow
//! CONVENTIONS §1: OpenCV camera, metres inside, `p_cam = R p_obj + t`, NOCS `x ∈ [−0.5, 0.5]³` with
//! `p_obj = γ x`, `γ = max(s)`. BOP files store translations in millimetres (see `docs/SYNTH.md`).
//!
//! Scenes are generated in parallel with rayon; scene `i` draws everything from its own ChaCha
//! generator seeded from `(seed, i)`, so the output does not depend on the thread count.

pub mod bop;
pub mod noise;
pub mod render;
pub mod scene;
pub mod shapes;

use std::path::Path;

use rand_core::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};
pub use scene::{SceneData, View, generate_scene};
pub use shapes::{Category, Shape};

/// How NOCS maps are stored in `nocs/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NocsFormat {
    /// `nocs/{im_id:06}.png`, 16-bit RGB, value `round((x + 0.5) · 65535)`, 0 off objects.
    Png16,
    /// `nocs/{im_id:06}.npy`, float32 `H × W × 3` (little endian), NaN off objects.
    Npy,
}

/// How colour images are stored in `rgb/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RgbFormat {
    /// `rgb/{im_id:06}.png`, 8-bit RGB (lossless).
    Png,
    /// `rgb/{im_id:06}.jpg`, JPEG quality 95 (as BOP's PBR training sets; ~5× smaller).
    Jpg,
}

/// Sensor-noise model (applied to depth and colour; ground-truth masks and NOCS stay exact).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    /// Master switch: false writes the exact rendered depth and colour.
    pub enabled: bool,
    /// Axial depth noise `σ(z) = sigma0 + sigma_z2 · z²` (m; z in m), as for Kinect-type sensors.
    pub depth_sigma0_m: f64,
    pub depth_sigma_z2: f64,
    /// Active-stereo quantisation: inverse depth `1/z` is rounded to a multiple of this step
    /// (1/m), so the depth step grows as `step · z²` (a disparity step over focal × baseline;
    /// 0 = off).
    pub inverse_depth_step: f64,
    /// Per-view depth scale error: every reading of a view is multiplied by one factor
    /// `1 + depth_scale_sigma · N(0, 1)` (stereo calibration error; 0 = off).
    pub depth_scale_sigma: f64,
    /// Readings outside `[min_range, max_range]` become 0 (no reading).
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Projector offset along +x (m): surfaces the projector cannot see get no reading (0 = off).
    pub projector_baseline_m: f64,
    /// Surfaces seen at `|cos θ| < grazing_cos` drop out with probability `1 − |cos θ| / grazing_cos`.
    pub grazing_cos: f64,
    /// A depth jump to a 4-neighbour larger than `edge_jump_m + 0.02 z` marks a discontinuity.
    pub edge_jump_m: f64,
    /// Probability that a discontinuity pixel is dropped (no reading).
    pub edge_dropout: f64,
    /// Probability that a (kept) discontinuity pixel becomes a flying pixel between both sides.
    pub flying_pixel: f64,
    /// Fraction of the image covered by smooth random holes, and their feature size (pixels).
    pub hole_fraction: f64,
    pub hole_cell_px: f64,
    /// Independent per-pixel dropout probability.
    pub speckle_dropout: f64,
    /// Colour noise standard deviation (colour in [0, 1]).
    pub rgb_sigma: f64,
    /// Per-view exposure jitter (relative).
    pub exposure_jitter: f64,
    /// Apply a 3×3 optical blur to the colour image.
    pub rgb_blur: bool,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            enabled: true,
            depth_sigma0_m: 0.0008,
            depth_sigma_z2: 0.0019,
            inverse_depth_step: 0.0,
            depth_scale_sigma: 0.0,
            min_range_m: 0.2,
            max_range_m: 4.0,
            projector_baseline_m: 0.05,
            grazing_cos: 0.2,
            edge_jump_m: 0.015,
            edge_dropout: 0.5,
            flying_pixel: 0.35,
            hole_fraction: 0.015,
            hole_cell_px: 12.0,
            speckle_dropout: 0.002,
            rgb_sigma: 0.012,
            exposure_jitter: 0.15,
            rgb_blur: true,
        }
    }
}

impl NoiseConfig {
    /// An Intel RealSense D4xx-like active-stereo camera (`docs/SYNTH.md`, "Sensor model"):
    /// depth noise growing with `z²` (0.08 px of disparity noise at about 450 px focal length and a
    /// 50 mm baseline: 3.6 mm at 1 m), inverse depth quantised to 1/16 px of disparity
    /// (2.8 mm steps at 1 m, 11 mm at 2 m), a 2 % per-view scale error, wider invalid bands at
    /// edges (the left-imager shadow and more edge dropout) and more holes.
    pub fn d4xx() -> Self {
        NoiseConfig {
            depth_sigma0_m: 0.0005,
            depth_sigma_z2: 0.0036,
            inverse_depth_step: 0.0028,
            depth_scale_sigma: 0.02,
            min_range_m: 0.15,
            max_range_m: 6.0,
            projector_baseline_m: 0.05,
            edge_dropout: 0.65,
            flying_pixel: 0.3,
            hole_fraction: 0.03,
            speckle_dropout: 0.004,
            ..NoiseConfig::default()
        }
    }

    /// No noise at all: exact depth and colour.
    pub fn off() -> Self {
        NoiseConfig {
            enabled: false,
            ..NoiseConfig::default()
        }
    }
}

/// Generator settings. `Default` is the realistic preset at 640×480.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Image size (pixels).
    pub width: u32,
    pub height: u32,
    /// Camera views rendered per scene (same objects, new camera and light each).
    pub views_per_scene: usize,
    /// Objects per scene, drawn uniformly in `[objects_min, objects_max]` (at most 99).
    pub objects_min: usize,
    pub objects_max: usize,
    /// Categories to draw from, uniformly (empty = all).
    pub categories: Vec<Category>,
    /// Probability that a box, brick, can, bottle or bracket lies on a side instead of standing.
    pub tipped_fraction: f64,
    /// Focal length as a fraction of the image width, drawn uniformly in this range.
    pub focal_over_width: [f64; 2],
    /// Relative difference between fy and fx, drawn in ±this.
    pub aspect_jitter: f64,
    /// Principal point offset from the image centre, drawn in ±this (pixels).
    pub principal_jitter_px: f64,
    /// Camera elevation above the table plane (degrees).
    pub elevation_deg: [f64; 2],
    /// Camera distance limits (m); the distance is chosen so the objects fill the view.
    pub distance_m: [f64; 2],
    /// Camera roll about its optical axis, drawn in ±this (degrees).
    pub roll_deg: f64,
    /// BOP depth scale: millimetres per depth-PNG unit.
    pub depth_scale: f64,
    pub rgb_format: RgbFormat,
    pub nocs_format: NocsFormat,
    /// Also write `mask/` (unoccluded silhouettes).
    pub write_full_masks: bool,
    /// Also write `preview/{im_id:06}.png`: colour, depth, NOCS and instances side by side.
    pub write_preview: bool,
    pub noise: NoiseConfig,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            width: 640,
            height: 480,
            views_per_scene: 1,
            objects_min: 3,
            objects_max: 7,
            categories: Vec::new(),
            tipped_fraction: 0.2,
            focal_over_width: [0.85, 1.15],
            aspect_jitter: 0.005,
            principal_jitter_px: 8.0,
            elevation_deg: [20.0, 70.0],
            distance_m: [0.35, 2.5],
            roll_deg: 8.0,
            depth_scale: 1.0,
            rgb_format: RgbFormat::Png,
            nocs_format: NocsFormat::Png16,
            write_full_masks: true,
            write_preview: false,
            noise: NoiseConfig::default(),
        }
    }
}

impl SynthConfig {
    /// Named presets: `default` (= `realistic`), `clean` (no sensor noise, depth scale 0.1 mm),
    /// `small` (320×240, 2–4 objects, realistic noise; for quick tests), `d4xx` (the default
    /// scenes with [`NoiseConfig::d4xx`] sensor noise; the training data of the shipped model).
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "default" | "realistic" => Ok(SynthConfig::default()),
            "clean" => Ok(SynthConfig::clean()),
            "d4xx" => Ok(SynthConfig {
                noise: NoiseConfig::d4xx(),
                ..SynthConfig::default()
            }),
            "small" => Ok(SynthConfig {
                width: 320,
                height: 240,
                objects_min: 2,
                objects_max: 4,
                ..SynthConfig::default()
            }),
            other => Err(Error::Config {
                message: format!(
                    "unknown synth preset {other:?} (known: default, realistic, clean, small, d4xx)"
                ),
            }),
        }
    }

    /// No sensor noise and a 0.1 mm depth unit: files carry the exact ground truth.
    pub fn clean() -> Self {
        SynthConfig {
            depth_scale: 0.1,
            noise: NoiseConfig::off(),
            ..SynthConfig::default()
        }
    }

    /// Checks ranges; every error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config { message: m });
        if self.width < 16 || self.height < 16 || self.width > 8192 || self.height > 8192 {
            return bad(format!(
                "synth image size {}×{} must be within 16…8192",
                self.width, self.height
            ));
        }
        if self.views_per_scene == 0 || self.views_per_scene > 999_999 {
            return bad("synth views_per_scene must be ≥ 1".into());
        }
        if self.objects_min == 0 || self.objects_min > self.objects_max || self.objects_max > 99 {
            return bad(format!(
                "synth objects_min/objects_max = {}/{} must satisfy 1 ≤ min ≤ max ≤ 99",
                self.objects_min, self.objects_max
            ));
        }
        let range = |name: &str, r: [f64; 2], lo: f64, hi: f64| -> Result<()> {
            if !(r[0].is_finite() && r[1].is_finite() && lo <= r[0] && r[0] <= r[1] && r[1] <= hi) {
                return Err(Error::Config {
                    message: format!(
                        "synth {name} = {r:?} must be an increasing range within [{lo}, {hi}]"
                    ),
                });
            }
            Ok(())
        };
        range("focal_over_width", self.focal_over_width, 0.1, 10.0)?;
        range("elevation_deg", self.elevation_deg, 5.0, 89.0)?;
        range("distance_m", self.distance_m, 0.05, 50.0)?;
        if !(self.depth_scale > 0.0 && self.depth_scale.is_finite()) {
            return bad(format!(
                "synth depth_scale = {} must be positive",
                self.depth_scale
            ));
        }
        let n = &self.noise;
        if !(0.0..=1.0).contains(&self.tipped_fraction) {
            return bad(format!(
                "synth tipped_fraction = {} must be within [0, 1]",
                self.tipped_fraction
            ));
        }
        for (name, p) in [
            ("edge_dropout", n.edge_dropout),
            ("flying_pixel", n.flying_pixel),
            ("hole_fraction", n.hole_fraction),
            ("speckle_dropout", n.speckle_dropout),
            ("grazing_cos", n.grazing_cos),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(format!("synth noise.{name} = {p} must be within [0, 1]"));
            }
        }
        for (name, v) in [
            ("depth_sigma0_m", n.depth_sigma0_m),
            ("depth_sigma_z2", n.depth_sigma_z2),
            ("projector_baseline_m", n.projector_baseline_m),
            ("edge_jump_m", n.edge_jump_m),
            ("rgb_sigma", n.rgb_sigma),
            ("exposure_jitter", n.exposure_jitter),
            ("min_range_m", n.min_range_m),
            ("inverse_depth_step", n.inverse_depth_step),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(format!("synth noise.{name} = {v} must be finite and ≥ 0"));
            }
        }
        if !(0.0..=0.2).contains(&n.depth_scale_sigma) {
            return bad(format!(
                "synth noise.depth_scale_sigma = {} must be within [0, 0.2]",
                n.depth_scale_sigma
            ));
        }
        if n.max_range_m.is_nan()
            || n.max_range_m <= n.min_range_m
            || n.hole_cell_px.is_nan()
            || n.hole_cell_px < 1.0
        {
            return bad("synth noise: need max_range_m > min_range_m and hole_cell_px ≥ 1".into());
        }
        Ok(())
    }

    /// The categories actually drawn from.
    pub fn category_list(&self) -> Vec<Category> {
        if self.categories.is_empty() {
            Category::ALL.to_vec()
        } else {
            self.categories.clone()
        }
    }
}

/// What [`generate`] wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetSummary {
    pub scenes: usize,
    pub images: usize,
    pub objects: usize,
    /// Object instances per category name.
    pub per_category: std::collections::BTreeMap<String, usize>,
}

/// Renders `scenes` scenes (seeded from `seed`) and writes them under `out` in BOP layout:
/// `out/{scene_id:06}/…` per scene plus `out/models_info.json` and `out/synth_info.json`.
pub fn generate(out: &Path, scenes: usize, seed: u64, cfg: &SynthConfig) -> Result<DatasetSummary> {
    cfg.validate()?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let models: Vec<Result<Vec<bop::ModelEntry>>> = (0..scenes)
        .into_par_iter()
        .map(|i| {
            let scene = generate_scene(cfg, seed, i);
            bop::write_scene(out, cfg, &scene)
        })
        .collect();
    let mut entries = Vec::new();
    for m in models {
        entries.extend(m?);
    }
    let mut per_category = std::collections::BTreeMap::new();
    for e in &entries {
        *per_category
            .entry(e.category.name().to_string())
            .or_insert(0) += 1;
    }
    bop::write_models_info(out, &entries)?;
    let summary = DatasetSummary {
        scenes,
        images: scenes * cfg.views_per_scene,
        objects: entries.len(),
        per_category,
    };
    bop::write_synth_info(out, cfg, seed, &summary)?;
    Ok(summary)
}

/// Random draws used by the generator (on top of the crate's ChaCha generator).
pub trait RngExt {
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64;
    /// Uniform in [a, b).
    fn uniform(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }
    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit();
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// Uniform integer in [0, n) (n > 0; returns 0 for n = 0).
    fn below(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n.saturating_sub(1))
    }
    /// True with probability p.
    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

impl<R: Rng + ?Sized> RngExt for R {
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// The generator of scene `index` under `seed`: ChaCha8 keyed by both, independent of scheduling.
pub fn scene_rng(seed: u64, index: usize) -> rand_chacha::ChaCha8Rng {
    use rand_core::SeedableRng;
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&(index as u64).to_le_bytes());
    key[16..24].copy_from_slice(b"synthv01");
    rand_chacha::ChaCha8Rng::from_seed(key)
}
