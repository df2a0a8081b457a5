"""DINOv2 ViT (CONVENTIONS §3), written from the DINOv2 paper/code conventions, hub key names.

LayerNorm eps from the config (1e-6), exact erf GELU, LayerScale, no classifier head, optional register
tokens. Position embedding interpolation follows DINOv2's `interpolate_pos_encoding`:
- when the token grid equals the stored grid and the image is square: the stored embedding as is;
- otherwise bicubic (`align_corners=False`) of the stored G0 x G0 grid to (gh, gw), with
  `scale_factor = ((gh + offset) / G0, (gw + offset) / G0)` when `interpolate_offset != 0` and the model
  has no registers (the original models), else `size = (gh, gw)`; `antialias` from the config
  (True for the register variants).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class PatchEmbed(nn.Module):
    def __init__(self, patch: int, dim: int):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=patch, stride=patch)

    def forward(self, x):
        x = self.proj(x)  # [B, D, gh, gw]
        return x.flatten(2).transpose(1, 2)  # [B, gh*gw, D], row-major over (gy, gx)


class LayerScale(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(dim))

    def forward(self, x):
        return x * self.gamma


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.scale = (dim // heads) ** -0.5
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0] * self.scale, qkv[1], qkv[2]
        attn = (q @ k.transpose(-2, -1)).softmax(dim=-1)
        x = (attn @ v).transpose(1, 2).reshape(b, n, c)
        return self.proj(x)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x), approximate="none"))


class Block(nn.Module):
    def __init__(self, dim: int, heads: int, mlp_ratio: int, eps: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = Attention(dim, heads)
        self.ls1 = LayerScale(dim)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = Mlp(dim, mlp_ratio * dim)
        self.ls2 = LayerScale(dim)

    def forward(self, x):
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class DinoVisionTransformer(nn.Module):
    """state_dict names = hub names (minus the unused `mask_token`)."""

    def __init__(self, vit: dict):
        super().__init__()
        self.cfg = vit
        d = vit["embed_dim"]
        g0 = vit["pos_embed_grid"]
        self.patch = vit["patch_size"]
        self.num_reg = vit["num_register_tokens"]
        self.cls_token = nn.Parameter(torch.zeros(1, 1, d))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + g0 * g0, d))
        if self.num_reg > 0:
            self.register_tokens = nn.Parameter(torch.zeros(1, self.num_reg, d))
        self.patch_embed = PatchEmbed(self.patch, d)
        self.blocks = nn.ModuleList(
            [Block(d, vit["num_heads"], vit["mlp_ratio"], vit["layer_norm_eps"]) for _ in range(vit["depth"])]
        )
        self.norm = nn.LayerNorm(d, eps=vit["layer_norm_eps"])

    def uses_size_interpolation(self) -> bool:
        return self.num_reg > 0 or self.cfg["interpolate_offset"] == 0.0

    def interpolated_pos_embed(self, gh: int, gw: int) -> torch.Tensor:
        """[1, 1 + gh*gw, D]: cls position first, then the patch grid row-major."""
        pos = self.pos_embed
        n = pos.shape[1] - 1
        if gh * gw == n and gh == gw:
            return pos
        g0 = int(math.sqrt(n))
        assert g0 * g0 == n
        d = pos.shape[-1]
        cls_pos = pos[:, :1]
        grid = pos[:, 1:].reshape(1, g0, g0, d).permute(0, 3, 1, 2)
        kwargs = {}
        if self.uses_size_interpolation():
            kwargs["size"] = (gh, gw)
        else:
            off = self.cfg["interpolate_offset"]
            kwargs["scale_factor"] = (float(gh + off) / g0, float(gw + off) / g0)
        grid = F.interpolate(grid, mode="bicubic", antialias=self.cfg["interpolate_antialias"], **kwargs)
        assert tuple(grid.shape[-2:]) == (gh, gw), grid.shape
        grid = grid.permute(0, 2, 3, 1).reshape(1, gh * gw, d)
        return torch.cat([cls_pos, grid], dim=1)

    def forward_tokens(self, img: torch.Tensor) -> dict:
        """img [B, 3, H, W] -> {'pos_embed': interpolated [1,1+g*g,D], 'tokens': all output tokens after
        the final norm [B, 1+R+gh*gw, D], 'patch_tokens': [B, gh*gw, D], 'grid': (gh, gw)}"""
        b, _, h, w = img.shape
        gh, gw = h // self.patch, w // self.patch
        x = self.patch_embed(img)
        x = torch.cat([self.cls_token.expand(b, -1, -1), x], dim=1)
        pos = self.interpolated_pos_embed(gh, gw)
        x = x + pos
        if self.num_reg > 0:
            x = torch.cat([x[:, :1], self.register_tokens.expand(b, -1, -1), x[:, 1:]], dim=1)
        for blk in self.blocks:
            x = blk(x)
        x = self.norm(x)
        return {
            "pos_embed": pos,
            "tokens": x,
            "patch_tokens": x[:, 1 + self.num_reg:],
            "grid": (gh, gw),
        }

    def forward(self, img):
        return self.forward_tokens(img)["patch_tokens"]
