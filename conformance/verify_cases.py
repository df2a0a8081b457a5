"""Re-reads every committed case the way the engine does (case.json + tensors.safetensors, weights from
the generator or model.pth), recomputes it with the reference and checks the tolerance rule; plus a few
independent re-derivations (ball query by a plain loop, bilinear sampling by hand, the crop by a plain
loop) so the reference is not only checked against itself.

    cd conformance && PYTHONPATH=. .venv/bin/python verify_cases.py
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np
import torch
from safetensors.torch import load_file

from unipose9d_ref import golden_init
from unipose9d_ref import model as M
from unipose9d_ref import pipeline as PL

HERE = os.path.dirname(os.path.abspath(__file__))
CASES = os.path.join(HERE, "cases")


def load_model(case_dir, meta):
    model = M.UniPose9D(meta["model_config"]).eval()
    w = meta["weights"]
    if "generator" in w:
        golden_init.init_golden_(model, w["base_seed"])
    elif "pth" in w:
        sd = torch.load(os.path.join(case_dir, w["pth"]), map_location="cpu", weights_only=True)
        model.load_state_dict(sd, strict=True)
    else:
        raise ValueError(w)
    return model


def check(name, stage, got, exp, tol):
    if "rot_deg" in tol:
        g, e = got.double().reshape(-1, 3, 3).numpy(), exp.double().reshape(-1, 3, 3).numpy()
        err = max(PL.rotation_angle_deg(a, b) for a, b in zip(g, e))
        return err <= tol["rot_deg"], f"{name:16s} {stage:22s} rot_err {err:.3e} deg <= {tol['rot_deg']}"
    if "atol" in tol:
        err = float((got.detach().double() - exp.double()).abs().max()) if exp.numel() else 0.0
        return err <= tol["atol"], f"{name:16s} {stage:22s} max_abs_err {err:.3e} <= {tol['atol']:.1e}"
    if "exact" in tol:
        ok = torch.equal(got, exp)
        return ok, f"{name:16s} {stage:22s} exact {'ok' if ok else 'MISMATCH'}"
    err = float((got.detach().double() - exp.double()).abs().max()) if exp.numel() else 0.0
    mx = float(exp.abs().max()) if exp.numel() else 0.0
    lim = tol["atol_rel"] * mx
    return err <= lim, f"{name:16s} {stage:22s} max_abs_err {err:.3e} <= {lim:.3e}"


def ball_query_loop(p: np.ndarray, r: float, k: int, rows) -> np.ndarray:
    r2 = np.float32(r) * np.float32(r)
    out = []
    for i in rows:
        found = []
        for j in range(len(p)):
            d = p[j] - p[i]
            d2 = np.float32(d[0] * d[0]) + np.float32(d[1] * d[1])
            d2 = np.float32(d2 + np.float32(d[2] * d[2]))
            if d2 < r2:
                found.append(j)
                if len(found) == k:
                    break
        found += [found[0]] * (k - len(found))
        out.append(found)
    return np.array(out, dtype=np.int64)


def bilinear_by_hand(grid: np.ndarray, gxy: np.ndarray) -> np.ndarray:
    d, gh, gw = grid.shape
    out = np.zeros((len(gxy), d), dtype=np.float64)
    for n, (x, y) in enumerate(gxy.astype(np.float64)):
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        for yy, wy in ((y0, 1 - (y - y0)), (y0 + 1, y - y0)):
            for xx, wx in ((x0, 1 - (x - x0)), (x0 + 1, x - x0)):
                if 0 <= xx < gw and 0 <= yy < gh:
                    out[n] += wx * wy * grid[:, yy, xx]
    return out


def independent_checks(name, meta, t):
    msgs = []
    pts = t["input.points"].numpy()
    rows = list(range(0, len(pts), max(1, len(pts) // 24)))
    for k, (r, kn) in enumerate(zip(meta["model_config"]["pointnet"]["radii"],
                                    meta["model_config"]["pointnet"]["neighbours"])):
        ref = ball_query_loop(pts, r, kn, rows)
        ok = np.array_equal(ref, t[f"pointnet.ball{k}"].numpy()[rows])
        counts = (t[f"pointnet.ball{k}"].numpy() != t[f"pointnet.ball{k}"].numpy()[:, :1]).sum(1) + 1
        msgs.append((ok, f"{name:16s} ball{k} by loop ({len(rows)} rows) {'ok' if ok else 'MISMATCH'}; "
                         f"distinct neighbours min {counts.min()} max {counts.max()} of {kn}"))
    s = bilinear_by_hand(t["dino.refined"].numpy(), t["visual.grid_xy"].numpy())
    err = float(np.abs(s - t["visual.sampled"].numpy()).max())
    lim = 1e-5 * float(np.abs(s).max())
    msgs.append((err <= lim, f"{name:16s} bilinear by hand max_abs_err {err:.3e} (limit {lim:.3e})"))
    return msgs


def crop_by_loop(img, mask, x0, y0, side, size=224):
    """Plain-loop bilinear resize, align_corners=False (src = (dst + 0.5) * side/size - 0.5, clamped at 0)."""
    h, w = mask.shape
    sq = np.zeros((3, side, side))
    for yy in range(side):
        for xx in range(side):
            u, v = x0 + xx, y0 + yy
            if 0 <= u < w and 0 <= v < h and mask[v, u]:
                sq[:, yy, xx] = img[v, u]
    scale = side / size
    out = np.zeros((3, size, size))

    def src(i):
        s = max((i + 0.5) * scale - 0.5, 0.0)
        i0 = min(int(np.floor(s)), side - 1)
        i1 = min(i0 + 1, side - 1)
        return i0, i1, s - i0

    for oy in range(size):
        y0_, y1_, ly = src(oy)
        for ox in range(size):
            x0_, x1_, lx = src(ox)
            out[:, oy, ox] = ((1 - ly) * ((1 - lx) * sq[:, y0_, x0_] + lx * sq[:, y0_, x1_])
                              + ly * ((1 - lx) * sq[:, y1_, x0_] + lx * sq[:, y1_, x1_]))
    mean = np.array([0.485, 0.456, 0.406])[:, None, None]
    std = np.array([0.229, 0.224, 0.225])[:, None, None]
    return (out / 255 - mean) / std


def cubic(x, a):
    x = abs(x)
    if x < 1:
        return ((a + 2) * x - (a + 3)) * x * x + 1
    if x < 2:
        return (((x - 5) * x + 8) * x - 4) * a
    return 0.0


def bicubic_matrix(n_in, n_out, scale_factor):
    """Non-antialiased bicubic, align_corners=False: src = (dst + 0.5)/sf - 0.5, taps clamped, A = -0.75."""
    r = 1.0 / scale_factor
    w = np.zeros((n_out, n_in))
    for i in range(n_out):
        src = r * (i + 0.5) - 0.5
        i0 = int(np.floor(src))
        t = src - i0
        for k in range(-1, 3):
            w[i, min(max(i0 + k, 0), n_in - 1)] += cubic(k - t, -0.75)
    return w


def bicubic_aa_matrix(n_in, n_out):
    """torch's antialiased bicubic (PIL's): A = -0.5, support 2*scale, weights normalized."""
    scale = n_in / n_out
    support = 2.0 * scale if scale >= 1 else 2.0
    inv = 1.0 / scale if scale >= 1 else 1.0
    w = np.zeros((n_out, n_in))
    for i in range(n_out):
        center = scale * (i + 0.5)
        lo = max(int(center - support + 0.5), 0)
        hi = min(int(center + support + 0.5), n_in)
        ws = [cubic((j + lo - center + 0.5) * inv, -0.5) for j in range(hi - lo)]
        w[i, lo:hi] = np.array(ws) / sum(ws)
    return w


def interpolation_checks():
    """The formulas of README "Numerical details" against torch, in f64."""
    import torch.nn.functional as F
    x = torch.randn(1, 4, 37, 37, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    msgs = []
    for gh, gw in [(16, 16), (12, 16), (8, 8), (40, 40)]:
        sf = ((gh + 0.1) / 37, (gw + 0.1) / 37)
        y = F.interpolate(x, scale_factor=sf, mode="bicubic", align_corners=False, antialias=False).numpy()
        y2 = np.einsum("ij,ncjk,lk->ncil", bicubic_matrix(37, gh, sf[0]), x.numpy(), bicubic_matrix(37, gw, sf[1]))
        e1 = float(np.abs(y - y2).max())
        y = F.interpolate(x, size=(gh, gw), mode="bicubic", align_corners=False, antialias=True).numpy()
        y2 = np.einsum("ij,ncjk,lk->ncil", bicubic_aa_matrix(37, gh), x.numpy(), bicubic_aa_matrix(37, gw))
        e2 = float(np.abs(y - y2).max())
        msgs.append((e1 < 1e-12 and e2 < 1e-12,
                     f"{'interp':16s} 37->{gh}x{gw} scale_factor formula err {e1:.1e}, antialias formula err {e2:.1e}"))
    return msgs


def checkpoint_checks():
    """checkpoints/: the Lightning state_dict equals its expected safetensors; hub + LoRA merge equals the
    expected merged backbone; the broken file differs exactly as documented."""
    d = os.path.join(HERE, "checkpoints")
    info = json.load(open(os.path.join(d, "checkpoints.json")))
    msgs = []
    lit = torch.load(os.path.join(d, "tiny_model.ckpt"), map_location="cpu", weights_only=False)
    exp = load_file(os.path.join(d, "tiny_model_expected.safetensors"))
    sd = {k[len("model."):]: v for k, v in lit["state_dict"].items()}
    model = M.UniPose9D(info["model_config"])
    model.load_state_dict(sd, strict=True)
    ok = sd.keys() == exp.keys() and all(torch.equal(sd[k], exp[k]) for k in exp)
    msgs.append((ok, f"{'checkpoints':16s} tiny_model.ckpt == expected, loads strictly: {ok}"))
    hub = torch.load(os.path.join(d, "dinov2_tiny_hub.pth"), map_location="cpu", weights_only=True)
    lora = torch.load(os.path.join(d, "corrEnhance_tiny.ckpt"), map_location="cpu", weights_only=True)["state_dict"]
    exp = load_file(os.path.join(d, "corrEnhance_tiny_expected.safetensors"))
    dim = info["model_config"]["vit"]["embed_dim"]
    depth = info["model_config"]["vit"]["depth"]
    merged = {"visual.backbone." + k: v.clone() for k, v in hub.items() if k != "mask_token"}
    for j, blk in enumerate(range(depth - 4, depth)):
        w = merged[f"visual.backbone.blocks.{blk}.attn.qkv.weight"]
        w[0:dim] += lora[f"w_b_{2 * j:03d}"] @ lora[f"w_a_{2 * j:03d}"]
        w[2 * dim:3 * dim] += lora[f"w_b_{2 * j + 1:03d}"] @ lora[f"w_a_{2 * j + 1:03d}"]
    merged["visual.refine_conv.weight"] = lora["refine_conv.weight"]
    merged["visual.refine_conv.bias"] = lora["refine_conv.bias"]
    err = max(float((merged[k] - exp[k]).abs().max()) for k in exp)
    ok = merged.keys() == exp.keys() and err <= 1e-6
    msgs.append((ok, f"{'checkpoints':16s} hub + LoRA merge vs expected max_abs_err {err:.1e}"))
    broken = torch.load(os.path.join(d, "tiny_broken.pth"), map_location="cpu", weights_only=True)
    b = info["files"]["tiny_broken.pth"]
    ok = (set(sd) - set(broken) == set(b["missing"]) and set(broken) - set(sd) == set(b["unexpected"])
          and [k for k in sd if k in broken and broken[k].shape != sd[k].shape] == list(b["misshaped"]))
    msgs.append((ok, f"{'checkpoints':16s} tiny_broken.pth defects as documented: {ok}"))
    return msgs


def pose_tensors(res):
    out = {}
    for k, v in res.items():
        if k.startswith("_"):
            continue
        out[k] = torch.from_numpy(np.asarray(v, dtype=np.int64 if v.dtype == bool else v.dtype))
    return out


def pipeline_checks(name, d, meta, t):
    """Recompute the pipeline from the case, then once more with the NOCS perturbed by
    N(0, params.robustness_nocs_noise): the RANSAC and pose stages must stay within tolerance (the case
    is not balanced on a RANSAC threshold)."""
    msgs = []
    pts, pairs, hyp = t["input.points"].numpy(), t["input.pairs"].numpy(), t["draw.hypotheses"].numpy()
    if "input.crop" in t:
        model = load_model(d, meta)
        vis = M.run_visual(model, t["input.crop"], t["input.uv"], meta["params"])
        pn = M.run_pointnet(model, t["input.points"])
        pf = torch.cat([vis["visual.proj"], pn["pointnet.proj"]], dim=1)
        with torch.no_grad():
            pair_feat = M.run_pairs(model, t["input.points"], pf, M.roi_scale(t["input.points"]), t["input.pairs"])
            box = M.run_stack(model.box_head, pair_feat)
        order = meta["params"].get("sampler", {}).get("order", 1)
        fn = PL.gm_ode_sample if order == 1 else PL.gm_ode_sample_order2
        nocs, traj = fn(model, pair_feat, t["draw.noise"])
        got = {"box.size": box, "sampler.x": traj, "sampler.nocs": nocs}
        nocs, sizes = nocs.numpy(), box.numpy()
    else:
        got = {}
        nocs, sizes = t["input.nocs"].numpy(), t["input.sizes"].numpy()
    got.update(pose_tensors(PL.recover_pose(pts, pairs, nocs, sizes, hyp)))
    for stage, tol in meta["tolerances"].items():
        msgs.append(check(name, stage, got[stage], t[stage], tol))
    rng = np.random.default_rng(0)
    sd = meta["params"]["robustness_nocs_noise"]
    noisy = nocs + rng.normal(scale=sd, size=nocs.shape).astype(np.float32)
    pert = pose_tensors(PL.recover_pose(pts, pairs, noisy, sizes, hyp))
    for stage in ("ransac.best", "ransac.score", "ransac.inliers", "pose.R", "pose.t", "pose.size"):
        ok, msg = check(name, stage, pert[stage], t[stage], meta["tolerances"][stage])
        msgs.append((ok, msg + f"   (NOCS + N(0, {sd:g}))"))
    return msgs


def sampler_vs_notes():
    """The torch sampler (pipeline.gm_ode_sample) against a plain-Python statement (GMFLOW_MATH) of docs/SAMPLER.md's
    gm_ode_sample (order 1, 16 x 2) on the small golden model, 4 pairs."""
    import importlib.util
    path = os.environ.get("GMFLOW_MATH", "")
    for cand in (path,):
        if os.path.exists(cand):
            break
    else:
        return [(True, f"{'sampler':16s} GMFLOW_MATH not set: skipped")]
    spec = importlib.util.spec_from_file_location("gmflow_math", cand)
    gm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gm)
    from unipose9d_ref import config
    cfg = config.small()
    model = M.UniPose9D(cfg).eval()
    golden_init.init_golden_(model, 4)
    g = torch.Generator().manual_seed(1)
    pf = torch.randn(4, cfg["pair_dim"], generator=g)
    x0 = torch.randn(4, 6, generator=g)
    k, c = cfg["gm_components"], 6
    msgs = []
    for order in (1, 2):
        ours = (PL.gm_ode_sample if order == 1 else PL.gm_ode_sample_order2)(model, pf, x0)[0]
        err = sampler_err(gm, model, pf, x0, ours, k, c, order)
        msgs.append((err <= 1e-4, f"{'sampler':16s} torch GM-ODE order {order} vs notes/gmflow_math.py "
                                  f"max_abs_err {err:.2e}"))
    return msgs


def sampler_err(gm, model, pf, x0, ours, k, c, order):
    err = 0.0
    for p in range(4):
        def net_u(x, t, p=p):
            o = M.run_nocs_head(model, pf[p:p + 1], torch.tensor([x], dtype=torch.float32),
                                torch.tensor([t], dtype=torch.float32))
            return gm.parse_gm_output(o["nocs.raw"][0].double().tolist(), k, c, float(o["nocs.logstd"][0, 0]))
        ref = gm.gm_ode_sample(net_u, x0[p].double().tolist(), 16, 2, order=order)
        err = max(err, float(np.abs(np.array(ref) - ours[p].double().numpy()).max()))
    return err


def main():
    ok_all = True
    torch.set_num_threads(2)
    for ok, msg in interpolation_checks() + checkpoint_checks() + sampler_vs_notes():
        ok_all &= ok
        print(("  " if ok else "!!") + " " + msg)
    for name in sorted(os.listdir(CASES)):
        d = os.path.join(CASES, name)
        if not os.path.exists(os.path.join(d, "case.json")):
            continue  # a shared frame folder (e.g. pace_frame/), not a case
        meta = json.load(open(os.path.join(d, "case.json")))
        if "frame" in meta or meta.get("provenance", {}).get("made_by") == "conformance/make_case.py":
            print(f"   {name:16s} made by make_case.py from recorded frame files (not re-derived here)")
            continue
        t = load_file(os.path.join(d, "tensors.safetensors"))
        results = []
        if meta["kind"] == "network":
            model = load_model(d, meta)
            out = M.run_network(model, t, meta["params"])
            for stage, tol in meta["tolerances"].items():
                results.append(check(name, stage, out[stage], t[stage], tol))
            results += independent_checks(name, meta, t)
        elif meta["kind"] == "pipeline":
            results += pipeline_checks(name, d, meta, t)
        elif meta["kind"] == "preprocess":
            p = meta["params"]
            ref = crop_by_loop(t["input.image"].numpy(), t["input.mask"].numpy(), p["x0"], p["y0"], p["side"])
            err = float(np.abs(ref - t["preprocess.crop"].numpy()[0]).max())
            results.append((err <= 1e-5, f"{name:16s} crop by loop max_abs_err {err:.3e}"))
        else:
            continue
        for ok, msg in results:
            ok_all &= ok
            print(("  " if ok else "!!") + " " + msg)
    print("ALL OK" if ok_all else "FAILURES")
    sys.exit(0 if ok_all else 1)


if __name__ == "__main__":
    main()
