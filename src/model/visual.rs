//! Visual branch (paper §3.2, supplement "Visual Branch"; CONVENTIONS §3): DINOv2 patch tokens → 16×16
//! grid → refine conv (3×3, padding 1, bias, no activation) → per-point bilinear sample at the
//! point's pixel → Linear(D → d) (W_v).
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
        let hwc: Vec<f32> = refined.permute((1, 2, 0))?.flatten_all()?.to_vec1()?;
        let n = grid_xy.len();
        let mut out = vec![0f32; n * d];
        for (i, g) in grid_xy.iter().enumerate() {
            bilinear_sample_hwc(&hwc, gh, gw, d, g[0], g[1], &mut out[i * d..(i + 1) * d]);
        }
        Tensor::from_vec(out, (n, d), refined.device())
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
        let sampled = self.sample(&refined, &gxy)?;
        let proj = self.proj.forward(&sampled)?;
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
