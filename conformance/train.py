#!/usr/bin/env python3
"""Train a small UniPose9D model on our synthetic BOP data (paper §3.3 losses and the supplement's
"Training Details").

Losses: the GMFlow transition NLL of the NOCS head (docs/SAMPLER.md: the training pair, the reverse
transition and the mixture NLL) plus the squared error of the box-size head (metres), weight
``lambda_scale = 1``. AdamW, linear warmup then cosine decay, gradient clipping at norm 1. Augmentation:
point jitter, colour jitter + Gaussian noise, dynamic zoom-in (DZI: the square ROI is shifted and
rescaled at random before cropping).

The preprocessing is CONVENTIONS §2 (valid points, N samples, square ROI from the mask bbox, masked crop,
bilinear resize, ImageNet normalization) applied per object; the network is ``unipose9d_ref.model``
run batched with the same modules (so the trained ``state_dict`` has the canonical names of
``docs/WEIGHTS.md``).

    conformance/.venv/bin/python conformance/train.py --data /path/to/synth_train \
        --out weights/run --minutes 60

writes ``<out>.pth`` (state_dict), ``<out>.json`` (config, arguments, loss log) and
``<out>.safetensors`` (weights + ``unipose9d.config`` metadata, loadable by the engine).

Throughput and sittings:

- ``--cache DIR`` decodes the object views once into memory-mapped ``.npy`` files (rebuilt when the
  dataset or the filters change), instead of reading every PNG again at each start.
- ``--bf16`` runs the network under ``torch.autocast("cpu", torch.bfloat16)`` (AMX / AVX512-BF16
  matrix products through oneDNN); the losses and the optimizer stay f32.
- Training is resumable: ``<out>.ckpt`` (model, optimizer, step, the numpy and torch random states,
  the log and the seconds trained so far) is written every ``--ckpt-minutes`` and on SIGTERM/SIGINT;
  ``--resume`` continues it. With ``--steps`` the schedule is a function of the step, so a run split
  into several sittings (``--run-minutes`` caps one sitting) gives the same weights as one run;
  ``--minutes`` is the training-time budget summed over all sittings.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from unipose9d_ref import config as cfgs  # noqa: E402
from unipose9d_ref.model import UniPose9D, ball_query, run_stack, time_embedding  # noqa: E402
from unipose9d_ref.preprocess import IMAGENET_MEAN, IMAGENET_STD  # noqa: E402

EPS = 1e-6
T_SCALE = 1000.0


def trained_small_config() -> dict:
    """The shipped default model: the `small` preset with lighter PointNet neighbourhoods
    (8/16/32 instead of 16/32/64), so a step fits the CPU budget."""
    cfg = cfgs.small()
    cfg["pointnet"]["neighbours"] = [8, 16, 32]
    return cfg


# ----------------------------------------------------------------------------- data
def load_png(path: Path) -> np.ndarray:
    return np.array(Image.open(path))


MIN_POINTS = 64  # valid depth points an object view needs to be used
MIN_VISIB = 0.15  # visible fraction an object view needs to be used


class ObjectBank:
    """Every usable object view of a BOP-layout synthetic dataset, reduced to what training needs:
    valid pixels (u, v, depth, NOCS), the mask bbox, and an RGB patch around it (masked)."""

    def __init__(self, root: Path, min_points: int = MIN_POINTS, min_visib: float = MIN_VISIB,
                 max_images: int | None = None):
        self.items = []
        scenes = sorted(p for p in root.iterdir() if p.is_dir())
        n_img = 0
        for sd in scenes:
            cams = json.loads((sd / "scene_camera.json").read_text())
            gt9 = json.loads((sd / "scene_gt_9d.json").read_text())
            info = json.loads((sd / "scene_gt_info.json").read_text())
            for im_key in sorted(cams, key=int):
                im = int(im_key)
                cam = cams[im_key]
                K = np.array(cam["cam_K"], dtype=np.float64).reshape(3, 3)
                ds = float(cam.get("depth_scale", 1.0))
                rgb = load_png(sd / "rgb" / f"{im:06d}.png")[..., :3]
                depth = load_png(sd / "depth" / f"{im:06d}.png").astype(np.float32) * (ds / 1000.0)
                # 16-bit RGB PNG: PIL would truncate it to 8 bits, so OpenCV (BGR → RGB).
                nocs_raw = cv2.imread(str(sd / "nocs" / f"{im:06d}.png"), cv2.IMREAD_UNCHANGED)[..., ::-1]
                if nocs_raw.dtype != np.uint16:
                    raise ValueError(f"{sd}/nocs/{im:06d}.png: expected a 16-bit RGB PNG, got {nocs_raw.dtype}")
                nocs = nocs_raw.astype(np.float32) / 65535.0 - 0.5
                for k, (obj, inf) in enumerate(zip(gt9[im_key], info[im_key])):
                    if inf.get("visib_fract", 1.0) < min_visib:
                        continue
                    mp = sd / "mask_visib" / f"{im:06d}_{k:06d}.png"
                    mask = load_png(mp) > 0
                    ok = mask & (depth > 0) & (depth <= 10.0) & (nocs_raw.max(axis=2) > 0)
                    vs, us = np.nonzero(ok)
                    if len(us) < min_points:
                        continue
                    mv, mu = np.nonzero(mask)
                    bbox = (int(mu.min()), int(mu.max()), int(mv.min()), int(mv.max()))
                    w, h = bbox[1] - bbox[0] + 1, bbox[3] - bbox[2] + 1
                    cx, cy = (bbox[0] + bbox[1]) / 2, (bbox[2] + bbox[3]) / 2
                    half = int(math.ceil(0.85 * max(w, h))) + 2
                    px0, py0 = int(cx) - half, int(cy) - half
                    pside = 2 * half + 1
                    patch = np.zeros((pside, pside, 3), np.uint8)
                    H, W = mask.shape
                    xa, xb, ya, yb = max(px0, 0), min(px0 + pside, W), max(py0, 0), min(py0 + pside, H)
                    patch[ya - py0:yb - py0, xa - px0:xb - px0] = rgb[ya:yb, xa:xb] * mask[ya:yb, xa:xb, None]
                    self.items.append(dict(
                        uv=np.stack([us, vs], 1).astype(np.int32), z=depth[vs, us].astype(np.float32),
                        nocs=nocs[vs, us].astype(np.float32), K=K, bbox=bbox, patch=patch, px0=px0, py0=py0,
                        size=np.array(obj["size_m"], np.float32), category=obj.get("category", "?")))
                n_img += 1
                if max_images and n_img >= max_images:
                    return


CACHE_FORMAT = 1
CACHE_ARRAYS = ("uv", "z", "nocs", "patch")


def bank_fingerprint(root: Path, min_points: int, min_visib: float, max_images: int | None) -> dict:
    """What a cache was built from: the dataset's scene folders and their annotation files' sizes and
    times, and the filters."""
    scenes = []
    for sd in sorted(p for p in root.iterdir() if p.is_dir()):
        st = [(sd / f).stat() for f in ("scene_camera.json", "scene_gt_9d.json", "scene_gt_info.json")]
        scenes.append([sd.name] + [[x.st_size, int(x.st_mtime)] for x in st])
    return dict(format=CACHE_FORMAT, root=str(root.resolve()), scenes=scenes, min_points=min_points,
                min_visib=min_visib, max_images=max_images)


class CachedBank:
    """The same items as ``ObjectBank``, from a memory-mapped cache: the variable-length arrays are
    concatenated into one ``.npy`` each and every item holds views into them."""

    def __init__(self, cache: Path, fp: dict):
        meta = json.loads((cache / "index.json").read_text())
        if meta.get("fingerprint") != fp:
            raise ValueError("stale cache")
        arr = {k: np.load(cache / f"{k}.npy", mmap_mode="r") for k in CACHE_ARRAYS}
        self.items = []
        for it in meta["items"]:
            a, b = it["points"]
            pa, pside = it["patch_offset"], it["patch_side"]
            self.items.append(dict(
                uv=arr["uv"][a:b], z=arr["z"][a:b], nocs=arr["nocs"][a:b], K=np.array(it["K"], np.float64),
                bbox=tuple(it["bbox"]), patch=arr["patch"][pa:pa + pside * pside * 3].reshape(pside, pside, 3),
                px0=it["px0"], py0=it["py0"], size=np.array(it["size"], np.float32), category=it["category"]))

    @staticmethod
    def write(cache: Path, bank: "ObjectBank", fp: dict):
        cache.mkdir(parents=True, exist_ok=True)
        index, n, pn = [], 0, 0
        for it in bank.items:
            m, pside = len(it["z"]), it["patch"].shape[0]
            index.append(dict(points=[n, n + m], patch_offset=pn, patch_side=pside, K=it["K"].tolist(),
                              bbox=list(it["bbox"]), px0=it["px0"], py0=it["py0"], size=it["size"].tolist(),
                              category=it["category"]))
            n, pn = n + m, pn + pside * pside * 3
        cat = dict(uv=np.concatenate([it["uv"] for it in bank.items]),
                   z=np.concatenate([it["z"] for it in bank.items]),
                   nocs=np.concatenate([it["nocs"] for it in bank.items]),
                   patch=np.concatenate([it["patch"].reshape(-1) for it in bank.items]))
        for k in CACHE_ARRAYS:
            tmp = cache / f"{k}.tmp.npy"
            np.save(tmp, cat[k])
            os.replace(tmp, cache / f"{k}.npy")
        tmp = cache / "index.json.tmp"
        tmp.write_text(json.dumps(dict(fingerprint=fp, items=index)))
        os.replace(tmp, cache / "index.json")


def load_bank(root: Path, cache: Path | None, max_images: int | None):
    """The object views of ``root``, through the cache when one is given (built on first use)."""
    if cache is None:
        return ObjectBank(root, max_images=max_images), "decoded"
    fp = bank_fingerprint(root, MIN_POINTS, MIN_VISIB, max_images)
    try:
        return CachedBank(cache, fp), "cache"
    except (OSError, ValueError, KeyError):
        bank = ObjectBank(root, max_images=max_images)
        CachedBank.write(cache, bank, fp)
        return CachedBank(cache, fp), "decoded, cache written"


def make_sample(item: dict, rng: np.random.Generator, cfg: dict, n_points: int, n_pairs: int, augment: bool):
    S = cfg["image_size"]
    m = len(item["z"])
    idx = rng.choice(m, n_points, replace=m < n_points)
    uv = item["uv"][idx].astype(np.float64)
    z = item["z"][idx].astype(np.float64)
    K = item["K"]
    pts = np.stack([(uv[:, 0] - K[0, 2]) * z / K[0, 0], (uv[:, 1] - K[1, 2]) * z / K[1, 1], z], 1)
    if augment:
        pts = pts + rng.normal(0.0, 0.002, pts.shape)  # point jitter (2 mm)
    nocs = item["nocs"][idx]
    # CONVENTIONS §2.3 square ROI from the mask bbox, with dynamic zoom-in when augmenting.
    xmin, xmax, ymin, ymax = item["bbox"]
    w, h = xmax - xmin + 1, ymax - ymin + 1
    side = max(w, h)
    x0 = xmin - (side - w) // 2
    y0 = ymin - (side - h) // 2
    if augment and rng.random() < 0.8:
        s2 = max(8, int(round(side * rng.uniform(0.9, 1.25))))
        cxx = x0 + side / 2 + rng.uniform(-0.1, 0.1) * side
        cyy = y0 + side / 2 + rng.uniform(-0.1, 0.1) * side
        side, x0, y0 = s2, int(round(cxx - s2 / 2)), int(round(cyy - s2 / 2))
    patch = item["patch"]
    ps = patch.shape[0]
    out = np.zeros((side, side, 3), np.uint8)
    ax0, ay0 = x0 - item["px0"], y0 - item["py0"]
    xa, xb, ya, yb = max(ax0, 0), min(ax0 + side, ps), max(ay0, 0), min(ay0 + side, ps)
    if xa < xb and ya < yb:
        out[ya - ay0:yb - ay0, xa - ax0:xb - ax0] = patch[ya:yb, xa:xb]
    img = torch.from_numpy(out.astype(np.float32)).permute(2, 0, 1)[None]
    img = F.interpolate(img, size=(S, S), mode="bilinear", align_corners=False, antialias=False)[0] / 255.0
    if augment:
        fg = (img.sum(0, keepdim=True) > 0).float()
        b = rng.uniform(0.75, 1.25)
        c = rng.uniform(0.75, 1.25)
        sat = rng.uniform(0.7, 1.3)
        gains = torch.tensor(rng.uniform(0.92, 1.08, 3), dtype=torch.float32)[:, None, None]
        gray = img.mean(0, keepdim=True)
        img = gray + (img - gray) * sat
        img = (img - img.mean()) * c + img.mean()
        img = img * b * gains
        img = img + torch.randn(img.shape, generator=None) * float(rng.uniform(0.0, 0.03))
        img = img.clamp(0, 1) * fg
    mean = torch.tensor(IMAGENET_MEAN).reshape(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).reshape(3, 1, 1)
    img = (img - mean) / std
    g = S // cfg["vit"]["patch_size"]
    gx = (uv[:, 0] + 0.5 - x0) * g / side - 0.5
    gy = (uv[:, 1] + 0.5 - y0) * g / side - 0.5
    i1 = rng.integers(0, n_points, n_pairs)
    i2 = (i1 + rng.integers(1, n_points, n_pairs)) % n_points
    return dict(crop=img, points=torch.from_numpy(pts.astype(np.float32)),
                gxy=torch.from_numpy(np.stack([gx, gy], 1).astype(np.float32)),
                pairs=torch.from_numpy(np.stack([i1, i2], 1).astype(np.int64)),
                x0=torch.from_numpy(np.concatenate([nocs[i1], nocs[i2]], 1)),
                size=torch.from_numpy(item["size"]))


def collate(samples):
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


# ----------------------------------------------------------------------------- batched network
@torch.no_grad()
def pairwise_d2(points: torch.Tensor) -> torch.Tensor:
    """[B, N, 3] -> [B, i, j] squared distances ``Σ_c (p_j − p_i)_c²`` in f32, the engine's formula
    (summed over x, y, z in that order), one [B, N, N] channel at a time."""
    p = points.float()
    out = None
    for c in range(3):
        x = p[..., c]
        d = x[:, None, :] - x[:, :, None]
        out = d * d if out is None else out.add_(d * d)
    return out


@torch.no_grad()
def ball_query_batched(points: torch.Tensor, radius: float, k: int, d2: torch.Tensor | None = None) -> torch.Tensor:
    """CONVENTIONS §4 ball query for a batch [B, N, 3] -> [B, N, k]: the same indices as
    ``unipose9d_ref.model.ball_query`` (first k in index order with d2 < r², missing slots repeat the
    first one found): the k smallest indices among those within the radius, by ``topk`` over the
    index where within and N elsewhere. ``d2`` (``pairwise_d2``) can be shared between radii."""
    p = points.float()
    if d2 is None:
        d2 = pairwise_d2(p)
    n = p.shape[1]
    r32 = torch.tensor(np.float32(radius), dtype=torch.float32)
    key = torch.where(d2 < r32 * r32, torch.arange(n, dtype=torch.int32),
                      torch.tensor(n, dtype=torch.int32))
    idx = torch.topk(key, min(k, n), dim=-1, largest=False, sorted=True).values.to(torch.int64)
    if idx.shape[-1] < k:
        idx = torch.cat([idx, idx.new_full(idx.shape[:-1] + (k - idx.shape[-1],), n)], -1)
    first = idx[..., :1]  # a point is always within its own radius
    return torch.where(idx >= n, first, idx)


def forward_features(model: UniPose9D, b: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """-> pair features [B, T, pair_dim], box sizes [B, T, 3]."""
    tok = model.visual.backbone.forward_tokens(b["crop"])
    gh, gw = tok["grid"]
    pt = tok["patch_tokens"]
    B, _, D = pt.shape
    grid = pt.transpose(1, 2).reshape(B, D, gh, gw)
    refined = model.visual.refine_conv(grid)
    gxy = b["gxy"]
    xn = (2.0 * gxy[..., 0] + 1.0) / gw - 1.0
    yn = (2.0 * gxy[..., 1] + 1.0) / gh - 1.0
    g = torch.stack([xn, yn], -1)[:, None]  # [B, 1, N, 2]
    sampled = F.grid_sample(refined, g, mode="bilinear", padding_mode="zeros", align_corners=False)[:, :, 0]
    fv = model.visual.proj(sampled.transpose(1, 2))  # [B, N, d]
    pts = b["points"]
    pn = model.pointnet
    feats = []
    d2 = pairwise_d2(pts)
    for k, (r, kn) in enumerate(zip(pn.radii_m, pn.neighbours)):
        idx = ball_query_batched(pts, r, kn, d2)  # [B, N, K]
        nb = pts[torch.arange(B)[:, None, None], idx]  # [B, N, K, 3]
        local = (nb - pts[:, :, None, :]) / np.float32(r)
        feats.append(run_stack(pn.radii[k], local).max(dim=2).values)
    fg = pn.proj(run_stack(pn.fuse, torch.cat(feats, -1)))
    pf = torch.cat([fv, fg], -1)  # [B, N, 2d]
    c = pts.mean(1, keepdim=True)
    r = (pts - c).norm(dim=-1).max(dim=1).values  # [B]
    i1, i2 = b["pairs"][..., 0], b["pairs"][..., 1]
    bi = torch.arange(B)[:, None]
    dp = (pts[bi, i1] - pts[bi, i2]) / r[:, None, None]
    x = torch.cat([dp, pf[bi, i1], pf[bi, i2]], -1)
    pair = run_stack(model.pair_encoder, x)
    size = run_stack(model.box_head, pair)
    return pair, size


def transition_nll(model: UniPose9D, pair: torch.Tensor, x0: torch.Tensor, trans_ratio: float,
                   bf16: bool = False) -> torch.Tensor:
    """GMFlow transition loss (docs/SAMPLER.md: the training pair, the reverse transition, the
    mixture NLL), vectorized over all pairs. pair [M, P], x0 [M, C] -> mean NLL. With ``bf16`` only
    the head's matrix products run in bf16; its outputs are cast back to f32."""
    cfg = model.cfg
    M, C = x0.shape
    Kc = cfg["gm_components"]
    t_eps = 1e-4
    tl = 1.0 - torch.rand(M, dtype=torch.float64)
    t_high = (tl * T_SCALE).clamp(t_eps, T_SCALE)
    t_low = torch.minimum(t_high * (1 - trans_ratio), t_high - t_eps).clamp_min(0.0)
    s_low, s_high = t_low / T_SCALE, t_high / T_SCALE
    a_low, a_high = 1 - s_low, 1 - s_high
    x0d = x0.double()
    x_low = a_low[:, None] * x0d + s_low[:, None] * torch.randn(M, C, dtype=torch.float64)
    scale = a_high / a_low.clamp_min(EPS)
    std = (s_high ** 2 - (scale * s_low) ** 2).clamp_min(0.0).sqrt()
    x_high = scale[:, None] * x_low + std[:, None] * torch.randn(M, C, dtype=torch.float64)
    temb = time_embedding(t_high.float(), cfg["time_dim"])
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        raw, logstd_u = model.nocs_head(pair, temb, x_high.float())
    raw, logstd_u = raw.float(), logstd_u.float()
    means_u = raw[:, :Kc * C].reshape(M, Kc, C)
    logw = torch.log_softmax(raw[:, Kc * C:], dim=-1)
    # reverse_transition_u
    sigma, sigma_to = s_high.float(), s_low.float()
    alpha, alpha_to = 1 - sigma, 1 - sigma_to
    r_s = sigma_to / sigma.clamp_min(EPS)
    r_a = alpha / alpha_to.clamp_min(EPS)
    beta = 1 - (r_s * r_a) ** 2
    c1 = r_s * r_s * r_a
    c2 = beta * alpha_to
    c3 = beta * sigma_to * sigma_to
    xh = x_high.float()
    mx0 = xh[:, None, :] - sigma[:, None, None] * means_u
    means = c1[:, None, None] * xh[:, None, :] + c2[:, None, None] * mx0
    ls = logstd_u[:, 0]
    logstd = 0.5 * torch.logaddexp(2 * (ls + torch.log((sigma * c2).clamp_min(EPS))), torch.log(c3.clamp_min(EPS)))
    # gm_nll (no 2π constant, inverse std clamped at 1/1e-4)
    inv_std = torch.exp(-logstd).clamp_max(1e4)
    xl = x_low.float()
    ll = logw + (-0.5 * ((means - xl[:, None, :]) * inv_std[:, None, None]) ** 2 - logstd[:, None, None]).sum(-1)
    return -torch.logsumexp(ll, dim=-1).mean()


def export_safetensors(model: UniPose9D, cfg: dict, path: Path, provenance: dict):
    from safetensors.torch import save_file
    sd = {k: v.detach().contiguous().float() for k, v in model.state_dict().items()}
    meta = {"unipose9d.config": json.dumps(cfg), "unipose9d.format": "1",
            "unipose9d.source": "conformance/train.py", "unipose9d.training": json.dumps(provenance)}
    save_file(sd, str(path), metadata=meta)


def load_weights(path: Path) -> dict:
    """A state_dict from a ``.pth`` or an engine ``.safetensors`` (the canonical names either way)."""
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file
        return load_file(str(path))
    return torch.load(str(path), map_location="cpu")


def save_checkpoint(path: Path, model, opt, state: dict):
    """Atomically: model, optimizer, step, random states, log, seconds so far."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(dict(model=model.state_dict(), opt=opt.state_dict(), **state), str(tmp))
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="BOP-layout synthetic dataset (unipose9d synth)")
    ap.add_argument("--out", type=Path, required=True, help="output prefix (writes .pth, .json, .safetensors, .ckpt)")
    ap.add_argument("--minutes", type=float, default=60.0, help="training-time budget, summed over all sittings")
    ap.add_argument("--run-minutes", type=float, default=0.0, help="stop this sitting after this long (0: no cap)")
    ap.add_argument("--run-steps", type=int, default=0, help="stop this sitting after this many steps (0: no cap)")
    ap.add_argument("--steps", type=int, default=0,
                    help="total steps; the schedule then follows the step (exact over resumes). 0: budget only")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--pairs", type=int, default=256, help="pairs per object per step")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--weight-decay", type=float, default=0.05)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--trans-ratio", type=float, default=0.5)
    ap.add_argument("--lambda-scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-images", type=int, default=0)
    ap.add_argument("--init", type=Path, default=None,
                    help="start from these weights (.pth state_dict or engine .safetensors)")
    ap.add_argument("--cache", type=Path, default=None, help="memory-mapped object-view cache folder")
    ap.add_argument("--bf16", action="store_true", help="bf16 autocast for the network (AMX on this CPU)")
    ap.add_argument("--resume", action="store_true", help="continue <out>.ckpt")
    ap.add_argument("--ckpt-minutes", type=float, default=5.0, help="checkpoint every this many minutes")
    ap.add_argument("--log-every", type=int, default=20)
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    cfg = trained_small_config()
    ckpt_path = Path(str(args.out) + ".ckpt")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    bank, how = load_bank(args.data, args.cache, args.max_images or None)
    load_s = time.time() - t0
    print(f"loaded {len(bank.items)} object views in {load_s:.1f} s ({how})", flush=True)
    torch.manual_seed(args.seed)  # before the model: its initialization draws from it
    rng = np.random.default_rng(args.seed)
    model = UniPose9D(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    step, trained_s, log, runs = 0, 0.0, [], []
    ema = None
    if args.resume:
        ck = torch.load(str(ckpt_path), map_location="cpu", weights_only=False)
        same = {k: ck["args"][k] for k in ("steps", "batch", "points", "pairs", "lr", "warmup", "minutes", "bf16")}
        now = {k: getattr(args, k) for k in same}
        if same != now:
            sys.exit(f"{ckpt_path}: --resume with other schedule arguments: {same} (checkpoint) vs {now}")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        rng.bit_generator.state = ck["numpy_rng"]
        torch.set_rng_state(ck["torch_rng"])
        step, trained_s, log, runs, ema = ck["step"], ck["trained_s"], ck["log"], ck["runs"], ck["ema"]
        print(f"resumed {ckpt_path} at step {step}, {trained_s:.0f} s trained in {len(runs)} sittings", flush=True)
    elif args.init is not None:
        model.load_state_dict(load_weights(args.init))
        print(f"initialized from {args.init}", flush=True)

    def lr_at(step, trained):
        if step < args.warmup:
            return args.lr * (step + 1) / args.warmup
        if args.steps:
            p = (step - args.warmup) / max(1, args.steps - args.warmup)
        else:  # training-time budget: the cosine follows the fraction of it spent (over all sittings)
            p = trained / (args.minutes * 60)
        p = min(1.0, max(0.0, p))
        return args.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * p)))

    stop = {"signal": None}

    def on_signal(sig, _frame):
        stop["signal"] = signal.Signals(sig).name

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    run = dict(host=socket.gethostname(), start_step=step, start_trained_s=round(trained_s, 1),
               started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), load_s=round(load_s, 1),
               bf16=args.bf16, threads=args.threads, torch=torch.__version__)
    sit_start = time.time()
    last_ckpt = time.time()

    def state(final: bool = False):
        return dict(step=step, trained_s=trained_s, log=log, runs=runs if final else runs + [dict(run, end_step=step)],
                    ema=ema, numpy_rng=rng.bit_generator.state, torch_rng=torch.get_rng_state(),
                    args={k: getattr(args, k) if not isinstance(getattr(args, k), Path) else str(getattr(args, k))
                          for k in vars(args)})

    reason = "done"
    while True:
        if args.steps and step >= args.steps:
            reason = "steps"
            break
        if trained_s >= args.minutes * 60:
            reason = "budget"
            break
        if (args.run_minutes and time.time() - sit_start >= args.run_minutes * 60) or (
                args.run_steps and step - run["start_step"] >= args.run_steps):
            reason = "sitting"
            break
        if stop["signal"]:
            reason = stop["signal"]
            break
        t_step = time.time()
        lr = lr_at(step, trained_s)
        for g in opt.param_groups:
            g["lr"] = lr
        items = [bank.items[i] for i in rng.integers(0, len(bank.items), args.batch)]
        b = collate([make_sample(it, rng, cfg, args.points, args.pairs, True) for it in items])
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16):
            pair, size = forward_features(model, b)
        pair, size = pair.float(), size.float()
        B, T, P = pair.shape
        l_nocs = transition_nll(model, pair.reshape(B * T, P), b["x0"].reshape(B * T, -1), args.trans_ratio,
                                args.bf16)
        l_size = ((size - b["size"][:, None, :]) ** 2).sum(-1).mean()
        loss = l_nocs + args.lambda_scale * l_size
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        ema = loss.item() if ema is None else 0.98 * ema + 0.02 * loss.item()
        if step % args.log_every == 0:
            size_cm = math.sqrt(l_size.item() / 3) * 100
            rec = dict(step=step, t=round(trained_s, 1), loss=round(loss.item(), 4), ema=round(ema, 4),
                       nocs=round(l_nocs.item(), 4), size_rmse_cm=round(size_cm, 3), grad_norm=round(float(gn), 3),
                       lr=lr, sitting=len(runs))
            log.append(rec)
            print(json.dumps(rec), flush=True)
        step += 1
        trained_s += time.time() - t_step
        if time.time() - last_ckpt >= args.ckpt_minutes * 60:
            save_checkpoint(ckpt_path, model, opt, state())
            last_ckpt = time.time()

    runs.append(dict(run, end_step=step, seconds=round(time.time() - sit_start, 1), stopped=reason))
    save_checkpoint(ckpt_path, model, opt, state(final=True))
    torch.save(model.state_dict(), str(args.out) + ".pth")
    prov = dict(steps=step, seconds=round(trained_s, 1), objects=len(bank.items), runs=runs,
                args={k: str(v) for k, v in vars(args).items()}, torch=torch.__version__)
    export_safetensors(model, cfg, Path(str(args.out) + ".safetensors"), prov)
    Path(str(args.out) + ".json").write_text(json.dumps(dict(config=cfg, provenance=prov, log=log), indent=1))
    print(f"stopped ({reason}) at step {step}, {trained_s:.0f} s trained over {len(runs)} sittings "
          f"-> {args.out}.{{pth,safetensors,json,ckpt}}", flush=True)


if __name__ == "__main__":
    main()
