#!/usr/bin/env python3
"""Per-category distribution of the rotation error of `unipose9d batch` records against a synthetic
dataset's `scene_gt_9d.json`, for categories whose ground truth declares no symmetry (e.g. box,
mug, chair): the share of views with errors in 140–180° (front/back flips) and in 0–15°. Only the
standard library.

    python3 conformance/rotation_errors.py results.jsonl DATASET [--min-visib 0.15] [--json]
"""
import argparse
import json
import math
from collections import defaultdict
from pathlib import Path


def angle(a, b):
    # a, b row-major 3x3; angle of a^T b
    m = [[sum(a[3 * k + i] * b[3 * k + j] for k in range(3)) for j in range(3)] for i in range(3)]
    c = (m[0][0] + m[1][1] + m[2][2] - 1) / 2
    s = math.sqrt((m[2][1] - m[1][2]) ** 2 + (m[0][2] - m[2][0]) ** 2 + (m[1][0] - m[0][1]) ** 2) / 2
    return math.degrees(math.atan2(s, c))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("results")
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--min-visib", type=float, default=0.15)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    gt, info = {}, {}
    for sd in sorted(p for p in a.dataset.iterdir() if p.is_dir()):
        g = json.loads((sd / "scene_gt_9d.json").read_text())
        inf = json.loads((sd / "scene_gt_info.json").read_text())
        for im, objs in g.items():
            for k, o in enumerate(objs):
                gt[(str(int(sd.name)), int(im), k)] = o
                info[(str(int(sd.name)), int(im), k)] = inf[im][k]
    errs = defaultdict(list)
    for line in open(a.results):
        r = json.loads(line)
        key = (str(r.get("scene_id")), r.get("im_id"), r.get("inst_id"))
        o = gt.get(key)
        if o is None or o.get("symmetry", "none") != "none" or info[key].get("visib_fract", 1) < a.min_visib:
            continue
        if "rotation" not in r:
            errs[o["category"]].append(180.0)  # a failed object counts as wrong
            continue
        rot = [x for row in r["rotation"] for x in row]
        errs[o["category"]].append(angle(o["cam_R_m2c"], rot))
    rep = {c: dict(views=len(e), flips_140_180=sum(x >= 140 for x in e) / len(e),
                   within_15=sum(x <= 15 for x in e) / len(e)) for c, e in sorted(errs.items())}
    if a.json:
        print(json.dumps(rep, indent=1))
        return
    print("| category | views | 140–180° (flips) | ≤ 15° |")
    print("| --- | ---: | ---: | ---: |")
    for c, v in rep.items():
        print(f"| {c} | {v['views']} | {100 * v['flips_140_180']:.1f} % | {100 * v['within_15']:.1f} % |")


if __name__ == "__main__":
    main()
