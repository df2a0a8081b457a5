//! DINOv2 vision transformer (paper §3.2 and supplement "Network Implementation Details"; CONVENTIONS §3).
//!
//! Written to the hub implementation (`facebookresearch/dinov2`, `vision_transformer.py`), not to
//! candle-transformers' `dinov2.rs`: LayerNorm eps from the config (1e-6), exact erf GELU,
//! LayerScale, optional register tokens, and the position embedding interpolated as
//! `interpolate_pos_encoding` does — bicubic with `scale_factor = (g + offset) / G0` when
//! `interpolate_offset ≠ 0` and there are no registers, else with `size=` (and antialias for the
//! register variants); no interpolation when the grid already matches and is square.
//! The patch embedding (a stride-14 14×14 convolution) is computed as one matrix product over
//! non-overlapping patches.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::VitConfig;
use super::interpolate::{Resize, bicubic_hwc};
use super::ops::{self, Kernels, LinearWeight};
use super::reslayer::Lin;

/// `torch.nn.LayerNorm` with weight and bias.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    pub weight: Tensor,
    pub bias: Tensor,
    pub eps: f64,
    pub kernels: Kernels,
}

impl LayerNorm {
    pub fn new(vb: VarBuilder, dim: usize, eps: f64, k: &Kernels) -> Result<Self> {
        Ok(LayerNorm {
            weight: vb.get(dim, "weight")?,
            bias: vb.get(dim, "bias")?,
            eps,
            kernels: *k,
        })
    }
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        ops::layer_norm(&self.kernels, x, &self.weight, &self.bias, self.eps)
    }
}

/// Patch embedding: Conv2d(3 → D, kernel = stride = P), as a matrix product.
#[derive(Clone, Debug)]
pub struct PatchEmbed {
    /// `[D, 3·P·P]`.
    pub weight: LinearWeight,
    pub bias: Tensor,
    pub patch: usize,
}

impl PatchEmbed {
    pub fn new(vb: VarBuilder, cfg: &VitConfig, k: &Kernels) -> Result<Self> {
        let p = cfg.patch_size;
        let vb = vb.pp("proj");
        let w = vb.get((cfg.embed_dim, 3, p, p), "weight")?;
        Ok(PatchEmbed {
            weight: LinearWeight::new(w.reshape((cfg.embed_dim, 3 * p * p))?, k)?,
            bias: vb.get(cfg.embed_dim, "bias")?,
            patch: p,
        })
    }

    /// `[B, 3, H, W]` → `[B, (H/P)·(W/P), D]` (row-major over the patch grid).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let p = self.patch;
        if h % p != 0 || w % p != 0 {
            candle_core::bail!("image {h}×{w} is not a multiple of the patch size {p}");
        }
        let (gh, gw) = (h / p, w / p);
        let patches = x
            .reshape((b, c, gh, p, gw, p))?
            .permute((0, 2, 4, 1, 3, 5))?
            .contiguous()?
            .reshape((b * gh * gw, c * p * p))?;
        let y = ops::linear(&patches, &self.weight, Some(&self.bias))?;
        y.reshape((b, gh * gw, ()))
    }
}

/// Multi-head self-attention with a fused qkv projection (rows q, k, v).
#[derive(Clone, Debug)]
pub struct Attention {
    pub qkv: Lin,
    pub proj: Lin,
    pub num_heads: usize,
}

impl Attention {
    pub fn new(vb: VarBuilder, cfg: &VitConfig, k: &Kernels) -> Result<Self> {
        Self::new_scaled(vb, cfg, None, k)
    }

    /// With `proj` scaled by `gamma` (LayerScale folded in at load).
    pub fn new_scaled(
        vb: VarBuilder,
        cfg: &VitConfig,
        gamma: Option<&Tensor>,
        k: &Kernels,
    ) -> Result<Self> {
        let d = cfg.embed_dim;
        Ok(Attention {
            qkv: Lin::new(vb.pp("qkv"), d, 3 * d, k)?,
            proj: Lin::new_scaled(vb.pp("proj"), d, d, gamma, k)?,
            num_heads: cfg.num_heads,
        })
    }
}

impl Module for Attention {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let qkv = self.qkv.forward(x)?;
        let k = self.qkv.weight.kernels();
        self.proj.forward(&ops::attention(k, &qkv, self.num_heads)?)
    }
}

/// Two-layer MLP with exact GELU.
#[derive(Clone, Debug)]
pub struct Mlp {
    pub fc1: Lin,
    pub fc2: Lin,
}

impl Mlp {
    pub fn new(vb: VarBuilder, cfg: &VitConfig, k: &Kernels) -> Result<Self> {
        Self::new_scaled(vb, cfg, None, k)
    }

    /// With `fc2` scaled by `gamma` (LayerScale folded in at load).
    pub fn new_scaled(
        vb: VarBuilder,
        cfg: &VitConfig,
        gamma: Option<&Tensor>,
        k: &Kernels,
    ) -> Result<Self> {
        let d = cfg.embed_dim;
        let hidden = d * cfg.mlp_ratio;
        Ok(Mlp {
            fc1: Lin::new(vb.pp("fc1"), d, hidden, k)?,
            fc2: Lin::new_scaled(vb.pp("fc2"), hidden, d, gamma, k)?,
        })
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let k = self.fc1.weight.kernels();
        self.fc2.forward(&ops::gelu_erf(k, &self.fc1.forward(x)?)?)
    }
}

/// Transformer block: `x += ls1(attn(norm1(x)))`, `x += ls2(mlp(norm2(x)))`.
///
/// LayerScale is folded into the layer before it at load time (`attn.proj` and `mlp.fc2` rows
/// and biases multiplied by γ, which is the same function up to rounding), and the residual sum
/// is accumulated by that layer's gemm ([`ops::linear_residual`]): no elementwise passes.
#[derive(Clone, Debug)]
pub struct Block {
    pub norm1: LayerNorm,
    /// `proj` already scaled by `ls1.gamma`.
    pub attn: Attention,
    pub norm2: LayerNorm,
    /// `fc2` already scaled by `ls2.gamma`.
    pub mlp: Mlp,
}

impl Block {
    pub fn new(vb: VarBuilder, cfg: &VitConfig, k: &Kernels) -> Result<Self> {
        let d = cfg.embed_dim;
        let eps = cfg.layer_norm_eps;
        let ls1 = vb.pp("ls1").get(d, "gamma")?;
        let ls2 = vb.pp("ls2").get(d, "gamma")?;
        let attn = Attention::new_scaled(vb.pp("attn"), cfg, Some(&ls1), k)?;
        let mlp = Mlp::new_scaled(vb.pp("mlp"), cfg, Some(&ls2), k)?;
        Ok(Block {
            norm1: LayerNorm::new(vb.pp("norm1"), d, eps, k)?,
            attn,
            norm2: LayerNorm::new(vb.pp("norm2"), d, eps, k)?,
            mlp,
        })
    }
}

impl Module for Block {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.norm1.forward(x)?;
        let qkv = self.attn.qkv.forward(&h)?;
        let a = ops::attention(&self.norm1.kernels, &qkv, self.attn.num_heads)?;
        let p = &self.attn.proj;
        let x = ops::linear_residual(&a, &p.weight, Some(&p.bias), x)?;
        let h = self.norm2.forward(&x)?;
        let f1 = &self.mlp.fc1;
        let f = ops::linear_gelu(&h, &f1.weight, Some(&f1.bias))?;
        let f2 = &self.mlp.fc2;
        ops::linear_residual(&f, &f2.weight, Some(&f2.bias), &x)
    }
}

/// What the backbone computes for one batch.
#[derive(Clone, Debug)]
pub struct BackboneOutput {
    /// `[B, gh·gw, D]` after the final norm (cls and registers dropped).
    pub patch_tokens: Tensor,
    /// `[1, 1 + gh·gw, D]`, the position embedding added to `[cls, patches]`.
    pub pos_embed: Tensor,
    pub gh: usize,
    pub gw: usize,
}

/// The DINOv2 backbone (no classifier head; the hub's `mask_token` is not used at inference).
#[derive(Clone, Debug)]
pub struct DinoVisionTransformer {
    pub patch_embed: PatchEmbed,
    /// `[1, 1, D]`.
    pub cls_token: Tensor,
    /// `[1, 1 + G0², D]`.
    pub pos_embed: Tensor,
    /// `[1, R, D]` when R > 0.
    pub register_tokens: Option<Tensor>,
    pub blocks: Vec<Block>,
    pub norm: LayerNorm,
    pub cfg: VitConfig,
    /// The position embedding of the first grid [`Self::forward_tokens`] saw, kept (shared by
    /// clones): it depends only on `pos_embed`, `cfg` and the grid, and the estimator's crops all
    /// have the configured size. (Replacing `pos_embed` or `cfg` after a forward pass would leave
    /// it stale; nothing in the crate does.)
    pos_cache: std::sync::Arc<std::sync::OnceLock<((usize, usize), Tensor)>>,
}

impl DinoVisionTransformer {
    pub fn new(vb: VarBuilder, cfg: &VitConfig, k: &Kernels) -> Result<Self> {
        let d = cfg.embed_dim;
        let g0 = cfg.pos_embed_grid;
        let register_tokens = if cfg.num_register_tokens > 0 {
            Some(vb.get((1, cfg.num_register_tokens, d), "register_tokens")?)
        } else {
            None
        };
        let blocks = (0..cfg.depth)
            .map(|i| Block::new(vb.pp("blocks").pp(i), cfg, k))
            .collect::<Result<Vec<_>>>()?;
        Ok(DinoVisionTransformer {
            patch_embed: PatchEmbed::new(vb.pp("patch_embed"), cfg, k)?,
            cls_token: vb.get((1, 1, d), "cls_token")?,
            pos_embed: vb.get((1, 1 + g0 * g0, d), "pos_embed")?,
            register_tokens,
            blocks,
            norm: LayerNorm::new(vb.pp("norm"), d, cfg.layer_norm_eps, k)?,
            cfg: cfg.clone(),
            pos_cache: Default::default(),
        })
    }

    /// The position embedding for a `gh × gw` patch grid, `[1, 1 + gh·gw, D]`
    /// (`interpolate_pos_encoding`).
    pub fn interpolate_pos_encoding(&self, gh: usize, gw: usize) -> Result<Tensor> {
        let g0 = self.cfg.pos_embed_grid;
        let d = self.cfg.embed_dim;
        if gh * gw == g0 * g0 && gh == gw {
            return Ok(self.pos_embed.clone());
        }
        let class = self.pos_embed.narrow(1, 0, 1)?;
        let patch: Vec<f32> = self
            .pos_embed
            .narrow(1, 1, g0 * g0)?
            .flatten_all()?
            .to_vec1()?;
        // DINOv2 names the image's dims (w, h) = (H, W), so its (w0, h0) is our (gh, gw).
        let (o0, o1) = (gh, gw);
        let offset = self.cfg.interpolate_offset;
        let resize = if offset != 0.0 && self.cfg.num_register_tokens == 0 {
            Resize::ScaleFactor {
                sy: (o0 as f64 + offset) / g0 as f64,
                sx: (o1 as f64 + offset) / g0 as f64,
            }
        } else {
            Resize::Size { h: o0, w: o1 }
        };
        let (out, r0, r1) = bicubic_hwc(&patch, g0, g0, d, resize, self.cfg.interpolate_antialias);
        if (r0, r1) != (o0, o1) {
            candle_core::bail!(
                "position-embedding interpolation gave a {r0}×{r1} grid, expected {o0}×{o1}"
            );
        }
        let patch = Tensor::from_vec(out, (1, o0 * o1, d), self.pos_embed.device())?;
        Tensor::cat(&[&class, &patch], 1)
    }

    /// Patch tokens after the final norm, cls and registers dropped: `[B, gh·gw, D]`, and the grid.
    pub fn forward_patch_tokens(&self, x: &Tensor) -> Result<(Tensor, usize, usize)> {
        let out = self.forward_tokens(x)?;
        Ok((out.patch_tokens, out.gh, out.gw))
    }

    /// Patch tokens, the grid and the position embedding used.
    pub fn forward_tokens(&self, x: &Tensor) -> Result<BackboneOutput> {
        let (b, _, h, w) = x.dims4()?;
        let p = self.cfg.patch_size;
        let (gh, gw) = (h / p, w / p);
        let d = self.cfg.embed_dim;
        let tokens = self.patch_embed.forward(x)?;
        let cls = self.cls_token.broadcast_as((b, 1, d))?;
        let tokens = Tensor::cat(&[&cls, &tokens], 1)?;
        let pos_embed = match self.pos_cache.get() {
            Some((grid, p)) if *grid == (gh, gw) => p.clone(),
            _ => {
                let p = self.interpolate_pos_encoding(gh, gw)?;
                let _ = self.pos_cache.set(((gh, gw), p.clone()));
                p
            }
        };
        let mut tokens = tokens.broadcast_add(&pos_embed)?;
        if let Some(reg) = &self.register_tokens {
            let r = reg.dim(1)?;
            let reg = reg.broadcast_as((b, r, d))?;
            tokens = Tensor::cat(
                &[
                    &tokens.narrow(1, 0, 1)?,
                    &reg,
                    &tokens.narrow(1, 1, gh * gw)?,
                ],
                1,
            )?;
        }
        for blk in &self.blocks {
            tokens = blk.forward(&tokens)?;
        }
        let tokens = self.norm.forward(&tokens)?;
        let skip = 1 + self.cfg.num_register_tokens;
        Ok(BackboneOutput {
            patch_tokens: tokens.narrow(1, skip, gh * gw)?.contiguous()?,
            pos_embed,
            gh,
            gw,
        })
    }
}

impl Module for DinoVisionTransformer {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_patch_tokens(x)?.0)
    }
}
