//! Model configuration (paper supplement "Network Implementation Details"; CONVENTIONS §3–§6).
//!
//! The same struct, serialized as JSON, is stored in every weights file's safetensors metadata
//! (`unipose9d.config`) and in every golden case (`case.json` → `model_config`), so the PyTorch
//! reference and the engine build exactly the same network.

use serde::{Deserialize, Serialize};

/// DINOv2 ViT backbone configuration (CONVENTIONS §3).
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

/// Multi-radius PointNet configuration (CONVENTIONS §4).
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

/// The whole network (CONVENTIONS §3–§6).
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

/// Largest `image_size` a model may have (74 patches of 14 a side: 5 476 tokens).
pub const MAX_MODEL_IMAGE_SIZE: usize = 1036;
/// Largest layer width (and embedding width) a model may have.
pub const MAX_MODEL_WIDTH: usize = 8192;
/// Largest ball-query neighbour count.
pub const MAX_NEIGHBOURS: usize = 1024;

impl ModelConfig {
    /// Every problem with the config, one message per problem (empty when it is valid): positive
    /// sizes within bounds ([`MAX_MODEL_WIDTH`], [`MAX_MODEL_IMAGE_SIZE`], [`MAX_NEIGHBOURS`]),
    /// heads dividing the ViT width, `image_size` a multiple of the patch, positive finite radii,
    /// a finite positive LayerNorm epsilon, a 3-wide box head and 6 NOCS channels. The first list
    /// holds the out-of-bound sizes (with those the tensor list cannot even be computed), the
    /// second the other problems.
    pub fn problems(&self) -> (Vec<String>, Vec<String>) {
        let mut bounds = Vec::new();
        let mut other = Vec::new();
        let mut range = |name: &str, v: usize, lo: usize, hi: usize| {
            if !(lo..=hi).contains(&v) {
                bounds.push(format!("{name} = {v} must be in {lo}..={hi}"));
            }
        };
        let v = &self.vit;
        let w = MAX_MODEL_WIDTH;
        range("vit.patch_size", v.patch_size, 1, 64);
        range("vit.embed_dim", v.embed_dim, 1, w);
        range("vit.num_heads", v.num_heads, 1, 256);
        range("vit.depth", v.depth, 0, 128);
        range("vit.mlp_ratio", v.mlp_ratio, 1, 16);
        range("vit.num_register_tokens", v.num_register_tokens, 0, 64);
        range("vit.pos_embed_grid", v.pos_embed_grid, 1, 256);
        range("image_size", self.image_size, 1, MAX_MODEL_IMAGE_SIZE);
        range("embed_dim", self.embed_dim, 1, w);
        range("pair_dim", self.pair_dim, 1, w);
        range("pair_layers", self.pair_layers, 1, 64);
        range("gm_components", self.gm_components, 1, 1024);
        range("time_dim", self.time_dim, 2, w);
        range("nocs_channels", self.nocs_channels, 1, 64);
        let pn = &self.pointnet;
        range("pointnet.radii count", pn.radii.len(), 1, 16);
        for (name, dims) in [
            ("pointnet.radius_dims", &pn.radius_dims),
            ("pointnet.fuse_dims", &pn.fuse_dims),
            ("box_dims", &self.box_dims),
            ("nocs_dims", &self.nocs_dims),
        ] {
            range(&format!("{name} count"), dims.len(), 1, 64);
            for (i, &d) in dims.iter().enumerate() {
                range(&format!("{name}[{i}]"), d, 1, w);
            }
        }
        for (i, &k) in pn.neighbours.iter().enumerate() {
            range(&format!("pointnet.neighbours[{i}]"), k, 1, MAX_NEIGHBOURS);
        }
        if v.num_heads > 0 && !v.embed_dim.is_multiple_of(v.num_heads) {
            other.push(format!(
                "vit.num_heads = {} does not divide vit.embed_dim = {}",
                v.num_heads, v.embed_dim
            ));
        }
        if v.patch_size > 0
            && (!self.image_size.is_multiple_of(v.patch_size) || self.image_size == 0)
        {
            other.push(format!(
                "image_size = {} is not a positive multiple of vit.patch_size = {}",
                self.image_size, v.patch_size
            ));
        }
        if !(v.layer_norm_eps.is_finite() && v.layer_norm_eps > 0.0) {
            other.push(format!(
                "vit.layer_norm_eps = {} must be finite and positive",
                v.layer_norm_eps
            ));
        }
        if !v.interpolate_offset.is_finite() {
            other.push(format!(
                "vit.interpolate_offset = {} must be finite",
                v.interpolate_offset
            ));
        }
        if pn.radii.len() != pn.neighbours.len() {
            other.push(format!(
                "pointnet has {} radii but {} neighbour counts",
                pn.radii.len(),
                pn.neighbours.len()
            ));
        }
        for (i, &r) in pn.radii.iter().enumerate() {
            if !(r.is_finite() && r > 0.0 && r <= 100.0) {
                other.push(format!(
                    "pointnet.radii[{i}] = {r} must be finite, positive and at most 100 m"
                ));
            }
        }
        if !self.time_dim.is_multiple_of(2) {
            other.push(format!("time_dim = {} must be even", self.time_dim));
        }
        if self.box_dims.last().is_some_and(|&d| d != 3) {
            other.push(format!(
                "box_dims must end in 3 (the box size), found {:?}",
                self.box_dims
            ));
        }
        if self.nocs_channels != 6 {
            other.push(format!(
                "nocs_channels = {} must be 6 (two 3D points per pair)",
                self.nocs_channels
            ));
        }
        (bounds, other)
    }

    /// Checks the config (see [`ModelConfig::problems`]); the error lists every problem.
    pub fn validate(&self) -> crate::Result<()> {
        let (mut a, b) = self.problems();
        a.extend(b);
        if a.is_empty() {
            Ok(())
        } else {
            Err(crate::Error::Config {
                message: format!("model config: {}", a.join("; ")),
            })
        }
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

    #[test]
    fn presets_validate_and_bad_configs_list_every_problem() {
        for c in [
            ModelConfig::vits14(),
            ModelConfig::vitb14(),
            ModelConfig::vitl14(),
            ModelConfig::vitg14(),
            ModelConfig::small(),
        ] {
            c.validate().unwrap();
        }
        let mut c = ModelConfig::small();
        c.pointnet.neighbours = vec![0, 0, 0];
        c.vit.num_heads = 5;
        c.image_size = 113;
        c.vit.layer_norm_eps = -1e-6;
        let msg = c.validate().unwrap_err().to_string();
        for needle in [
            "pointnet.neighbours[0] = 0",
            "num_heads = 5 does not divide",
            "image_size = 113",
            "layer_norm_eps = -0.000001",
        ] {
            assert!(msg.contains(needle), "{needle} not in {msg}");
        }
        let mut c = ModelConfig::small();
        c.pointnet.neighbours = vec![1_000_000_000, 16, 32];
        c.image_size = 28000;
        let (bounds, _) = c.problems();
        assert_eq!(bounds.len(), 2, "{bounds:?}");
    }
}
