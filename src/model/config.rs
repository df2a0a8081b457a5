//! Model configuration (paper supplement "Network Implementation Details"; SPEC §3–§6).
//!
//! The same struct, serialized as JSON, is stored in every weights file's safetensors metadata
//! (`unipose9d.config`) and in every golden case (`case.json` → `model_config`), so the PyTorch
//! reference and the engine build exactly the same network.

use serde::{Deserialize, Serialize};

/// DINOv2 ViT backbone configuration (SPEC §3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VitConfig {
    /// Patch size in pixels (14 for every DINOv2 model).
    pub patch_size: usize,
    /// Token width D (384 for ViT-S/14).
    pub embed_dim: usize,
    /// Number of transformer blocks.
    pub depth: usize,
    /// Attention heads (head width = embed_dim / num_heads).
    pub num_heads: usize,
    /// MLP hidden width = mlp_ratio · embed_dim.
    pub mlp_ratio: usize,
    /// Register tokens (0, or 4 for the `*_reg` variants).
    pub num_register_tokens: usize,
    /// Side of the stored position-embedding grid (37 for the hub checkpoints: 518 / 14).
    pub pos_embed_grid: usize,
    /// LayerNorm epsilon (1e-6).
    pub layer_norm_eps: f64,
    /// DINOv2 `interpolate_offset` (0.1); used with `scale_factor` when there are no registers.
    pub interpolate_offset: f64,
    /// DINOv2 `interpolate_antialias`: false for the original models, true for register variants
    /// (which also interpolate with `size=` instead of `scale_factor=`).
    pub interpolate_antialias: bool,
}

/// Multi-radius PointNet configuration (SPEC §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointNetConfig {
    /// Ball-query radii in metres.
    pub radii: Vec<f64>,
    /// Neighbours per ball (first K in index order).
    pub neighbours: Vec<usize>,
    /// Widths of the three per-radius ResLayers (input is 3).
    pub radius_dims: Vec<usize>,
    /// Widths of the three fuse ResLayers (input is radii.len() · radius_dims.last()).
    pub fuse_dims: Vec<usize>,
}

/// The whole network (SPEC §3–§6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub vit: VitConfig,
    /// Side of the square crop fed to the ViT (224 → a 16×16 grid).
    pub image_size: usize,
    /// Common embedding width d of W_v and W_g (512); a point feature is 2d wide.
    pub embed_dim: usize,
    pub pointnet: PointNetConfig,
    /// Width of the pair encoder ResLayers (512).
    pub pair_dim: usize,
    /// Number of pair encoder ResLayers (5).
    pub pair_layers: usize,
    /// Widths of the box head ResLayers (256, 64, 3).
    pub box_dims: Vec<usize>,
    /// Widths of the first two NOCS head ResLayers (512, 512); the third outputs the GM.
    pub nocs_dims: Vec<usize>,
    /// Gaussian-mixture components Kc (32).
    pub gm_components: usize,
    /// Sinusoidal time embedding width (512: 256 cos, then 256 sin).
    pub time_dim: usize,
    /// NOCS dimensionality per pair (6 = two 3D points).
    pub nocs_channels: usize,
}

impl VitConfig {
    /// DINOv2 ViT-S/14 (the paper's backbone).
    pub fn vits14() -> Self {
        Self::dinov2(384, 12, 6)
    }
    /// DINOv2 ViT-B/14.
    pub fn vitb14() -> Self {
        Self::dinov2(768, 12, 12)
    }
    /// DINOv2 ViT-L/14.
    pub fn vitl14() -> Self {
        Self::dinov2(1024, 24, 16)
    }
    /// DINOv2 ViT-g/14 (the hub model uses a SwiGLU MLP; only the shape preset is given here).
    pub fn vitg14() -> Self {
        Self::dinov2(1536, 40, 24)
    }
    /// Same model with 4 register tokens (`dinov2_*_reg`): interpolation by size with antialias.
    pub fn with_registers(mut self) -> Self {
        self.num_register_tokens = 4;
        self.interpolate_antialias = true;
        self
    }
    fn dinov2(embed_dim: usize, depth: usize, num_heads: usize) -> Self {
        VitConfig {
            patch_size: 14,
            embed_dim,
            depth,
            num_heads,
            mlp_ratio: 4,
            num_register_tokens: 0,
            pos_embed_grid: 37,
            layer_norm_eps: 1e-6,
            interpolate_offset: 0.1,
            interpolate_antialias: false,
        }
    }
}

impl Default for PointNetConfig {
    fn default() -> Self {
        PointNetConfig {
            radii: vec![0.02, 0.04, 0.08],
            neighbours: vec![16, 32, 64],
            radius_dims: vec![128, 128, 128],
            fuse_dims: vec![256, 256, 512],
        }
    }
}

impl ModelConfig {
    /// The paper's network: DINOv2 ViT-S/14 at 224 px, d = 512, 32 mixture components.
    pub fn vits14() -> Self {
        Self::with_vit(VitConfig::vits14())
    }
    /// The paper's heads on a ViT-B/14 backbone.
    pub fn vitb14() -> Self {
        Self::with_vit(VitConfig::vitb14())
    }
    /// The paper's heads on a ViT-L/14 backbone.
    pub fn vitl14() -> Self {
        Self::with_vit(VitConfig::vitl14())
    }
    /// The paper's heads on a ViT-g/14 backbone.
    pub fn vitg14() -> Self {
        Self::with_vit(VitConfig::vitg14())
    }
    /// A small network of the same architecture for fast tests and CPU training:
    /// ViT 4 blocks × 96 wide (3 heads) at 112 px (8×8 grid, stored grid 8), d = 64,
    /// PointNet 32/32/32 → 64/64/64, pair/box/NOCS widths 128, 8 mixture components.
    pub fn small() -> Self {
        ModelConfig {
            vit: VitConfig {
                patch_size: 14,
                embed_dim: 96,
                depth: 4,
                num_heads: 3,
                mlp_ratio: 4,
                num_register_tokens: 0,
                pos_embed_grid: 8,
                layer_norm_eps: 1e-6,
                interpolate_offset: 0.1,
                interpolate_antialias: false,
            },
            image_size: 112,
            embed_dim: 64,
            pointnet: PointNetConfig {
                radii: vec![0.02, 0.04, 0.08],
                neighbours: vec![16, 32, 64],
                radius_dims: vec![32, 32, 32],
                fuse_dims: vec![64, 64, 64],
            },
            pair_dim: 128,
            pair_layers: 5,
            box_dims: vec![64, 32, 3],
            nocs_dims: vec![128, 128],
            gm_components: 8,
            time_dim: 128,
            nocs_channels: 6,
        }
    }
    fn with_vit(vit: VitConfig) -> Self {
        ModelConfig {
            vit,
            image_size: 224,
            embed_dim: 512,
            pointnet: PointNetConfig::default(),
            pair_dim: 512,
            pair_layers: 5,
            box_dims: vec![256, 64, 3],
            nocs_dims: vec![512, 512],
            gm_components: 32,
            time_dim: 512,
            nocs_channels: 6,
        }
    }
    /// Patch grid side at the configured image size (224 / 14 = 16).
    pub fn grid(&self) -> usize {
        self.image_size / self.vit.patch_size
    }
    /// Width of the NOCS head's raw output: Kc · channels means, then Kc logits.
    pub fn gm_output_dim(&self) -> usize {
        self.gm_components * self.nocs_channels + self.gm_components
    }
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self::vits14()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vits14_matches_the_paper() {
        let c = ModelConfig::vits14();
        assert_eq!(c.grid(), 16);
        assert_eq!(c.gm_output_dim(), 224);
        assert_eq!(c.vit.embed_dim / c.vit.num_heads, 64);
        let json = serde_json::to_string(&c).unwrap();
        let back: ModelConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
    }
}
