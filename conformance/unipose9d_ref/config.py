"""Model configs as plain dicts with exactly the fields of the engine's serde `ModelConfig`
(src/model/config.rs, `deny_unknown_fields`), so `json.dumps(cfg)` is what goes into case.json and the
safetensors metadata (`unipose9d.config`)."""
from __future__ import annotations

import copy


def vit_dinov2(embed_dim: int, depth: int, num_heads: int) -> dict:
    return {
        "patch_size": 14,
        "embed_dim": embed_dim,
        "depth": depth,
        "num_heads": num_heads,
        "mlp_ratio": 4,
        "num_register_tokens": 0,
        "pos_embed_grid": 37,
        "layer_norm_eps": 1e-6,
        "interpolate_offset": 0.1,
        "interpolate_antialias": False,
    }


def vit_with_registers(vit: dict) -> dict:
    """`dinov2_*_reg`: 4 registers, interpolation by `size=` with antialias. The hub register models set
    interpolate_offset = 0, which is what selects `size=` in DINOv2's code; we write 0.0 too, so the
    config reads the same under either rule (registers > 0, or offset == 0)."""
    v = copy.deepcopy(vit)
    v["num_register_tokens"] = 4
    v["interpolate_antialias"] = True
    v["interpolate_offset"] = 0.0
    return v


def pointnet_default() -> dict:
    return {
        "radii": [0.02, 0.04, 0.08],
        "neighbours": [16, 32, 64],
        "radius_dims": [128, 128, 128],
        "fuse_dims": [256, 256, 512],
    }


def with_vit(vit: dict) -> dict:
    return {
        "vit": vit,
        "image_size": 224,
        "embed_dim": 512,
        "pointnet": pointnet_default(),
        "pair_dim": 512,
        "pair_layers": 5,
        "box_dims": [256, 64, 3],
        "nocs_dims": [512, 512],
        "gm_components": 32,
        "time_dim": 512,
        "nocs_channels": 6,
    }


def vits14() -> dict:
    return with_vit(vit_dinov2(384, 12, 6))


def vitb14() -> dict:
    return with_vit(vit_dinov2(768, 12, 12))


def vitl14() -> dict:
    return with_vit(vit_dinov2(1024, 24, 16))


def small() -> dict:
    """`ModelConfig::small()`: ViT 4 blocks x 96 (3 heads) at 112 px (8x8 grid, stored grid 8), d = 64,
    PointNet 32/32/32 -> 64/64/64, pair/box/NOCS widths 128, 8 mixture components."""
    return {
        "vit": {
            "patch_size": 14,
            "embed_dim": 96,
            "depth": 4,
            "num_heads": 3,
            "mlp_ratio": 4,
            "num_register_tokens": 0,
            "pos_embed_grid": 8,
            "layer_norm_eps": 1e-6,
            "interpolate_offset": 0.1,
            "interpolate_antialias": False,
        },
        "image_size": 112,
        "embed_dim": 64,
        "pointnet": {
            "radii": [0.02, 0.04, 0.08],
            "neighbours": [16, 32, 64],
            "radius_dims": [32, 32, 32],
            "fuse_dims": [64, 64, 64],
        },
        "pair_dim": 128,
        "pair_layers": 5,
        "box_dims": [64, 32, 3],
        "nocs_dims": [128, 128],
        "gm_components": 8,
        "time_dim": 128,
        "nocs_channels": 6,
    }


def tiny() -> dict:
    """Only for the converter fixtures in conformance/checkpoints/ (kept to a few hundred kB):
    ViT 4 blocks x 32 (2 heads) at 56 px (4x4 grid, stored grid 4), d = 16, small heads."""
    return {
        "vit": {
            "patch_size": 14,
            "embed_dim": 32,
            "depth": 4,
            "num_heads": 2,
            "mlp_ratio": 4,
            "num_register_tokens": 0,
            "pos_embed_grid": 4,
            "layer_norm_eps": 1e-6,
            "interpolate_offset": 0.1,
            "interpolate_antialias": False,
        },
        "image_size": 56,
        "embed_dim": 16,
        "pointnet": {
            "radii": [0.02, 0.04, 0.08],
            "neighbours": [16, 32, 64],
            "radius_dims": [8, 8, 8],
            "fuse_dims": [16, 16, 16],
        },
        "pair_dim": 32,
        "pair_layers": 5,
        "box_dims": [16, 8, 3],
        "nocs_dims": [32, 32],
        "gm_components": 4,
        "time_dim": 32,
        "nocs_channels": 6,
    }


def gm_output_dim(cfg: dict) -> int:
    return cfg["gm_components"] * cfg["nocs_channels"] + cfg["gm_components"]
