"""Preprocessing (CONVENTIONS §2): valid points, sampling (replayed draws), ROI crop, resize, normalization."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def valid_pixels(depth_m: np.ndarray, mask: np.ndarray, max_depth: float = 10.0) -> np.ndarray:
    """CONVENTIONS §2.1: mask pixels with depth in (0, max_depth]. Returns [M, 2] (u, v) int64 in row-major
    order (v outer, u inner), the order the sampling draws index into."""
    ok = mask.astype(bool) & (depth_m > 0) & (depth_m <= max_depth)
    vs, us = np.nonzero(ok)  # row-major
    return np.stack([us, vs], axis=1).astype(np.int64)


def back_project(uv: np.ndarray, depth_m: np.ndarray, fx, fy, cx, cy) -> np.ndarray:
    """CONVENTIONS §1: X = (u - cx) z / fx, Y = (v - cy) z / fy, Z = z; in f64, returned as f32."""
    u = uv[:, 0].astype(np.float64)
    v = uv[:, 1].astype(np.float64)
    z = depth_m[uv[:, 1], uv[:, 0]].astype(np.float64)
    return np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1).astype(np.float32)


def square_roi(mask: np.ndarray):
    """CONVENTIONS §2.3: bbox [xmin, xmax] x [ymin, ymax] (inclusive) -> (x0, y0, side, bbox)."""
    vs, us = np.nonzero(mask.astype(bool))
    xmin, xmax, ymin, ymax = int(us.min()), int(us.max()), int(vs.min()), int(vs.max())
    w, h = xmax - xmin + 1, ymax - ymin + 1
    side = max(w, h)
    x0 = xmin - (side - w) // 2
    y0 = ymin - (side - h) // 2
    return x0, y0, side, (xmin, xmax, ymin, ymax)


def cut_roi(image: np.ndarray, mask: np.ndarray, x0: int, y0: int, side_w: int, side_h: int) -> np.ndarray:
    """Pixels [x0, x0+side_w) x [y0, y0+side_h) as f32 [3, side_h, side_w] in 0..255; outside the image
    and outside the mask: 0."""
    h, w = mask.shape
    out = np.zeros((side_h, side_w, 3), dtype=np.float32)
    xa, xb = max(x0, 0), min(x0 + side_w, w)
    ya, yb = max(y0, 0), min(y0 + side_h, h)
    if xa < xb and ya < yb:
        patch = image[ya:yb, xa:xb].astype(np.float32) * mask[ya:yb, xa:xb, None].astype(bool)
        out[ya - y0:yb - y0, xa - x0:xb - x0] = patch
    return out.transpose(2, 0, 1).copy()


def resize_normalize(square: np.ndarray, out_h: int, out_w: int) -> torch.Tensor:
    """bilinear resize exactly as F.interpolate(align_corners=False, antialias=False), then x/255,
    then (x - mean)/std per channel (all f32). -> [1, 3, out_h, out_w]."""
    x = torch.from_numpy(square)[None]
    x = F.interpolate(x, size=(out_h, out_w), mode="bilinear", align_corners=False, antialias=False)
    x = x / 255.0
    mean = torch.tensor(IMAGENET_MEAN, dtype=torch.float32).reshape(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=torch.float32).reshape(1, 3, 1, 1)
    return (x - mean) / std


def crop_image(image: np.ndarray, mask: np.ndarray, size: int = 224):
    """CONVENTIONS §2.3 end to end: -> (crop [1,3,size,size], x0, y0, side, bbox, square [3,side,side])."""
    x0, y0, side, bbox = square_roi(mask)
    sq = cut_roi(image, mask, x0, y0, side, side)
    return resize_normalize(sq, size, size), x0, y0, side, bbox, sq
