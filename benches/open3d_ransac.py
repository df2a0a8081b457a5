#!/usr/bin/env python3
"""Open3D comparison for benches/ransac.rs (issue 2): time per RANSAC hypothesis on the same
correspondences with the same hypothesis count, one core.

Steps (all in this one run):
1. `cargo run --release --example make_pairs -- DIR 2048` writes the benchmark's pairs (seed 7,
   T = 2048, 30% outliers, 2% noise: the data `benches/ransac.rs` solves).
2. `RAYON_NUM_THREADS=1 cargo bench --bench ransac -- solve/` times our 3-hop solve
   (calibration + 3 x 512 hypotheses + final Kabsch); read from criterion's estimates.json.
3. CONVENTIONS §8 calibration in numpy (per-pair gamma, scaled NOCS; same drop rule), flattened to 2T
   correspondences (scaled NOCS -> observed point), then Open3D's
   `registration_ransac_based_on_correspondence` with ransac_n = 4 (the 4 correspondences of our
   minimal sample), 512 iterations per hop at our three hop thresholds (tau0 = 0.1 max size, then
   0.05 max size twice, as our solver does on this data), confidence 1.0 (no early exit),
   point-to-point without scaling, no checkers, OMP_NUM_THREADS=1.
Per-hypothesis time = total / (3 x 512) for both; ratio = Open3D / ours.

    python3 benches/open3d_ransac.py [--skip-cargo]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HOPS, H = 3, 512


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-cargo", action="store_true", help="reuse the last criterion result")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    import open3d as o3d

    d = tempfile.mkdtemp()
    subprocess.run(["cargo", "run", "-q", "--release", "--example", "make_pairs", "--", d, "2048"],
                   cwd=ROOT, check=True)
    if not args.skip_cargo:
        env = dict(os.environ, RAYON_NUM_THREADS="1")
        subprocess.run(["cargo", "bench", "--bench", "ransac", "--", "solve/"], cwd=ROOT, env=env,
                       check=True)
    est = os.path.join(ROOT, "target", "criterion", "solve", "3hop_T2048_H512", "new",
                       "estimates.json")
    with open(est) as f:
        ours_s = json.load(f)["mean"]["point_estimate"] * 1e-9

    with open(os.path.join(d, "pairs.json")) as f:
        pairs = json.load(f)
    p1, p2 = np.array(pairs["points_1"]), np.array(pairs["points_2"])
    x1, x2 = np.array(pairs["nocs_1"]), np.array(pairs["nocs_2"])
    sizes = np.array(pairs["sizes"])
    dx = np.linalg.norm(x2 - x1, axis=1)
    keep = dx >= 1e-3
    gamma = np.linalg.norm(p2 - p1, axis=1)[keep] / dx[keep]
    src = np.concatenate([gamma[:, None] * x1[keep], gamma[:, None] * x2[keep]])
    dst = np.concatenate([p1[keep], p2[keep]])
    n = len(src)
    longest = np.sort(np.abs(sizes[keep]).max(axis=1))[(keep.sum() - 1) // 2]
    taus = [0.1 * longest, 0.05 * longest, 0.05 * longest]

    pc_s = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pc_d = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst))
    corres = o3d.utility.Vector2iVector(np.stack([np.arange(n), np.arange(n)], axis=1))
    est_m = o3d.pipelines.registration.TransformationEstimationPointToPoint(False)
    crit = o3d.pipelines.registration.RANSACConvergenceCriteria(H, 1.0)
    best = float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for tau in taus:
            res = o3d.pipelines.registration.registration_ransac_based_on_correspondence(
                pc_s, pc_d, corres, tau, est_m, 4, [], crit)
        best = min(best, time.perf_counter() - t0)
    o3d_per_h = best / (HOPS * H)
    ours_per_h = ours_s / (HOPS * H)
    print(json.dumps({
        "correspondences": int(n),
        "hypotheses": HOPS * H,
        "open3d_version": o3d.__version__,
        "open3d_total_ms": best * 1e3,
        "open3d_us_per_hypothesis": o3d_per_h * 1e6,
        "open3d_last_fitness": res.fitness,
        "ours_solve_ms": ours_s * 1e3,
        "ours_us_per_hypothesis": ours_per_h * 1e6,
        "ratio_open3d_over_ours": o3d_per_h / ours_per_h,
    }, indent=2))


if __name__ == "__main__":
    sys.exit(main())
