"""PyTorch CPU timings of the network stages (issue 3's candle-vs-torch benchmark), 2 threads, f32,
golden ViT-S/14 weights, the same inputs as the `vits14_224` case but T = 2048 pairs. Prints JSON:
ms per stage (median and min over the repeats).

    cd conformance && PYTHONPATH=. .venv/bin/python bench_torch.py [--repeats 20] [--threads 2]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np
import torch

from unipose9d_ref import config, golden_init
from unipose9d_ref import model as M
from unipose9d_ref import pipeline as PL
from unipose9d_ref.scene import make_frame

import dump_cases  # noqa: E402  (inputs are built exactly like the golden cases)


def timeit(fn, repeats: int, warmup: int = 3):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return {"median_ms": round(statistics.median(ts), 3), "min_ms": round(min(ts), 3), "repeats": repeats}


@torch.inference_mode()
def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--pipeline-repeats", type=int, default=3, help="repeats of the issue-4 pipeline stages "
                    "(0 = skip them)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = config.vits14()
    model = M.UniPose9D(cfg).eval()
    golden_init.init_golden_(model, 1)
    frame = make_frame(101)
    n, t = 1024, 2048
    inp, params = dump_cases.network_inputs(frame, n, t, 102, (224, 224))
    crop, pts, uv = inp["input.crop"], inp["input.points"], inp["input.uv"]
    pairs, x_t, tt = inp["input.pairs"], inp["input.x_t"], inp["input.t"]
    bb = model.visual.backbone
    vis = M.run_visual(model, crop, uv, params)
    pn = M.run_pointnet(model, pts)
    pf = torch.cat([vis["visual.proj"], pn["pointnet.proj"]], dim=1)
    r = M.roi_scale(pts)
    pair_feat = M.run_pairs(model, pts, pf, r, pairs)

    def visual_rest():
        g = vis["dino.patch_tokens"].transpose(0, 1).reshape(-1, 16, 16)
        ref = model.visual.refine_conv(g[None])[0]
        s = M.bilinear_sample(ref, vis["visual.grid_xy"])
        return model.visual.proj(s)

    def ball_query_only():
        for rr, kk in zip(model.pointnet.radii_m, model.pointnet.neighbours):
            M.ball_query(pts, rr, kk)

    stages = {
        "dinov2_s14_224": lambda: bb(crop),
        "visual_refine_sample_proj": visual_rest,
        "pointnet_n1024": lambda: M.run_pointnet(model, pts),
        "pointnet_ball_query_only": ball_query_only,
        "pair_encoder_t2048": lambda: M.run_pairs(model, pts, pf, r, pairs),
        "box_head_t2048": lambda: M.run_stack(model.box_head, pair_feat),
        "nocs_head_t2048": lambda: M.run_nocs_head(model, pair_feat, x_t, tt),
    }
    pipe = {}
    if args.pipeline_repeats > 0:
        noise = torch.randn(t, 6, generator=torch.Generator().manual_seed(0))
        nocs, _ = PL.gm_ode_sample(model, pair_feat, noise)
        box = M.run_stack(model.box_head, pair_feat)
        pts_np, pairs_np = pts.numpy(), pairs.numpy()
        keep, _, _, _ = PL.calibrate(pts_np, pairs_np, nocs.numpy())
        hyp = PL.draw_hypotheses(int(keep.sum()), 3, 512, np.random.default_rng(0))

        def end_to_end():
            v = M.run_visual(model, crop, uv, params)
            g = M.run_pointnet(model, pts)
            f = torch.cat([v["visual.proj"], g["pointnet.proj"]], dim=1)
            pfe = M.run_pairs(model, pts, f, M.roi_scale(pts), pairs)
            b = M.run_stack(model.box_head, pfe)
            x, _ = PL.gm_ode_sample(model, pfe, noise)
            return PL.recover_pose(pts_np, pairs_np, x.numpy(), b.numpy(), hyp)

        pipe = {
            "sampler_16x2_t2048": lambda: PL.gm_ode_sample(model, pair_feat, noise),
            "pose_recovery_t2048_numpy_f64": lambda: PL.recover_pose(pts_np, pairs_np, nocs.numpy(), box.numpy(), hyp),
            "end_to_end_per_object": end_to_end,
        }
    out = {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "note": "f32, golden ViT-S/14 weights, inputs of the vits14_224 case with T = 2048; "
                "pointnet_n1024 includes the ball query (torch.sort over N x N); sampler = 16 NOCS-head evaluations "
                "at T = 2048 (no linear split) + GM updates; pose recovery = calibration + 3-hop RANSAC "
                "(H = 512, batched numpy f64) + final Kabsch; end_to_end = all of it for one object",
        "stages": {k: timeit(f, args.repeats) for k, f in stages.items()},
    }
    out["stages"].update({k: timeit(f, args.pipeline_repeats, warmup=1) for k, f in pipe.items()})
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
