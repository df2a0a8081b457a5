//! Visual branch (paper §3.2, supplement "Visual Branch"; CONVENTIONS §3): DINOv2 patch tokens → 16×16
//! grid → refine conv (3×3, padding 1, bias, no activation) → per-point bilinear sample at the
//! point's pixel → Linear(D → d) (W_v). When the grid has fewer cells than there are points,
//! W_v runs on the grid before the sampling ([`VisualBranch::project`]: the same function, a
//! quarter of the work at the paper's 256 cells and 1024 points).
//!
//! Sampling location of a point seen at pixel `(u, v)` in a crop with top-left `(x0, y0)` and side
//! `side` (pixels), on a `gh × gw` grid: `gx = (u + 0.5 − x0)·gw/side − 0.5`,
//! `gy = (v + 0.5 − y0)·gh/side − 0.5` (grid units; bilinear, zeros outside, as
//! `grid_sample(align_corners=False, padding_mode="zeros")`).

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ModelConfig;
use super::dinov2::DinoVisionTransformer;
use super::interpolate::bilinear_sample_hwc;
use super::ops::{self, Kernels};
use super::reslayer::Lin;

/// Where the ROI crop sits in the original image (CONVENTIONS §2): top-left `(x0, y0)`, `side_w × side_h`
/// pixels (square crops: both equal `side`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropWindow {
    pub x0: f64,
    pub y0: f64,
    pub side_w: f64,
    pub side_h: f64,
}

impl CropWindow {
    /// A square crop.
    pub fn square(x0: f64, y0: f64, side: f64) -> Self {
        CropWindow {
            x0,
            y0,
            side_w: side,
            side_h: side,
        }
    }
}

/// Sampling locations `(gx, gy)` in grid units, `[N, 2]` (computed in f64, rounded to f32).
pub fn grid_locations(uv: &[[f32; 2]], crop: CropWindow, gh: usize, gw: usize) -> Vec<[f32; 2]> {
    uv.iter()
        .map(|p| {
            let gx = (p[0] as f64 + 0.5 - crop.x0) * gw as f64 / crop.side_w - 0.5;
            let gy = (p[1] as f64 + 0.5 - crop.y0) * gh as f64 / crop.side_h - 0.5;
            [gx as f32, gy as f32]
        })
        .collect()
}

/// A `[c, h, w]` grid as channels-last `[h, w, c]` values.
fn channels_last(grid: &Tensor) -> Result<Vec<f32>> {
    grid.permute((1, 2, 0))?.flatten_all()?.to_vec1()
}

/// `[N, c]`: a channels-last `[h, w, c]` grid sampled at each of `grid_xy`.
fn sample_hwc(hwc: &[f32], (h, w, c): (usize, usize, usize), grid_xy: &[[f32; 2]]) -> Vec<f32> {
    let mut out = vec![0f32; grid_xy.len() * c];
    if c > 0 {
        for (g, row) in grid_xy.iter().zip(out.chunks_exact_mut(c)) {
            bilinear_sample_hwc(hwc, h, w, c, g[0], g[1], row);
        }
    }
    out
}

/// Every intermediate of the visual branch (conformance stage names in brackets).
#[derive(Clone, Debug)]
pub struct VisualStages {
    /// `[1 + gh·gw, D]` (`dino.pos_embed`).
    pub pos_embed: Tensor,
    /// `[N, 2]` (`visual.grid_xy`).
    pub grid_xy: Tensor,
    /// `[gh·gw, D]` (`dino.patch_tokens`).
    pub patch_tokens: Tensor,
    /// `[D, gh, gw]` (`dino.refined`).
    pub refined: Tensor,
    /// `[N, D]` (`visual.sampled`).
    pub sampled: Tensor,
    /// `[N, d]` (`visual.proj`).
    pub proj: Tensor,
}

/// The refine convolution.
#[derive(Clone, Debug)]
pub struct RefineConv {
    /// `[D, D, 3, 3]`.
    pub weight: Tensor,
    pub bias: Tensor,
    pub kernels: Kernels,
}

impl RefineConv {
    pub fn new(vb: VarBuilder, d: usize, k: &Kernels) -> Result<Self> {
        Ok(RefineConv {
            weight: vb.get((d, d, 3, 3), "weight")?,
            bias: vb.get(d, "bias")?,
            kernels: *k,
        })
    }
    /// `[1, D, gh, gw]` → `[1, D, gh, gw]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        ops::conv2d(&self.kernels, x, &self.weight, &self.bias, 1)
    }
}

/// DINOv2 + refine conv + per-point sampling + W_v.
#[derive(Clone, Debug)]
pub struct VisualBranch {
    pub backbone: DinoVisionTransformer,
    pub refine_conv: RefineConv,
    pub proj: Lin,
}

impl VisualBranch {
    /// Weights under `vb` = `visual`.
    pub fn new(vb: VarBuilder, cfg: &ModelConfig, k: &Kernels) -> Result<Self> {
        let d = cfg.vit.embed_dim;
        Ok(VisualBranch {
            backbone: DinoVisionTransformer::new(vb.pp("backbone"), &cfg.vit, k)?,
            refine_conv: RefineConv::new(vb.pp("refine_conv"), d, k)?,
            proj: Lin::new(vb.pp("proj"), d, cfg.embed_dim, k)?,
        })
    }

    /// Patch tokens `[gh·gw, D]`, the refined grid `[D, gh, gw]` and the position embedding
    /// `[1 + gh·gw, D]` for one normalized crop `[1, 3, H, W]`.
    pub fn grid(&self, crop: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        let out = self.backbone.forward_tokens(crop)?;
        let (gh, gw) = (out.gh, out.gw);
        let d = self.backbone.cfg.embed_dim;
        let tokens = out.patch_tokens.squeeze(0)?;
        let grid = tokens.t()?.reshape((1, d, gh, gw))?;
        let refined = self.refine_conv.forward(&grid)?.squeeze(0)?;
        Ok((tokens, refined, out.pos_embed.squeeze(0)?))
    }

    /// Samples the refined grid `[D, gh, gw]` at grid locations `[N, 2]`: `[N, D]`.
    pub fn sample(&self, refined: &Tensor, grid_xy: &[[f32; 2]]) -> Result<Tensor> {
        let (d, gh, gw) = refined.dims3()?;
        let hwc = channels_last(refined)?;
        Tensor::from_vec(sample_hwc(&hwc, (gh, gw, d), grid_xy), (grid_xy.len(), d), refined.device())
    }

    /// W_v of the refined grid sampled at `grid_xy`, `[N, d]`: `sample(refined) · W_vᵀ + b`,
    /// computed as `sample(refined · W_vᵀ) + b`. Bilinear sampling is linear in the grid (each
    /// output is a weighted sum of at most four cells, zeros outside), so the two are the same
    /// function up to rounding, and W_v runs on the gh·gw cells instead of the N points: at the
    /// paper's 256 cells and 1024 points a quarter of its multiply-adds. [`Self::forward_stages`]
    /// takes this path when there are fewer cells than points.
    pub fn project(&self, refined: &Tensor, grid_xy: &[[f32; 2]]) -> Result<Tensor> {
        let (d, gh, gw) = refined.dims3()?;
        let cells = Tensor::from_vec(channels_last(refined)?, (gh * gw, d), refined.device())?;
        self.project_cells(&cells, (gh, gw), grid_xy)
    }

    /// [`Self::project`] from the grid's cells `[gh·gw, D]` (channels last).
    fn project_cells(
        &self,
        cells: &Tensor,
        (gh, gw): (usize, usize),
        grid_xy: &[[f32; 2]],
    ) -> Result<Tensor> {
        let grid = ops::linear(cells, &self.proj.weight, None)?;
        let dout = grid.dim(1)?;
        let grid: Vec<f32> = grid.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1()?;
        let bias: Vec<f32> = self.proj.bias.to_dtype(candle_core::DType::F32)?.to_vec1()?;
        let mut out = sample_hwc(&grid, (gh, gw, dout), grid_xy);
        for row in out.chunks_exact_mut(dout.max(1)) {
            for (v, b) in row.iter_mut().zip(&bias) {
                *v += b;
            }
        }
        Tensor::from_vec(out, (grid_xy.len(), dout), cells.device())
    }

    /// Runs the whole branch and returns every stage.
    pub fn forward_stages(
        &self,
        crop: &Tensor,
        uv: &Tensor,
        window: CropWindow,
    ) -> Result<VisualStages> {
        let (patch_tokens, refined, pos_embed) = self.grid(crop)?;
        let (_, gh, gw) = refined.dims3()?;
        let uv: Vec<[f32; 2]> = uv
            .to_dtype(candle_core::DType::F32)?
            .to_vec2::<f32>()?
            .into_iter()
            .map(|r| [r[0], r[1]])
            .collect();
        let gxy = grid_locations(&uv, window, gh, gw);
        // The grid channels last once, for the sampling and (moved) for W_v on the cells.
        let d = refined.dim(0)?;
        let hwc = channels_last(&refined)?;
        let dev = refined.device();
        let sampled = Tensor::from_vec(sample_hwc(&hwc, (gh, gw, d), &gxy), (gxy.len(), d), dev)?;
        // W_v on whichever is smaller, the grid's cells or the points (the same function).
        let proj = if gh * gw < gxy.len() {
            let cells = Tensor::from_vec(hwc, (gh * gw, d), dev)?;
            self.project_cells(&cells, (gh, gw), &gxy)?
        } else {
            self.proj.forward(&sampled)?
        };
        let flat: Vec<f32> = gxy.iter().flat_map(|g| [g[0], g[1]]).collect();
        let grid_xy = Tensor::from_vec(flat, (gxy.len(), 2), refined.device())?;
        Ok(VisualStages {
            pos_embed,
            grid_xy,
            patch_tokens,
            refined,
            sampled,
            proj,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::golden_init::golden_network_with;
    use candle_core::Device;

    /// W_v on the grid then sampled is W_v on the samples, up to rounding: at cell centres,
    /// between cells, on the border (half the corners outside) and wholly outside (the bias).
    #[test]
    fn projecting_the_grid_is_projecting_the_samples() {
        let cfg = ModelConfig::small();
        let net = golden_network_with(&cfg, 3, &Kernels::default()).unwrap();
        let v = &net.visual;
        let d = cfg.vit.embed_dim;
        let refined = Tensor::randn(0f32, 1.0, (d, 8, 8), &Device::Cpu).unwrap();
        let mut gxy: Vec<[f32; 2]> = (0..200)
            .map(|i| [(i % 17) as f32 * 0.43 - 0.4, (i % 13) as f32 * 0.61 - 0.3])
            .collect();
        gxy.extend([[0.0, 0.0], [7.0, 7.0], [-0.5, 3.0], [7.5, 7.5], [-3.0, 2.0], [20.0, 1.0]]);
        let direct = v
            .proj
            .forward(&v.sample(&refined, &gxy).unwrap())
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        let reordered = v.project(&refined, &gxy).unwrap().to_vec2::<f32>().unwrap();
        let bias = v.proj.bias.to_vec1::<f32>().unwrap();
        assert_eq!(direct.len(), gxy.len());
        let scale = direct.iter().flatten().fold(0f32, |m, x| m.max(x.abs()));
        for (i, (a, b)) in direct.iter().zip(&reordered).enumerate() {
            for (j, (x, y)) in a.iter().zip(b).enumerate() {
                assert!(
                    (x - y).abs() <= 2e-6 * scale,
                    "point {i} {:?} column {j}: {x} against {y}",
                    gxy[i]
                );
            }
        }
        // Wholly outside: exactly the bias on both paths.
        for i in [gxy.len() - 2, gxy.len() - 1] {
            assert_eq!(reordered[i], bias, "point {:?}", gxy[i]);
            assert_eq!(direct[i], bias, "point {:?}", gxy[i]);
        }
    }

    /// The backbone keeps the first grid's position embedding and recomputes any other. The
    /// first grid is an interpolated one (the small model's stored grid is its own 8 × 8).
    #[test]
    fn the_kept_position_embedding_is_the_interpolated_one() {
        let cfg = ModelConfig::small();
        assert_eq!(cfg.vit.pos_embed_grid, cfg.grid());
        let net = golden_network_with(&cfg, 4, &Kernels::default()).unwrap();
        let vit = &net.visual.backbone;
        let p = cfg.vit.patch_size;
        let g = cfg.grid();
        for g in [g / 2, g / 2, g, g / 2, 3, g / 2] {
            let crop = Tensor::randn(0f32, 1.0, (1, 3, g * p, g * p), &Device::Cpu).unwrap();
            let out = vit.forward_tokens(&crop).unwrap();
            let want = vit.interpolate_pos_encoding(g, g).unwrap();
            let diff = (out.pos_embed - want).unwrap().abs().unwrap();
            assert_eq!(diff.max_all().unwrap().to_scalar::<f32>().unwrap(), 0.0, "grid {g}");
        }
    }
}
