"""Writes the golden cases under conformance/cases/ and the converter fixtures under
conformance/checkpoints/ (see conformance/README.md).

    cd conformance && PYTHONPATH=. .venv/bin/python dump_cases.py [--only NAME ...]
"""
from __future__ import annotations

import argparse
import collections
import json
import math
import os
import shutil

import numpy as np
import torch
from safetensors.torch import save_file

from unipose9d_ref import config, golden_init
from unipose9d_ref import model as M
from unipose9d_ref import pipeline as PL
from unipose9d_ref import preprocess as P
from unipose9d_ref.scene import make_frame

HERE = os.path.dirname(os.path.abspath(__file__))
CASES = os.path.join(HERE, "cases")
CKPTS = os.path.join(HERE, "checkpoints")
ATOL_REL = 1e-4
INT_STAGES = ("pointnet.ball0", "pointnet.ball1", "pointnet.ball2", "preprocess.valid_count")


# ----------------------------------------------------------------------------- helpers
def weight_checks(model: torch.nn.Module, names) -> dict:
    """First 4 values of a few golden tensors, for a quick test of the Rust generator."""
    sd = model.state_dict()
    return {n: [float(v) for v in sd[n].flatten()[:4]] for n in names}


def save_case(name: str, description: str, kind: str, cfg, weights, params: dict, tensors: dict,
              stages, extra: dict | None = None):
    d = os.path.join(CASES, name)
    os.makedirs(d, exist_ok=True)
    tol = {}
    for s in stages:
        tol[s] = {"exact": True} if s in INT_STAGES else {"atol_rel": ATOL_REL}
    meta = {
        "schema_version": 1,
        "name": name,
        "description": description,
        "kind": kind,
    }
    if cfg is not None:
        meta["model_config"] = cfg
    if weights is not None:
        meta["weights"] = weights
    meta["params"] = params
    meta["tolerances"] = tol
    if extra:
        meta.update(extra)
    with open(os.path.join(d, "case.json"), "w") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    out = {}
    for k, v in tensors.items():
        if k.startswith("input.") or k.startswith("draw.") or k in stages:
            out[k] = v.detach().contiguous().clone()
    missing = [s for s in stages if s not in out]
    assert not missing, missing
    save_file(out, os.path.join(d, "tensors.safetensors"), metadata={"case": name})
    return d


def frame_points(frame, n: int, rng: np.random.Generator):
    valid = P.valid_pixels(frame["depth"], frame["mask"])
    idx = rng.choice(len(valid), size=n, replace=len(valid) < n)
    uv = valid[idx]
    pts = P.back_project(uv, frame["depth"], frame["fx"], frame["fy"], frame["cx"], frame["cy"])
    return idx, uv, pts, len(valid)


def draw_pairs(n: int, t: int, rng: np.random.Generator) -> np.ndarray:
    """T pairs uniform over i1 != i2."""
    i1 = rng.integers(0, n, size=t)
    i2 = (i1 + rng.integers(1, n, size=t)) % n
    return np.stack([i1, i2], axis=1).astype(np.int64)


def network_inputs(frame, n: int, t: int, seed: int, crop_hw=(224, 224)):
    """Inputs of a network case from a synthetic frame: sampled points (CONVENTIONS §2.2), the ROI crop (CONVENTIONS §2.3;
    for a non-square crop_hw, a rectangle of the same aspect around the mask box), pairs, x_t, t."""
    rng = np.random.default_rng(seed)
    _, uv, pts, _ = frame_points(frame, n, rng)
    h, w = crop_hw
    if h == w:
        crop, x0, y0, side, bbox, _ = P.crop_image(frame["image"], frame["mask"], h)
        params = {"x0": x0, "y0": y0, "side": side, "side_w": side, "side_h": side}
    else:
        _, _, _, bbox = P.square_roi(frame["mask"])
        xmin, xmax, ymin, ymax = bbox
        bw, bh = xmax - xmin + 1, ymax - ymin + 1
        g = math.gcd(h, w)
        ah, aw = h // g, w // g
        s = max(-(-bw // aw), -(-bh // ah))
        side_w, side_h = aw * s, ah * s
        x0 = xmin - (side_w - bw) // 2
        y0 = ymin - (side_h - bh) // 2
        sq = P.cut_roi(frame["image"], frame["mask"], x0, y0, side_w, side_h)
        crop = P.resize_normalize(sq, h, w)
        params = {"x0": x0, "y0": y0, "side_w": side_w, "side_h": side_h}
    params.update({"image_h": h, "image_w": w, "bbox": list(bbox), "n_points": n, "n_pairs": t,
                   "intrinsics": {"fx": frame["fx"], "fy": frame["fy"], "cx": frame["cx"], "cy": frame["cy"]}})
    pairs = draw_pairs(n, t, rng)
    x_t = rng.standard_normal(size=(t, 6)).astype(np.float32)
    tt = rng.uniform(0.0, 1000.0, size=t).astype(np.float32)
    inputs = {
        "input.crop": crop.float(),
        "input.points": torch.from_numpy(pts),
        "input.uv": torch.from_numpy(uv.astype(np.float32)),
        "input.pairs": torch.from_numpy(pairs),
        "input.x_t": torch.from_numpy(x_t),
        "input.t": torch.from_numpy(tt),
    }
    return inputs, params


ALL_STAGES = ["dino.pos_embed", "dino.patch_tokens", "dino.refined", "visual.grid_xy", "visual.sampled",
              "visual.proj", "pointnet.ball0", "pointnet.ball1", "pointnet.ball2", "pointnet.radius0",
              "pointnet.radius1", "pointnet.radius2", "pointnet.fuse", "pointnet.proj", "point_feat", "roi_scale",
              "pair.feat", "box.size", "nocs.time_emb", "nocs.raw", "nocs.logstd"]
CHECK_NAMES = ["visual.backbone.pos_embed", "visual.backbone.blocks.0.norm1.weight",
               "visual.backbone.blocks.0.attn.qkv.bias", "visual.backbone.blocks.0.ls1.gamma",
               "pointnet.radii.0.0.fc0.weight", "nocs_head.logstd.bias"]


def network_case(name, description, cfg, base_seed, frame_seed, n, t, crop_hw=None, stages=None,
                 extra_desc=None):
    crop_hw = crop_hw or (cfg["image_size"], cfg["image_size"])
    model = M.UniPose9D(cfg).eval()
    golden_init.init_golden_(model, base_seed)
    frame = make_frame(frame_seed)
    inputs, params = network_inputs(frame, n, t, frame_seed + 1, crop_hw)
    out = M.run_network(model, inputs, params)
    stages = stages or ALL_STAGES
    names = list(CHECK_NAMES)
    if cfg["vit"]["num_register_tokens"] > 0:
        names.append("visual.backbone.register_tokens")
    extra = {"golden_weight_checks": weight_checks(model, names)}
    return save_case(name, description, "network", cfg,
                     {"generator": "splitmix64", "base_seed": base_seed}, params, {**inputs, **out}, stages, extra)


def random_init_(model: torch.nn.Module, seed: int):
    """Non-golden weights (torch's default Linear/Conv init + random tokens, LayerNorm and LayerScale)."""
    torch.manual_seed(seed)
    for mod in model.modules():
        if hasattr(mod, "reset_parameters") and mod is not model:
            mod.reset_parameters()
    with torch.no_grad():
        for k, p in model.named_parameters():
            last = k.rsplit(".", 1)[-1]
            if last in ("cls_token", "pos_embed", "register_tokens"):
                p.copy_(0.4 * torch.randn_like(p))
            elif last == "gamma":
                p.copy_(0.5 + 0.2 * torch.randn_like(p))
            elif p.ndim == 1 and k.endswith("weight"):  # LayerNorm
                p.copy_(1.0 + 0.1 * torch.randn_like(p))
            elif p.ndim == 1 and ".norm" in k and k.endswith("bias"):
                p.copy_(0.1 * torch.randn_like(p))
    return model


def weights_metadata(cfg, source=None):
    md = {"unipose9d.config": json.dumps(cfg), "unipose9d.format": "1"}
    if source:
        md["unipose9d.source"] = source
    return md


# ----------------------------------------------------------------------------- cases
def case_vits14():
    cfg = config.vits14()
    return network_case(
        "vits14_224",
        "Full ViT-S/14 network (paper config) at 224 px, golden weights; N = 1024 points, but T = 256 pairs "
        "(not 2048) to keep the file small. To stay near 10 MB it does not store point_feat "
        "(= visual.proj ⊕ pointnet.proj), pointnet.fuse and nocs.time_emb; the small cases do.",
        cfg, 1, 101, 1024, 256,
        stages=[s for s in ALL_STAGES if s not in ("point_feat", "pointnet.fuse", "nocs.time_emb")])


def case_registers():
    cfg = config.small()
    vit = config.vit_with_registers(config.vit_dinov2(96, 3, 3))
    cfg["vit"] = vit
    cfg["image_size"] = 224
    return network_case(
        "reg_small",
        "Register variant: ViT 3 blocks x 96, 4 register tokens, stored pos grid 37 -> 16x16 at 224 px "
        "(interpolation by size=, bicubic with antialias), small heads; N = 256, T = 128.",
        cfg, 2, 202, 256, 128)


def case_nonsquare():
    cfg = config.small()
    cfg["vit"] = config.vit_dinov2(96, 3, 3)
    cfg["image_size"] = 224
    return network_case(
        "nonsquare_small",
        "Non-square grid: 168 (h) x 224 (w) input -> 12x16 tokens; ViT 3 blocks x 96, stored pos grid 37 "
        "(scale_factor ((12+0.1)/37, (16+0.1)/37)); the crop is the 4:3 rectangle [x0, x0+side_w) x "
        "[y0, y0+side_h) around the mask box, so the grid location uses side_w / side_h; small heads; "
        "N = 256, T = 128. model_config.image_size (224) is not used: params.image_h/image_w are.",
        cfg, 3, 303, 256, 128, crop_hw=(168, 224))


def case_small():
    return network_case(
        "small",
        "ModelConfig::small() (stored grid 8 = token grid 8: the position embedding is used as is), "
        "golden weights; N = 256, T = 128.",
        config.small(), 4, 404, 256, 128)


def case_small_pth():
    cfg = config.small()
    model = random_init_(M.UniPose9D(cfg).eval(), 5)
    frame = make_frame(505)
    inputs, params = network_inputs(frame, 256, 128, 506, (112, 112))
    out = M.run_network(model, inputs, params)
    d = save_case(
        "small_pth",
        "ModelConfig::small() with non-golden weights stored in model.pth, written by "
        "torch.save(model.state_dict()) (zip format): the engine converts and loads the file; N = 256, T = 128.",
        "network", cfg, {"pth": "model.pth"}, params, {**inputs, **out}, ALL_STAGES)
    torch.save(model.state_dict(), os.path.join(d, "model.pth"))
    return d


def case_preprocess():
    frame = make_frame(606, width=128, height=96, fx=120.0, fy=120.0, cx=63.5, cy=47.5,
                       semi_axes_range=(0.06, 0.12), centre_px=(100.0, 3.0))
    rng = np.random.default_rng(607)
    n = 256
    idx, uv, pts, m = frame_points(frame, n, rng)
    crop, x0, y0, side, bbox, sq = P.crop_image(frame["image"], frame["mask"], 224)
    assert y0 < 0, "the case must exercise an ROI that leaves the image"
    tensors = {
        "input.image": torch.from_numpy(frame["image"]),
        "input.mask": torch.from_numpy(frame["mask"]),
        "input.depth": torch.from_numpy(frame["depth"]),
        "draw.point_indices": torch.from_numpy(idx.astype(np.int64)),
        "preprocess.valid_count": torch.tensor([m], dtype=torch.int64),
        "preprocess.uv": torch.from_numpy(uv.astype(np.float32)),
        "preprocess.points": torch.from_numpy(pts),
        "preprocess.roi": torch.from_numpy(sq),
        "preprocess.crop": crop.float(),
        "roi_scale": M.roi_scale(torch.from_numpy(pts)),
    }
    params = {"bbox": list(bbox), "x0": x0, "y0": y0, "side": side, "image_size": 224, "max_depth": 10.0,
              "n_points": n, "width": frame["width"], "height": frame["height"],
              "intrinsics": {"fx": frame["fx"], "fy": frame["fy"], "cx": frame["cx"], "cy": frame["cy"]}}
    stages = ["preprocess.valid_count", "preprocess.uv", "preprocess.points", "preprocess.roi", "preprocess.crop",
              "roi_scale"]
    return save_case(
        "preprocess",
        "CONVENTIONS §2 on a 128x96 synthetic RGB-D frame whose object touches the top/right border (the square ROI "
        "leaves the image: those pixels are zero). Valid pixels are listed row-major (v outer, u inner); "
        "draw.point_indices index that list (with replacement only when fewer than N).",
        "preprocess", None, None, params, tensors, stages)


# ----------------------------------------------------------------------------- pipeline cases (issue 4)
HOPS, HYPS = 3, 512


def pose_stage_tensors(res: dict) -> dict:
    f32 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))  # noqa: E731
    i64 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.int64))  # noqa: E731
    return {
        "calib.keep": i64(res["calib.keep"]), "calib.gamma": f32(res["calib.gamma"]),
        "calib.obj": f32(res["calib.obj"]), "calib.cam": f32(res["calib.cam"]),
        "ransac.tau": f32(res["ransac.tau"]), "ransac.best": i64(res["ransac.best"]),
        "ransac.score": i64(res["ransac.score"]), "ransac.R": f32(res["ransac.R"]), "ransac.t": f32(res["ransac.t"]),
        "ransac.inliers": i64(res["ransac.inliers"]), "pose.R": f32(res["pose.R"]), "pose.t": f32(res["pose.t"]),
        "pose.size": f32(res["pose.size"]), "pose.inlier_ratio": f32(res["pose.inlier_ratio"]),
    }


POSE_TOL = {
    "calib.keep": {"exact": True}, "calib.gamma": {"atol_rel": 1e-3}, "calib.obj": {"atol": 1e-4},
    "calib.cam": {"atol": 1e-6}, "ransac.tau": {"atol_rel": 1e-4}, "ransac.best": {"exact": True},
    "ransac.score": {"exact": True}, "ransac.R": {"rot_deg": 0.05}, "ransac.t": {"atol": 1e-4},
    "ransac.inliers": {"exact": True}, "pose.R": {"rot_deg": 0.05}, "pose.t": {"atol": 1e-4},
    "pose.size": {"atol": 1e-4}, "pose.inlier_ratio": {"atol": 1e-6},
}


def hop_diagnostics(res: dict) -> list:
    return [{"tau": h["tau"], "best": h["best"], "score": h["score"], "second_best_score": h["second_score"],
             "best_residuals_within_1e-3_tau_of_tau": h["near_threshold"]} for h in res["_hops"]]


def save_pipeline_case(name, description, cfg, weights, params, tensors, tol, extra):
    d = os.path.join(CASES, name)
    os.makedirs(d, exist_ok=True)
    meta = {"schema_version": 1, "name": name, "description": description, "kind": "pipeline"}
    if cfg is not None:
        meta["model_config"] = cfg
    if weights is not None:
        meta["weights"] = weights
    meta["params"] = params
    meta["tolerances"] = tol
    meta.update(extra)
    with open(os.path.join(d, "case.json"), "w") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    save_file({k: v.contiguous() for k, v in tensors.items()}, os.path.join(d, "tensors.safetensors"),
              metadata={"case": name})
    return d


def pipeline_case(name, description, cfg, base_seed, frame_seed, n, t, order=1):
    model = M.UniPose9D(cfg).eval()
    golden_init.init_golden_(model, base_seed)
    frame = make_frame(frame_seed)
    inputs, params = network_inputs(frame, n, t, frame_seed + 1, (cfg["image_size"], cfg["image_size"]))
    rng = np.random.default_rng(frame_seed + 2)
    noise = torch.from_numpy(rng.standard_normal(size=(t, 6)).astype(np.float32))
    vis = M.run_visual(model, inputs["input.crop"], inputs["input.uv"], params)
    pn = M.run_pointnet(model, inputs["input.points"])
    pf = torch.cat([vis["visual.proj"], pn["pointnet.proj"]], dim=1)
    r = M.roi_scale(inputs["input.points"])
    with torch.no_grad():
        pair_feat = M.run_pairs(model, inputs["input.points"], pf, r, inputs["input.pairs"])
        box = M.run_stack(model.box_head, pair_feat)
    if order == 1:
        nocs, traj = PL.gm_ode_sample(model, pair_feat, noise)
    else:
        nocs, traj = PL.gm_ode_sample_order2(model, pair_feat, noise)
    keep, _, _, _ = PL.calibrate(inputs["input.points"].numpy(), inputs["input.pairs"].numpy(), nocs.numpy())
    hyp = PL.draw_hypotheses(int(keep.sum()), HOPS, HYPS, rng)
    res = PL.recover_pose(inputs["input.points"].numpy(), inputs["input.pairs"].numpy(), nocs.numpy(),
                          box.numpy(), hyp)
    tensors = {k: v for k, v in inputs.items() if k not in ("input.x_t", "input.t")}
    tensors.update({"draw.noise": noise, "draw.hypotheses": torch.from_numpy(hyp), "box.size": box,
                    "sampler.x": traj, "sampler.nocs": nocs})
    tensors.update(pose_stage_tensors(res))
    tol = {"box.size": {"atol_rel": 1e-4}, "sampler.x": {"atol": 1e-3}, "sampler.nocs": {"atol": 1e-3}}
    tol.update(POSE_TOL)
    params.update({"robustness_nocs_noise": 1e-5, "sampler": {"steps": 16, "substeps": 2, "order": order, "order2_ca": 0.005},
                   "ransac": {"hops": HOPS, "hypotheses": HYPS, "tau0_factor": 0.1, "tau_factor": 0.05,
                              "min_inlier_ratio": 0.1, "tau_grow": 1.5, "min_nocs_dist": 1e-3}})
    return save_pipeline_case(name, description, cfg, {"generator": "splitmix64", "base_seed": base_seed}, params,
                              tensors, tol, {"hop_diagnostics": hop_diagnostics(res)})


def case_pipeline_vits14():
    return pipeline_case(
        "pipeline_vits14",
        "Full pipeline, ViT-S/14 paper config with golden weights (so the NOCS are not meaningful, the "
        "arithmetic is): network on the vits14_224 inputs but T = 2048 pairs (input.pairs), GM-ODE 16x2 "
        "from draw.noise, calibration, 3-hop RANSAC with draw.hypotheses (indices into the kept pairs), "
        "final pose.", config.vits14(), 1, 101, 1024, 2048)


def case_pipeline_small():
    return pipeline_case(
        "pipeline_small",
        "Full pipeline on ModelConfig::small() with golden weights (the quick variant of pipeline_vits14): "
        "N = 256, T = 256, GM-ODE 16x2 from draw.noise, calibration, 3-hop RANSAC, final pose.",
        config.small(), 4, 404, 256, 256)


def case_pipeline_small_order2():
    return pipeline_case(
        "pipeline_small_order2",
        "pipeline_small with the order-2 sampler (GMFlow gm_2nd_order, ca = 0.005, no guidance; GM "
        "arithmetic in f64): same inputs and draws; sampler.x differs from order 1 by up to ~0.1.",
        config.small(), 4, 404, 256, 256, order=2)


def case_pose_synthetic():
    frame = make_frame(707)
    n, t = 1024, 2048
    rng = np.random.default_rng(708)
    _, uv, pts, _ = frame_points(frame, n, rng)
    pairs = draw_pairs(n, t, rng)
    rot, c, axes = frame["rotation"], frame["centre"], frame["semi_axes"]
    size = 2 * axes
    gamma = size.max()
    local = (pts.astype(np.float64) - c) @ rot  # object frame (m)
    x = local / gamma
    nocs = np.concatenate([x[pairs[:, 0]], x[pairs[:, 1]]], axis=1)
    nocs += rng.normal(scale=0.01, size=nocs.shape)
    outl = rng.random(t) < 0.3
    nocs[outl] = rng.uniform(-0.5, 0.5, size=(int(outl.sum()), 6))
    nocs = nocs.astype(np.float32)
    sizes = (size[None, :] * (1 + rng.normal(scale=0.02, size=(t, 3)))).astype(np.float32)
    keep, _, _, _ = PL.calibrate(pts, pairs, nocs)
    hyp = PL.draw_hypotheses(int(keep.sum()), HOPS, HYPS, rng)
    res = PL.recover_pose(pts, pairs, nocs, sizes, hyp)
    tensors = {"input.points": torch.from_numpy(pts), "input.pairs": torch.from_numpy(pairs),
               "input.nocs": torch.from_numpy(nocs), "input.sizes": torch.from_numpy(sizes),
               "draw.hypotheses": torch.from_numpy(hyp)}
    tensors.update(pose_stage_tensors(res))
    err_rot = PL.rotation_angle_deg(res["pose.R"], rot)
    params = {"n_points": n, "n_pairs": t, "robustness_nocs_noise": 1e-6,
              "ransac": {"hops": HOPS, "hypotheses": HYPS, "tau0_factor": 0.1, "tau_factor": 0.05,
                         "min_inlier_ratio": 0.1, "tau_grow": 1.5, "min_nocs_dist": 1e-3},
              "ground_truth": {"camera_from_object_R": rot.tolist(), "camera_from_object_t": c.tolist(),
                               "size": size.tolist()},
              "reference_error_vs_ground_truth": {
                  "rotation_deg": err_rot, "translation_m": float(np.linalg.norm(res["pose.t"] - c)),
                  "size_m": float(np.abs(res["pose.size"] - size).max())}}
    return save_pipeline_case(
        "pose_synthetic",
        "Pose recovery only (CONVENTIONS §8), fed given NOCS: ground-truth NOCS of a synthetic ellipsoid "
        "(0.01 noise, 30% of the pairs replaced by uniform outliers) and sizes (2% noise); calibration, "
        "3-hop RANSAC with draw.hypotheses, final pose; params.ground_truth and the reference's error.",
        None, None, params, tensors, dict(POSE_TOL), {"hop_diagnostics": hop_diagnostics(res)})


# ----------------------------------------------------------------------------- converter fixtures
def hub_state_dict(model: M.UniPose9D) -> dict:
    sd = collections.OrderedDict()
    bb = model.visual.backbone.state_dict()
    d = model.cfg["vit"]["embed_dim"]
    sd["cls_token"] = bb["cls_token"].clone()
    sd["pos_embed"] = bb["pos_embed"].clone()
    sd["mask_token"] = torch.zeros(1, d)
    for k, v in bb.items():
        if k not in sd:
            sd[k] = v.clone()
    return sd


def lora_names(depth: int):
    """CONVENTIONS §3: w_a_000.. ordered block[-4] q, block[-4] v, block[-3] q, ..."""
    out = []
    for j, blk in enumerate(range(depth - 4, depth)):
        out.append((f"{2 * j:03d}", blk, "q"))
        out.append((f"{2 * j + 1:03d}", blk, "v"))
    return out


def checkpoints():
    os.makedirs(CKPTS, exist_ok=True)
    cfg = config.tiny()
    model = random_init_(M.UniPose9D(cfg).eval(), 7)
    sd = model.state_dict()
    info = {"schema_version": 1, "model_config": cfg, "files": {}}

    # 1) the reference model's state_dict inside a Lightning checkpoint
    lit = {
        "epoch": 3,
        "global_step": 120,
        "pytorch-lightning_version": "2.4.0",
        "state_dict": collections.OrderedDict(("model." + k, v.clone()) for k, v in sd.items()),
        "hyper_parameters": {"lr": 1e-4, "batch_size": 16},
        "lr_schedulers": [],
    }
    torch.save(lit, os.path.join(CKPTS, "tiny_model.ckpt"))
    save_file({k: v.contiguous() for k, v in sd.items()}, os.path.join(CKPTS, "tiny_model_expected.safetensors"),
              metadata=weights_metadata(cfg, "tiny_model.ckpt"))
    info["files"]["tiny_model.ckpt"] = {
        "layout": "lightning",
        "description": "Lightning checkpoint {'epoch', 'global_step', 'pytorch-lightning_version', "
                       "'state_dict', 'hyper_parameters', 'lr_schedulers'}; state_dict keys are the canonical "
                       "names with the prefix 'model.' (the LightningModule attribute).",
        "state_dict_prefix": "model.",
        "expected": "tiny_model_expected.safetensors",
    }

    # 2) broken state_dict: one missing, one mis-shaped, one unexpected tensor
    broken = collections.OrderedDict((k, v.clone()) for k, v in sd.items())
    missing = "pair_encoder.2.fc1.bias"
    misshaped = "nocs_head.logstd.weight"
    unexpected = "pointnet.radii.3.0.fc1.weight"
    del broken[missing]
    broken[misshaped] = sd[misshaped].t().contiguous().clone()
    broken[unexpected] = torch.zeros(8, 3)
    torch.save(broken, os.path.join(CKPTS, "tiny_broken.pth"))
    info["files"]["tiny_broken.pth"] = {
        "layout": "state_dict",
        "description": "the tiny state_dict with one tensor removed, one transposed and one extra",
        "missing": [missing],
        "misshaped": {misshaped: {"expected": list(sd[misshaped].shape), "got": list(broken[misshaped].shape)}},
        "unexpected": [unexpected],
    }

    # 3) DINOv2 hub layout + 3DCorrEnhance LoRA checkpoint -> merged backbone
    hub = hub_state_dict(model)
    torch.save(hub, os.path.join(CKPTS, "dinov2_tiny_hub.pth"))
    d = cfg["vit"]["embed_dim"]
    g = torch.Generator().manual_seed(8)
    lora = collections.OrderedDict()
    merged = {("visual.backbone." + k): v.clone() for k, v in hub.items() if k != "mask_token"}
    for idx, blk, which in lora_names(cfg["vit"]["depth"]):
        a = 0.2 * torch.randn(4, d, generator=g)
        b = 0.2 * torch.randn(d, 4, generator=g)
        lora[f"w_a_{idx}"] = a
        lora[f"w_b_{idx}"] = b
        w = merged[f"visual.backbone.blocks.{blk}.attn.qkv.weight"]
        rows = slice(0, d) if which == "q" else slice(2 * d, 3 * d)
        w[rows] += b @ a
    refine_w = 0.05 * torch.randn(d, d, 3, 3, generator=g)
    refine_b = 0.05 * torch.randn(d, generator=g)
    lora["refine_conv.weight"] = refine_w
    lora["refine_conv.bias"] = refine_b
    merged["visual.refine_conv.weight"] = refine_w.clone()
    merged["visual.refine_conv.bias"] = refine_b.clone()
    torch.save({"epoch": 10, "global_step": 5000, "state_dict": lora}, os.path.join(CKPTS, "corrEnhance_tiny.ckpt"))
    save_file({k: v.contiguous() for k, v in merged.items()},
              os.path.join(CKPTS, "corrEnhance_tiny_expected.safetensors"))
    info["files"]["dinov2_tiny_hub.pth"] = {
        "layout": "dinov2_hub",
        "description": "flat state_dict with the DINOv2 hub names (cls_token, pos_embed, mask_token [1, D], "
                       "patch_embed.proj.*, blocks.{i}.*, norm.*) of the tiny ViT (D = 32, 4 blocks)",
    }
    info["files"]["corrEnhance_tiny.ckpt"] = {
        "layout": "3dcorrenhance",
        "description": "{'epoch', 'global_step', 'state_dict': {w_a_000..w_a_007 [4, D], w_b_000..w_b_007 [D, 4], "
                       "refine_conv.weight [D, D, 3, 3], refine_conv.bias [D]}}; LoRA order block[-4] q, "
                       "block[-4] v, block[-3] q, ..., block[-1] v; merge W[0:D] += B_q A_q, W[2D:3D] += B_v A_v "
                       "(unscaled, f32)",
        "base": "dinov2_tiny_hub.pth",
        "expected": "corrEnhance_tiny_expected.safetensors",
        "expected_description": "visual.backbone.* (hub tensors without mask_token, LoRA merged) and "
                                "visual.refine_conv.*; compare with max abs error <= 1e-6 (the merge sums 4 "
                                "products in f32)",
    }
    with open(os.path.join(CKPTS, "checkpoints.json"), "w") as f:
        json.dump(info, f, indent=2)
        f.write("\n")
    return CKPTS


CASE_FNS = {
    "vits14_224": case_vits14,
    "reg_small": case_registers,
    "nonsquare_small": case_nonsquare,
    "small": case_small,
    "small_pth": case_small_pth,
    "preprocess": case_preprocess,
    "checkpoints": checkpoints,
    "pipeline_vits14": case_pipeline_vits14,
    "pipeline_small": case_pipeline_small,
    "pipeline_small_order2": case_pipeline_small_order2,
    "pose_synthetic": case_pose_synthetic,
}


def dir_size(p):
    tot = 0
    for root, _, files in os.walk(p):
        for f in files:
            tot += os.path.getsize(os.path.join(root, f))
    return tot


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", nargs="*", default=None, help=f"subset of {list(CASE_FNS)}")
    args = ap.parse_args()
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    names = args.only or list(CASE_FNS)
    for n in names:
        d = CASE_FNS[n]()
        print(f"{n:18s} {dir_size(d) / 1e6:7.2f} MB  {os.path.relpath(d, HERE)}")
    total = dir_size(CASES) + (dir_size(CKPTS) if os.path.isdir(CKPTS) else 0)
    print(f"total cases + checkpoints: {total / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
