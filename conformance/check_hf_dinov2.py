"""Checks the reference DINOv2 (unipose9d_ref/dinov2.py) against HF transformers' Dinov2Model, an
implementation no one on this project wrote, on the same golden ViT-S/14 weights (hub -> HF key mapping
as in transformers' convert_dinov2_to_hf.py). Prints JSON with the max abs differences.

    cd conformance && PYTHONPATH=. .venv/bin/python check_hf_dinov2.py

HF's `interpolate_pos_encoding` resizes the position grid with `size=(gh, gw)`, the hub code (and this
reference, CONVENTIONS §3) with `scale_factor=((gh + 0.1)/37, (gw + 0.1)/37)`: the two differ on purpose, so at
224 px we compare (a) HF as shipped against the reference switched to `size=`, (b) HF with its
interpolation replaced by the hub's `scale_factor` rule against the reference as is, and (c) HF as
shipped against the reference as is (shows the size of the interpolation difference). At 518 px (the
stored 37x37 grid) no interpolation happens.
"""
from __future__ import annotations

import json
import math
import types

import torch
import torch.nn.functional as F
from transformers import Dinov2Config, Dinov2Model

from unipose9d_ref import config, golden_init
from unipose9d_ref.dinov2 import DinoVisionTransformer

BASE_SEED = 0x0D1170  # backbone golden seed of this check


def hub_to_hf(sd: dict, depth: int, dim: int, new_names: bool) -> dict:
    """new_names: transformers >= 5 (attention.{q,k,v,o}_proj) instead of attention.attention.{query,...}."""
    out = {
        "embeddings.cls_token": sd["cls_token"],
        "embeddings.mask_token": torch.zeros(1, dim),
        "embeddings.position_embeddings": sd["pos_embed"],
        "embeddings.patch_embeddings.projection.weight": sd["patch_embed.proj.weight"],
        "embeddings.patch_embeddings.projection.bias": sd["patch_embed.proj.bias"],
        "layernorm.weight": sd["norm.weight"],
        "layernorm.bias": sd["norm.bias"],
    }
    for i in range(depth):
        s, h = f"blocks.{i}.", f"encoder.layer.{i}."
        for n in ("norm1", "norm2"):
            out[h + n + ".weight"] = sd[s + n + ".weight"]
            out[h + n + ".bias"] = sd[s + n + ".bias"]
        w, b = sd[s + "attn.qkv.weight"], sd[s + "attn.qkv.bias"]
        qkv_names = ("q_proj", "k_proj", "v_proj") if new_names else ("attention.query", "attention.key",
                                                                      "attention.value")
        for j, n in enumerate(qkv_names):
            out[h + f"attention.{n}.weight"] = w[j * dim:(j + 1) * dim]
            out[h + f"attention.{n}.bias"] = b[j * dim:(j + 1) * dim]
        o = "attention.o_proj" if new_names else "attention.output.dense"
        out[h + o + ".weight"] = sd[s + "attn.proj.weight"]
        out[h + o + ".bias"] = sd[s + "attn.proj.bias"]
        out[h + "layer_scale1.lambda1"] = sd[s + "ls1.gamma"]
        out[h + "layer_scale2.lambda1"] = sd[s + "ls2.gamma"]
        for n in ("fc1", "fc2"):
            out[h + f"mlp.{n}.weight"] = sd[s + f"mlp.{n}.weight"]
            out[h + f"mlp.{n}.bias"] = sd[s + f"mlp.{n}.bias"]
    return out


def hub_interpolation(self, embeddings, height, width):
    """DINOv2 hub rule (scale_factor with the 0.1 offset), patched into HF's embeddings module."""
    n = embeddings.shape[1] - 1
    npos = self.position_embeddings.shape[1] - 1
    gh, gw = height // 14, width // 14
    if n == npos and height == width:
        return self.position_embeddings
    g0 = int(math.sqrt(npos))
    dim = embeddings.shape[-1]
    grid = self.position_embeddings[:, 1:].reshape(1, g0, g0, dim).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, scale_factor=((gh + 0.1) / g0, (gw + 0.1) / g0), mode="bicubic",
                         align_corners=False, antialias=False)
    grid = grid.permute(0, 2, 3, 1).reshape(1, -1, dim)
    return torch.cat([self.position_embeddings[:, :1], grid], dim=1)


def maxdiff(a, b):
    return float((a - b).abs().max())


@torch.no_grad()
def main():
    torch.manual_seed(0)
    vit = config.vit_dinov2(384, 12, 6)
    ref = DinoVisionTransformer(vit).eval()
    golden_init.init_golden_(ref, BASE_SEED)
    sd = ref.state_dict()
    hf_cfg = Dinov2Config(hidden_size=384, num_hidden_layers=12, num_attention_heads=6, mlp_ratio=4,
                          image_size=518, patch_size=14, layer_norm_eps=1e-6, hidden_act="gelu",
                          layerscale_value=1.0, use_swiglu_ffn=False, qkv_bias=True,
                          attn_implementation="eager")
    hf = Dinov2Model(hf_cfg).eval()
    new_names = "encoder.layer.0.attention.q_proj.weight" in hf.state_dict()
    hf.load_state_dict(hub_to_hf(sd, 12, 384, new_names), strict=True)
    results = {"weights": f"golden ViT-S/14, base_seed {BASE_SEED:#x}", "torch": torch.__version__}
    import transformers
    results["transformers"] = transformers.__version__

    def compare(h, w, key):
        img = torch.randn(1, 3, h, w)
        r = ref.forward_tokens(img)
        o = hf(pixel_values=img).last_hidden_state
        res = {"ref_vs_hf_as_shipped": maxdiff(r["tokens"], o), "max_abs_ref": float(r["tokens"].abs().max())}
        if (h // 14, w // 14) != (37, 37):
            ref.uses_size_interpolation = lambda: True
            r2 = ref.forward_tokens(img)
            del ref.uses_size_interpolation
            res["ref_size_mode_vs_hf_as_shipped"] = maxdiff(r2["tokens"], o)
            emb = hf.embeddings
            orig = emb.interpolate_pos_encoding
            emb.interpolate_pos_encoding = types.MethodType(hub_interpolation, emb)
            o2 = hf(pixel_values=img).last_hidden_state
            emb.interpolate_pos_encoding = orig
            res["ref_vs_hf_with_hub_interpolation"] = maxdiff(r["tokens"], o2)
        results[key] = res

    compare(518, 518, "518x518 (grid 37x37, no interpolation)")
    compare(224, 224, "224x224 (grid 16x16)")
    compare(168, 224, "168x224 (grid 12x16, non-square)")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
