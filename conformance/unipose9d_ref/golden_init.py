"""Golden weights: the counter-based SplitMix64 generator of docs/WEIGHTS.md, vectorized with numpy uint64.

The Rust engine implements the same rule, so a golden case only carries `base_seed`, never the weights.
"""
from __future__ import annotations

import numpy as np
import torch

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
FNV_OFFSET = 0xCBF29CE484222325
FNV_PRIME = 0x100000001B3
MASK64 = (1 << 64) - 1
TOKEN_NAMES = ("cls_token", "register_tokens", "pos_embed", "mask_token")


def fnv1a64(name: str) -> int:
    h = FNV_OFFSET
    for b in name.encode("utf-8"):
        h ^= b
        h = (h * FNV_PRIME) & MASK64
    return h


def splitmix64(z: np.ndarray) -> np.ndarray:
    """splitmix64 on a uint64 array (wrapping arithmetic)."""
    z = z + GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def uniform_pm1(name: str, n: int, base_seed: int) -> np.ndarray:
    """x_i = 2 u_i - 1 for i in 0..n, f32, u_i = (z_i >> 40) * 2^-24."""
    s = np.uint64((base_seed ^ fnv1a64(name)) & MASK64)
    with np.errstate(over="ignore"):
        i = np.arange(n, dtype=np.uint64)
        z = splitmix64(s + i * GOLDEN)
    u = (z >> np.uint64(40)).astype(np.float32) * np.float32(2.0 ** -24)
    return np.float32(2.0) * u - np.float32(1.0)


def fan_in(shape) -> int:
    f = 1
    for d in shape[1:]:
        f *= int(d)
    return f


def golden_tensor(name: str, shape, base_seed: int, shapes: dict) -> np.ndarray:
    """Value of tensor `name` (full canonical name) of `shape`; `shapes` maps every name to its shape
    (needed for a `.bias`, whose rule depends on its sibling `.weight`)."""
    n = 1
    for d in shape:
        n *= int(d)
    x = uniform_pm1(name, n, base_seed)
    last = name.rsplit(".", 1)[-1]
    if last in TOKEN_NAMES:
        v = np.float32(0.5) * x
    elif last == "gamma":
        v = np.float32(0.5) + np.float32(0.25) * x
    elif last == "weight":
        if len(shape) >= 2:
            v = x * (np.float32(1.0) / np.sqrt(np.float32(fan_in(shape))))
        else:
            v = np.float32(1.0) + np.float32(0.1) * x
    elif last == "bias":
        wname = name[: -len("bias")] + "weight"
        if wname not in shapes:
            raise KeyError(f"{name}: no sibling {wname}")
        wshape = shapes[wname]
        if len(wshape) >= 2:
            v = x * (np.float32(1.0) / np.sqrt(np.float32(fan_in(wshape))))
        else:
            v = np.float32(0.1) * x
    else:
        raise KeyError(f"{name}: no golden rule for this tensor kind")
    assert v.dtype == np.float32
    return v.reshape([int(d) for d in shape])


def golden_state_dict(shapes: dict, base_seed: int) -> dict:
    """{name: torch f32 tensor} for every name in `shapes` (name -> shape)."""
    return {k: torch.from_numpy(golden_tensor(k, s, base_seed, shapes).copy()) for k, s in shapes.items()}


def init_golden_(module: torch.nn.Module, base_seed: int) -> torch.nn.Module:
    """Overwrites every parameter/buffer of the state_dict with its golden value."""
    sd = module.state_dict()
    shapes = {k: tuple(v.shape) for k, v in sd.items()}
    module.load_state_dict(golden_state_dict(shapes, base_seed), strict=True)
    return module


if __name__ == "__main__":
    # a few reference values (also quoted in conformance/README.md for the Rust unit test)
    print("fnv1a64('visual.proj.weight') =", hex(fnv1a64("visual.proj.weight")))
    print("splitmix64(0) =", hex(int(splitmix64(np.array([0], dtype=np.uint64))[0])))
    x = uniform_pm1("visual.proj.weight", 4, 0)
    print("uniform_pm1('visual.proj.weight', 4, seed 0) =", [float(v) for v in x])
