"""Synthetic RGB-D frame for the golden cases: one ellipsoid object 0.5-1 m in front of a pinhole camera,
ray-cast exactly (depth map, mask), with a smooth texture. Deterministic from a numpy seed."""
from __future__ import annotations

import numpy as np


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def make_frame(seed: int, width: int = 640, height: int = 480, fx: float = 600.0, fy: float = 600.0,
               cx: float = 319.5, cy: float = 239.5, depth_range=(0.5, 1.0), semi_axes_range=(0.04, 0.12),
               centre_px=None, depth_noise_m: float = 0.001):
    """-> dict(image u8 [H,W,3], mask u8 [H,W], depth f32 [H,W] metres (0 = no reading), intrinsics,
    object pose and semi-axes)."""
    rng = np.random.default_rng(seed)
    z_c = rng.uniform(*depth_range)
    if centre_px is None:
        centre_px = (rng.uniform(0.3, 0.7) * width, rng.uniform(0.3, 0.7) * height)
    c = np.array([(centre_px[0] - cx) * z_c / fx, (centre_px[1] - cy) * z_c / fy, z_c])
    axes = rng.uniform(*semi_axes_range, size=3)
    rot = random_rotation(rng)
    a_mat = rot @ np.diag(1.0 / axes ** 2) @ rot.T  # (p-c)^T A (p-c) = 1
    us, vs = np.meshgrid(np.arange(width), np.arange(height))
    d = np.stack([(us - cx) / fx, (vs - cy) / fy, np.ones_like(us, dtype=np.float64)], axis=-1)
    # ray p = z d: (z d - c)^T A (z d - c) = 1 -> a z^2 + b z + cc = 0
    ad = d @ a_mat
    qa = np.einsum("hwi,hwi->hw", ad, d)
    qb = -2.0 * (ad @ c)
    qc = c @ a_mat @ c - 1.0
    disc = qb * qb - 4 * qa * qc
    hit = disc > 0
    z = np.where(hit, (-qb - np.sqrt(np.maximum(disc, 0))) / (2 * qa), 0.0)
    hit &= z > 0
    z = np.where(hit, z + rng.normal(scale=depth_noise_m, size=z.shape), 0.0)
    mask = hit.astype(np.uint8)
    # texture: smooth colour field on the object, grey-ish gradient background
    p = z[..., None] * d
    local = (p - c) @ rot
    col_obj = 127.5 + 110 * np.sin(local @ rng.normal(scale=40.0, size=(3, 3)) + rng.uniform(0, 6.3, size=3))
    bg = 60 + 40 * np.stack([us / width, vs / height, 0.5 + 0 * us], axis=-1) + rng.normal(scale=8, size=(height, width, 3))
    img = np.where(hit[..., None], col_obj, bg)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    # a few invalid depth readings inside the mask (sensor holes)
    holes = hit & (rng.random(hit.shape) < 0.03)
    z = np.where(holes, 0.0, z)
    return dict(image=img, mask=mask, depth=z.astype(np.float32), fx=fx, fy=fy, cx=cx, cy=cy,
                width=width, height=height, centre=c, rotation=rot, semi_axes=axes)
