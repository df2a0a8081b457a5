"""UniPose9D network, PyTorch CPU float32 reference (paper §3.2-3.3, supplement "Network Implementation
Details"; CONVENTIONS §3-§6). Module names are the canonical weight names of docs/WEIGHTS.md.

`run_network(model, inputs, params)` returns every intermediate stage, named as in conformance/README.md.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .config import gm_output_dim
from .dinov2 import DinoVisionTransformer


class ResLayer(nn.Module):
    """CONVENTIONS §5: out = fc2(relu(fc1(x))) + (fc0(x) if d_in != d_out else x)."""

    def __init__(self, d_in: int, d_out: int):
        super().__init__()
        if d_in != d_out:
            self.fc0 = nn.Linear(d_in, d_out)
        else:
            self.fc0 = None
        self.fc1 = nn.Linear(d_in, d_out)
        self.fc2 = nn.Linear(d_out, d_out)

    def forward(self, x):
        skip = self.fc0(x) if self.fc0 is not None else x
        return self.fc2(F.relu(self.fc1(x))) + skip


def res_stack(d_in: int, dims) -> nn.ModuleList:
    layers = []
    for d in dims:
        layers.append(ResLayer(d_in, d))
        d_in = d
    return nn.ModuleList(layers)


def run_stack(layers, x):
    for l in layers:
        x = l(x)
    return x


class VisualBranch(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        d_vit = cfg["vit"]["embed_dim"]
        self.backbone = DinoVisionTransformer(cfg["vit"])
        self.refine_conv = nn.Conv2d(d_vit, d_vit, kernel_size=3, padding=1, bias=True)
        self.proj = nn.Linear(d_vit, cfg["embed_dim"])


class PointNet(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        pn = cfg["pointnet"]
        self.radii_m = list(pn["radii"])
        self.neighbours = list(pn["neighbours"])
        self.radii = nn.ModuleList([res_stack(3, pn["radius_dims"]) for _ in self.radii_m])
        self.fuse = res_stack(len(self.radii_m) * pn["radius_dims"][-1], pn["fuse_dims"])
        self.proj = nn.Linear(pn["fuse_dims"][-1], cfg["embed_dim"])


class NocsHead(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        d_in = cfg["pair_dim"] + cfg["time_dim"] + cfg["nocs_channels"]
        dims = list(cfg["nocs_dims"]) + [gm_output_dim(cfg)]
        self.mlp = res_stack(d_in, dims)
        self.logstd = nn.Linear(cfg["nocs_dims"][-1], 1)

    def forward(self, pair_feat, temb, x_t):
        h = torch.cat([pair_feat, temb, x_t], dim=-1)
        h = self.mlp[0](h)
        h = self.mlp[1](h)
        logstd = self.logstd(h)
        raw = self.mlp[2](h)
        return raw, logstd


class UniPose9D(nn.Module):
    def __init__(self, cfg: dict):
        super().__init__()
        assert len(cfg["nocs_dims"]) == 2
        self.cfg = cfg
        d = cfg["embed_dim"]
        self.visual = VisualBranch(cfg)
        self.pointnet = PointNet(cfg)
        self.pair_encoder = res_stack(3 + 4 * d, [cfg["pair_dim"]] * cfg["pair_layers"])
        self.box_head = res_stack(cfg["pair_dim"], cfg["box_dims"])
        self.nocs_head = NocsHead(cfg)


# ----------------------------------------------------------------------------- stage functions
def grid_location(uv: torch.Tensor, x0: float, y0: float, side_w: float, side_h: float, gh: int, gw: int):
    """CONVENTIONS §3: gx = (u + 0.5 - x0) * gw / side_w - 0.5 (grid units); computed in f64, rounded to f32."""
    uv64 = uv.double()
    gx = (uv64[:, 0] + 0.5 - x0) * gw / side_w - 0.5
    gy = (uv64[:, 1] + 0.5 - y0) * gh / side_h - 0.5
    return torch.stack([gx, gy], dim=1).float()


def bilinear_sample(grid: torch.Tensor, gxy: torch.Tensor) -> torch.Tensor:
    """grid [D, gh, gw], gxy [N, 2] in grid units -> [N, D];
    grid_sample(align_corners=False, padding_mode='zeros')."""
    _, gh, gw = grid.shape
    xn = (2.0 * gxy[:, 0] + 1.0) / gw - 1.0
    yn = (2.0 * gxy[:, 1] + 1.0) / gh - 1.0
    g = torch.stack([xn, yn], dim=1).reshape(1, 1, -1, 2)
    out = F.grid_sample(grid[None], g, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out[0, :, 0, :].transpose(0, 1).contiguous()


def ball_query(points: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """CONVENTIONS §4 (PointNet++ ball query): for each i the first k indices j (index order) with
    |p_j - p_i|^2 < r^2, in f32 with d2 = dx*dx + dy*dy + dz*dz (left to right) and r2 = r_f32 * r_f32;
    missing slots repeat the first neighbour found. -> [N, k] int64."""
    p = points.float()
    diff = p[None, :, :] - p[:, None, :]  # [i, j, 3] = p_j - p_i
    d2 = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]
    r32 = torch.tensor(np.float32(radius), dtype=torch.float32)
    within = d2 < r32 * r32
    n = p.shape[0]
    order = torch.sort((~within).to(torch.int8), dim=1, stable=True).indices  # within first, index order
    kk = min(k, n)
    idx = order[:, :kk]
    count = within.sum(dim=1, keepdim=True)
    slot = torch.arange(kk)[None, :]
    idx = torch.where(slot < count, idx, idx[:, :1])
    if kk < k:
        idx = torch.cat([idx, idx[:, :1].expand(-1, k - kk)], dim=1)
    return idx.to(torch.int64)


def roi_scale(points: torch.Tensor) -> torch.Tensor:
    """CONVENTIONS §2.4: r = max_i |p_i - c|, c = centroid; [1] f32."""
    c = points.mean(dim=0, keepdim=True)
    return (points - c).norm(dim=1).max().reshape(1)


def time_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """CONVENTIONS §6: phi(t) = [cos(t f_i), sin(t f_i)], f_i = exp(-ln(10000) i / (dim/2 - 1)); computed in f64,
    rounded to f32 (t up to 1000 makes the f32 argument's rounding visible, ~6e-5)."""
    half = dim // 2
    i = torch.arange(half, dtype=torch.float64)
    f = torch.exp(-math.log(10000.0) * i / (half - 1))
    a = t.double()[:, None] * f[None, :]
    return torch.cat([torch.cos(a), torch.sin(a)], dim=1).float()


@torch.no_grad()
def run_visual(model: UniPose9D, crop: torch.Tensor, uv: torch.Tensor, params: dict) -> dict:
    out = {}
    bb = model.visual.backbone.forward_tokens(crop)
    gh, gw = bb["grid"]
    d = bb["patch_tokens"].shape[-1]
    out["dino.pos_embed"] = bb["pos_embed"][0]
    out["dino.patch_tokens"] = bb["patch_tokens"][0]
    grid = bb["patch_tokens"][0].transpose(0, 1).reshape(d, gh, gw)
    refined = model.visual.refine_conv(grid[None])[0]
    out["dino.refined"] = refined
    side_w = params.get("side_w", params.get("side"))
    side_h = params.get("side_h", params.get("side"))
    gxy = grid_location(uv, params["x0"], params["y0"], side_w, side_h, gh, gw)
    out["visual.grid_xy"] = gxy
    sampled = bilinear_sample(refined, gxy)
    out["visual.sampled"] = sampled
    out["visual.proj"] = model.visual.proj(sampled)
    return out


@torch.no_grad()
def run_pointnet(model: UniPose9D, points: torch.Tensor) -> dict:
    out = {}
    pn = model.pointnet
    feats = []
    for k, (r, kn) in enumerate(zip(pn.radii_m, pn.neighbours)):
        idx = ball_query(points, r, kn)
        out[f"pointnet.ball{k}"] = idx
        r32 = torch.tensor(np.float32(r), dtype=torch.float32)
        local = (points[idx] - points[:, None, :]) / r32  # [N, K, 3]
        h = run_stack(pn.radii[k], local)
        f = h.max(dim=1).values
        out[f"pointnet.radius{k}"] = f
        feats.append(f)
    fused = run_stack(pn.fuse, torch.cat(feats, dim=1))
    out["pointnet.fuse"] = fused
    out["pointnet.proj"] = pn.proj(fused)
    return out


@torch.no_grad()
def run_pairs(model: UniPose9D, points, point_feat, r, pairs) -> torch.Tensor:
    i1, i2 = pairs[:, 0], pairs[:, 1]
    dp = (points[i1] - points[i2]) / r
    x = torch.cat([dp, point_feat[i1], point_feat[i2]], dim=1)
    return run_stack(model.pair_encoder, x)


@torch.no_grad()
def run_nocs_head(model: UniPose9D, pair_feat, x_t, t) -> dict:
    temb = time_embedding(t, model.cfg["time_dim"])
    raw, logstd = model.nocs_head(pair_feat, temb, x_t)
    return {"nocs.time_emb": temb, "nocs.raw": raw, "nocs.logstd": logstd}


@torch.no_grad()
def run_network(model: UniPose9D, inputs: dict, params: dict) -> dict:
    """inputs: input.crop [1,3,H,W], input.points [N,3], input.uv [N,2], input.pairs [T,2] i64,
    input.x_t [T,6], input.t [T]; params: x0, y0, side (or side_w, side_h). -> all stages."""
    out = {}
    out.update(run_visual(model, inputs["input.crop"], inputs["input.uv"], params))
    pts = inputs["input.points"]
    out.update(run_pointnet(model, pts))
    out["point_feat"] = torch.cat([out["visual.proj"], out["pointnet.proj"]], dim=1)
    r = roi_scale(pts)
    out["roi_scale"] = r
    pf = run_pairs(model, pts, out["point_feat"], r, inputs["input.pairs"])
    out["pair.feat"] = pf
    out["box.size"] = run_stack(model.box_head, pf)
    out.update(run_nocs_head(model, pf, inputs["input.x_t"], inputs["input.t"]))
    return out
