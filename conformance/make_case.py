"""Makes a golden case of any kind from your own weights and your own RGB-D frame (conformance/README.md,
"Regression suite").

    PYTHONPATH=conformance conformance/.venv/bin/python conformance/make_case.py \
        --kind pipeline --name my_case --out conformance/cases \
        --weights my_model.pth --config small \
        --rgb rgb.png --depth depth.png --intrinsics intrinsics.json --mask mask.png

Weights: a safetensors file (the model config is read from its metadata, as `unipose9d convert` writes
it), a `torch.save(model.state_dict())` `.pth`, or a Lightning-style `.ckpt` whose `state_dict` holds the
reference model's names (optionally prefixed `model.`) — the UniPose9D layouts `unipose9d convert` accepts
(`--config` gives the model config where the file has none: a preset name or a JSON file).
Frame: `--rgb --depth [--depth-scale] --intrinsics [--image-id] --mask` in the formats of
`unipose9d estimate` (8-bit PNG/JPEG RGB; 16-bit depth PNG in depth-scale millimetres; intrinsics JSON
with fx, fy, cx, cy or a 3x3 K or a BOP scene_camera.json with --image-id; any-nonzero mask PNG), or a BOP
frame: `--bop SCENE_DIR --image-id K --inst I` (rgb/, depth/, scene_camera.json, mask_visib/K_I.png).
`--crop X0 Y0 W H` cuts the frame (the principal point moves with it) to keep a committed case small.

The frame files are written into the case folder (or `--frame-dir`, shared by several cases) in the
estimate formats; case.json records the sha256 of each, of the source files, and of the weights file
(`unipose9d golden --weights W` refuses the case when W is other weights). Case kinds:

  preprocess  frame -> valid points, sampled points, ROI, crop (docs/CONVENTIONS.md §2)
  network     frame -> preprocess -> every network stage at random (x_t, t) (§3-§6)
  pipeline    frame -> preprocess -> network -> GM-ODE sampler from draw.noise -> pose recovery (§7, §8)
  pose        pose recovery alone, fed the reference's NOCS and box sizes on this frame (§8)

Seeds: --seed draws the points, pairs, x_t/t, the sampler noise and the RANSAC hypotheses (numpy
default_rng). Tolerances: ours by default; `--tol STAGE=RULE` overrides one stage (RULE: atol_rel:X,
atol:X, rot_deg:X or exact), `--stages` limits what the case stores (a full name or a prefix before a dot).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys

import cv2
import numpy as np
import torch
from safetensors.torch import load_file, save_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from unipose9d_ref import config as C  # noqa: E402
from unipose9d_ref import model as M  # noqa: E402
from unipose9d_ref import pipeline as PL  # noqa: E402
from unipose9d_ref import preprocess as P  # noqa: E402

# Our default tolerances (conformance/README.md "Tolerances"): the network stages 1e-4 relative, integer
# stages exact, the sampler 1e-3 absolute, the pose 0.05 deg and 0.1 mm.
NETWORK_STAGES = ["dino.pos_embed", "dino.patch_tokens", "dino.refined", "visual.grid_xy", "visual.sampled",
                  "visual.proj", "pointnet.ball0", "pointnet.ball1", "pointnet.ball2", "pointnet.radius0",
                  "pointnet.radius1", "pointnet.radius2", "pointnet.fuse", "pointnet.proj", "point_feat",
                  "roi_scale", "pair.feat", "box.size", "nocs.time_emb", "nocs.raw", "nocs.logstd"]
PREPROCESS_STAGES = ["preprocess.valid_count", "preprocess.uv", "preprocess.points", "preprocess.roi",
                     "preprocess.crop", "roi_scale"]
POSE_TOL = {
    "calib.keep": {"exact": True}, "calib.gamma": {"atol_rel": 1e-3}, "calib.obj": {"atol": 1e-4},
    "calib.cam": {"atol": 1e-6}, "ransac.tau": {"atol_rel": 1e-4}, "ransac.best": {"exact": True},
    "ransac.score": {"exact": True}, "ransac.R": {"rot_deg": 0.05}, "ransac.t": {"atol": 1e-4},
    "ransac.inliers": {"exact": True}, "pose.R": {"rot_deg": 0.05}, "pose.t": {"atol": 1e-4},
    "pose.size": {"atol": 1e-4}, "pose.inlier_ratio": {"atol": 1e-6},
}
SAMPLER_TOL = {"box.size": {"atol_rel": 1e-4}, "sampler.x": {"atol": 1e-3}, "sampler.nocs": {"atol": 1e-3}}
INT_STAGES = {"pointnet.ball0", "pointnet.ball1", "pointnet.ball2", "preprocess.valid_count"}
PRESETS = {"vits14": C.vits14, "vitb14": C.vitb14, "vitl14": C.vitl14, "small": C.small}


def default_tolerance(stage: str) -> dict:
    if stage in POSE_TOL:
        return dict(POSE_TOL[stage])
    if stage in SAMPLER_TOL:
        return dict(SAMPLER_TOL[stage])
    return {"exact": True} if stage in INT_STAGES else {"atol_rel": 1e-4}


def parse_rule(text: str) -> dict:
    if text == "exact":
        return {"exact": True}
    key, _, val = text.partition(":")
    if key not in ("atol_rel", "atol", "rot_deg", "rtol") or not val:
        raise SystemExit(f"--tol: bad rule {text!r} (atol_rel:X, atol:X, rot_deg:X, rtol:X or exact)")
    return {key: float(val)}


def sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ----------------------------------------------------------------------------- weights
def load_weights(path: str, config_arg: str | None):
    """-> (model config dict, canonical state dict) from a safetensors / .pth / .ckpt file."""
    cfg = None
    if path.endswith(".safetensors"):
        from safetensors import safe_open
        with safe_open(path, "pt") as f:
            meta = f.metadata() or {}
        sd = load_file(path)
        if "unipose9d.config" in meta:
            cfg = json.loads(meta["unipose9d.config"])
    else:
        obj = torch.load(path, map_location="cpu", weights_only=True)
        sd = obj.get("state_dict", obj) if isinstance(obj, dict) else None
        if not isinstance(sd, dict):
            raise SystemExit(f"{path}: not a state_dict or a checkpoint with one")
        if sd and all(k.startswith("model.") for k in sd):
            sd = {k[len("model."):]: v for k, v in sd.items()}
    if config_arg:
        if config_arg in PRESETS:
            cfg = PRESETS[config_arg]()
        else:
            with open(config_arg) as f:
                v = json.load(f)
            cfg = v.get("model_config", v)
    if cfg is None:
        raise SystemExit(f"{path}: no model config in the file; give --config PRESET|JSON")
    return cfg, {k: v.float() for k, v in sd.items() if torch.is_tensor(v)}


def reference_model(cfg: dict, sd: dict) -> M.UniPose9D:
    model = M.UniPose9D(cfg).eval()
    want = model.state_dict()
    missing = [k for k in want if k not in sd]
    unexpected = [k for k in sd if k not in want]
    bad = [k for k in want if k in sd and tuple(sd[k].shape) != tuple(want[k].shape)]
    if missing or unexpected or bad:
        raise SystemExit(f"weights do not fit the config: missing {missing[:5]}, unexpected {unexpected[:5]}, "
                         f"mis-shaped {bad[:5]}")
    model.load_state_dict(sd)
    return model


# ----------------------------------------------------------------------------- frames
def read_rgb(path: str) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SystemExit(f"{path}: not an image")
    if img.dtype != np.uint8:
        raise SystemExit(f"{path}: the RGB image must be 8-bit")
    if img.ndim == 2:
        img = np.stack([img] * 3, axis=-1)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    else:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(img)


def read_depth_units(path: str) -> np.ndarray:
    d = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if d is None or d.dtype != np.uint16 or d.ndim != 2:
        raise SystemExit(f"{path}: the depth must be a 16-bit single-channel PNG")
    return d


def depth_metres(units: np.ndarray, depth_scale: float) -> np.ndarray:
    """As the engine's loader: f32(units) * f32(scale / 1000); 0 and 65535 are no reading."""
    m = units.astype(np.float32) * np.float32(depth_scale / 1000.0)
    m[(units == 0) | (units == 65535)] = 0.0
    return m


def read_mask(path: str) -> np.ndarray:
    m = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if m is None:
        raise SystemExit(f"{path}: not an image")
    if m.ndim == 3:
        m = m.max(axis=2)
    return (m != 0).astype(np.uint8)


def read_intrinsics(path: str, image_id):
    with open(path) as f:
        v = json.load(f)
    if image_id is not None and str(image_id) in v:
        v = v[str(image_id)]
    elif all(isinstance(k, str) and k.isdigit() for k in v) and v:
        raise SystemExit(f"{path}: a BOP scene_camera.json needs --image-id")
    if all(k in v for k in ("fx", "fy", "cx", "cy")):
        return float(v["fx"]), float(v["fy"]), float(v["cx"]), float(v["cy"])
    k = v.get("cam_K", v.get("K"))
    k = np.asarray(k, dtype=np.float64).reshape(3, 3)
    return float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])


def gather_frame(a):
    """-> dict of the source files and the frame arrays."""
    if a.bop:
        if a.image_id is None or a.inst is None:
            raise SystemExit("--bop needs --image-id and --inst")
        im = f"{a.image_id:06d}"
        rgb = next((os.path.join(a.bop, "rgb", im + e) for e in (".png", ".jpg")
                    if os.path.exists(os.path.join(a.bop, "rgb", im + e))), None)
        if rgb is None:
            raise SystemExit(f"{a.bop}: no rgb/{im}.png or .jpg")
        src = {"rgb": rgb, "depth": os.path.join(a.bop, "depth", im + ".png"),
               "intrinsics": os.path.join(a.bop, "scene_camera.json"),
               "mask": os.path.join(a.bop, "mask_visib", f"{im}_{a.inst:06d}.png")}
        with open(src["intrinsics"]) as f:
            scale = float(json.load(f)[str(a.image_id)].get("depth_scale", 1.0))
    else:
        if not (a.rgb and a.depth and a.intrinsics and a.mask):
            raise SystemExit("give --rgb --depth --intrinsics --mask, or --bop")
        src = {"rgb": a.rgb, "depth": a.depth, "intrinsics": a.intrinsics, "mask": a.mask}
        scale = a.depth_scale
    fx, fy, cx, cy = read_intrinsics(src["intrinsics"], a.image_id)
    fr = {"src": src, "rgb": read_rgb(src["rgb"]), "depth_units": read_depth_units(src["depth"]),
          "mask": read_mask(src["mask"]), "depth_scale": scale, "fx": fx, "fy": fy, "cx": cx, "cy": cy}
    if a.crop:
        x0, y0, w, h = a.crop
        for k in ("rgb", "depth_units", "mask"):
            fr[k] = np.ascontiguousarray(fr[k][y0:y0 + h, x0:x0 + w])
        fr["cx"] -= x0
        fr["cy"] -= y0
        fr["crop"] = [x0, y0, w, h]
    if fr["mask"].sum() == 0:
        raise SystemExit("the mask is empty (after --crop)")
    fr["depth"] = depth_metres(fr["depth_units"], fr["depth_scale"])
    return fr


def write_frame(fr, frame_dir: str, mask_name: str) -> dict:
    """Writes rgb.png, depth.png, intrinsics.json and the mask in the estimate formats -> names."""
    os.makedirs(frame_dir, exist_ok=True)
    names = {"rgb": "rgb.png", "depth": "depth.png", "intrinsics": "intrinsics.json", "mask": mask_name}
    cv2.imwrite(os.path.join(frame_dir, "rgb.png"), cv2.cvtColor(fr["rgb"], cv2.COLOR_RGB2BGR),
                [cv2.IMWRITE_PNG_COMPRESSION, 9])
    cv2.imwrite(os.path.join(frame_dir, "depth.png"), fr["depth_units"], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    with open(os.path.join(frame_dir, "intrinsics.json"), "w") as f:
        json.dump({"fx": fr["fx"], "fy": fr["fy"], "cx": fr["cx"], "cy": fr["cy"]}, f)
        f.write("\n")
    cv2.imwrite(os.path.join(frame_dir, mask_name), fr["mask"] * 255, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return names


# ----------------------------------------------------------------------------- the case
def draw_pairs(n: int, t: int, rng: np.random.Generator) -> np.ndarray:
    i1 = rng.integers(0, n, size=t)
    i2 = (i1 + rng.integers(1, n, size=t)) % n
    return np.stack([i1, i2], axis=1).astype(np.int64)


def preprocess(fr, n: int, image_size: int, max_depth: float, rng):
    valid = P.valid_pixels(fr["depth"], fr["mask"], max_depth)
    if len(valid) == 0:
        raise SystemExit("no valid depth inside the mask")
    idx = rng.choice(len(valid), size=n, replace=len(valid) < n)
    uv = valid[idx]
    pts = P.back_project(uv, fr["depth"], fr["fx"], fr["fy"], fr["cx"], fr["cy"])
    crop, x0, y0, side, bbox, sq = P.crop_image(fr["rgb"], fr["mask"], image_size)
    t = {"draw.point_indices": torch.from_numpy(idx.astype(np.int64)),
         "preprocess.valid_count": torch.tensor([len(valid)], dtype=torch.int64),
         "preprocess.uv": torch.from_numpy(uv.astype(np.float32)),
         "preprocess.points": torch.from_numpy(pts),
         "preprocess.roi": torch.from_numpy(sq),
         "preprocess.crop": crop.float(),
         "roi_scale": M.roi_scale(torch.from_numpy(pts))}
    params = {"bbox": list(bbox), "x0": x0, "y0": y0, "side": side, "side_w": side, "side_h": side,
              "image_size": image_size, "image_h": image_size, "image_w": image_size, "max_depth": max_depth,
              "n_points": n, "width": int(fr["rgb"].shape[1]), "height": int(fr["rgb"].shape[0]),
              "intrinsics": {"fx": fr["fx"], "fy": fr["fy"], "cx": fr["cx"], "cy": fr["cy"]}}
    return t, params


def tensors_to_np(res: dict) -> dict:
    f32 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))  # noqa: E731
    i64 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.int64))  # noqa: E731
    return {k: (i64(v) if k in ("calib.keep", "ransac.best", "ransac.score", "ransac.inliers") else f32(v))
            for k, v in res.items() if not k.startswith("_")}


def selected(stage: str, sels) -> bool:
    return not sels or any(stage == s or stage.startswith(s + ".") or (s.endswith("*") and stage.startswith(s[:-1]))
                           for s in sels)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", required=True, choices=["preprocess", "network", "pipeline", "pose"])
    ap.add_argument("--name", required=True)
    ap.add_argument("--out", default=os.path.join(HERE, "cases"), help="folder of cases (default conformance/cases)")
    ap.add_argument("--description", default="")
    ap.add_argument("--weights", help="safetensors / .pth / .ckpt (not needed for --kind preprocess)")
    ap.add_argument("--config", help="model config: preset (vits14, vitb14, vitl14, small) or JSON file")
    ap.add_argument("--weights-path", help="path to the weights, relative to the case folder, stored in case.json "
                    "so that golden runs the case without --weights")
    ap.add_argument("--rgb")
    ap.add_argument("--depth")
    ap.add_argument("--depth-scale", type=float, default=1.0, help="millimetres per depth unit")
    ap.add_argument("--intrinsics")
    ap.add_argument("--image-id", type=int)
    ap.add_argument("--mask")
    ap.add_argument("--bop", help="a BOP scene folder (with --image-id and --inst)")
    ap.add_argument("--inst", type=int, help="object index in the BOP frame (mask_visib/IM_INST.png)")
    ap.add_argument("--crop", type=int, nargs=4, metavar=("X0", "Y0", "W", "H"))
    ap.add_argument("--frame-dir", help="where to write the frame files, relative to the case folder "
                    "(default: the case folder); several cases can share one")
    ap.add_argument("--mask-name", default="mask.png")
    ap.add_argument("--origin", default="", help="where the frame comes from and its licence (recorded)")
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--pairs", type=int, default=2048)
    ap.add_argument("--max-depth", type=float, default=10.0)
    ap.add_argument("--image-size", type=int, help="crop side in pixels (default: the model config's; 224 for "
                    "--kind preprocess)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=16)
    ap.add_argument("--substeps", type=int, default=2)
    ap.add_argument("--order", type=int, default=1, choices=[1, 2])
    ap.add_argument("--hops", type=int, default=3)
    ap.add_argument("--hypotheses", type=int, default=512)
    ap.add_argument("--tol", action="append", default=[], metavar="STAGE=RULE")
    ap.add_argument("--stages", default="", help="comma separated stages to store (default: all of the kind)")
    a = ap.parse_args()

    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    case_dir = os.path.join(a.out, a.name)
    os.makedirs(case_dir, exist_ok=True)
    fr = gather_frame(a)
    frame_dir = os.path.normpath(os.path.join(case_dir, a.frame_dir or "."))
    names = write_frame(fr, frame_dir, a.mask_name)
    rel = os.path.relpath(frame_dir, case_dir)
    frame_files = {k: (v if rel == "." else os.path.join(rel, v)) for k, v in names.items()}
    frame_spec = {"rgb": frame_files["rgb"], "depth": frame_files["depth"], "depth_scale": fr["depth_scale"],
                  "intrinsics": frame_files["intrinsics"], "mask": frame_files["mask"],
                  "sha256": {p: sha256(os.path.join(case_dir, p)) for p in frame_files.values()}}
    provenance = {"made_by": "conformance/make_case.py", "seed": a.seed, "origin": a.origin,
                  "source_files": {k: {"name": os.path.basename(v), "sha256": sha256(v)} for k, v in fr["src"].items()},
                  "crop": fr.get("crop"), "torch": torch.__version__}

    cfg, weights, model = None, None, None
    if a.kind != "preprocess":
        if not a.weights:
            raise SystemExit(f"--kind {a.kind} needs --weights")
        cfg, sd = load_weights(a.weights, a.config)
        model = reference_model(cfg, sd)
        weights = {"sha256": sha256(a.weights), "name": os.path.basename(a.weights)}
        if a.weights_path:
            weights["path"] = a.weights_path
            if sha256(os.path.normpath(os.path.join(case_dir, a.weights_path))) != weights["sha256"]:
                raise SystemExit("--weights-path does not point at the --weights file")
    image_size = a.image_size or (cfg["image_size"] if cfg else 224)
    n = a.points
    tensors, params = preprocess(fr, n, image_size, a.max_depth, rng)
    pts = tensors["preprocess.points"]
    uv = tensors["preprocess.uv"]
    stages = list(PREPROCESS_STAGES)
    if a.kind != "preprocess":
        t = a.pairs
        pairs = draw_pairs(n, t, rng)
        tensors["input.pairs"] = torch.from_numpy(pairs)
        params["n_pairs"] = t
        inputs = {"input.crop": tensors["preprocess.crop"], "input.points": pts, "input.uv": uv,
                  "input.pairs": tensors["input.pairs"]}
        if a.kind == "network":
            inputs["input.x_t"] = torch.from_numpy(rng.standard_normal(size=(t, 6)).astype(np.float32))
            inputs["input.t"] = torch.from_numpy(rng.uniform(0.0, 1000.0, size=t).astype(np.float32))
            tensors["input.x_t"], tensors["input.t"] = inputs["input.x_t"], inputs["input.t"]
            tensors.update(M.run_network(model, inputs, params))
            stages += NETWORK_STAGES
        else:
            noise = torch.from_numpy(rng.standard_normal(size=(t, 6)).astype(np.float32))
            vis = M.run_visual(model, inputs["input.crop"], uv, params)
            pn = M.run_pointnet(model, pts)
            pf = torch.cat([vis["visual.proj"], pn["pointnet.proj"]], dim=1)
            with torch.no_grad():
                pair_feat = M.run_pairs(model, pts, pf, M.roi_scale(pts), inputs["input.pairs"])
                box = M.run_stack(model.box_head, pair_feat)
            if a.order == 1:
                nocs, traj = PL.gm_ode_sample(model, pair_feat, noise, a.steps, a.substeps)
            else:
                nocs, traj = PL.gm_ode_sample_order2(model, pair_feat, noise, a.steps, a.substeps)
            keep, _, _, _ = PL.calibrate(pts.numpy(), pairs, nocs.numpy())
            hyp = PL.draw_hypotheses(int(keep.sum()), a.hops, a.hypotheses, rng)
            res = PL.recover_pose(pts.numpy(), pairs, nocs.numpy(), box.numpy(), hyp)
            tensors["draw.hypotheses"] = torch.from_numpy(hyp)
            tensors.update(tensors_to_np(res))
            params["ransac"] = {"hops": a.hops, "hypotheses": a.hypotheses, "tau0_factor": 0.1,
                                "tau_factor": 0.05, "min_inlier_ratio": 0.1, "tau_grow": 1.5, "min_nocs_dist": 1e-3}
            if a.kind == "pipeline":
                tensors.update({"draw.noise": noise, "box.size": box, "sampler.x": traj, "sampler.nocs": nocs})
                params["sampler"] = {"steps": a.steps, "substeps": a.substeps, "order": a.order, "order2_ca": 0.005}
                stages += list(SAMPLER_TOL) + list(POSE_TOL)
            else:  # pose: the reference's NOCS and sizes become the inputs
                tensors.update({"input.points": pts, "input.nocs": nocs, "input.sizes": box})
                stages = list(POSE_TOL)
                cfg, weights = None, None
    sels = [s for s in a.stages.split(",") if s]
    stages = [s for s in stages if selected(s, sels)]
    tol = {s: default_tolerance(s) for s in stages}
    for spec in a.tol:
        stage, _, rule = spec.partition("=")
        if stage not in tol:
            raise SystemExit(f"--tol {spec}: the case has no stage {stage} (stages: {', '.join(stages)})")
        tol[stage] = parse_rule(rule)
    meta = {"schema_version": 1, "name": a.name,
            "description": a.description or f"{a.kind} case made by make_case.py from {fr['src']['rgb']}",
            "kind": a.kind}
    if cfg is not None:
        meta["model_config"] = cfg
    if weights is not None:
        meta["weights"] = weights
    if a.kind != "pose":
        meta["frame"] = frame_spec
    elif a.weights:
        provenance["nocs_from_weights"] = {"sha256": sha256(a.weights), "name": os.path.basename(a.weights)}
    meta["params"] = params
    meta["tolerances"] = tol
    meta["provenance"] = provenance
    with open(os.path.join(case_dir, "case.json"), "w") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    out = {k: v.detach().contiguous().clone() for k, v in tensors.items()
           if (k.startswith("input.") or k.startswith("draw.") or k in stages)}
    if a.kind == "pose":
        out = {k: v for k, v in out.items() if k in ("input.points", "input.pairs", "input.nocs", "input.sizes",
                                                    "draw.hypotheses") or k in stages}
        if rel == "." :
            for k in ("rgb", "depth", "intrinsics", "mask"):
                os.remove(os.path.join(case_dir, names[k]))
    save_file(out, os.path.join(case_dir, "tensors.safetensors"), metadata={"case": a.name})
    size = sum(os.path.getsize(os.path.join(case_dir, f)) for f in os.listdir(case_dir))
    print(f"wrote {case_dir} ({a.kind}, {len(stages)} stages, {size / 1e3:.0f} kB in the case folder)")


if __name__ == "__main__":
    main()
