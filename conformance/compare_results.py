#!/usr/bin/env python3
"""Per-object differences between two `unipose9d batch` result files of the same dataset (e.g. the
f32 and the bf16 tier): records are joined on (scene_id, im_id, inst_id); for each object present
with a pose in both, the rotation angle between the two estimates (degrees, no symmetry: an upper
bound), the distance between the translations (mm) and the relative box-size difference.

    conformance/.venv/bin/python conformance/compare_results.py f32.jsonl bf16.jsonl [--json]

Only the standard library and numpy.
"""
import argparse
import json
import math
import sys

import numpy as np


def load(path):
    out = {}
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            r = json.loads(line)
            if "rotation" in r:
                out[(str(r.get("scene_id")), r.get("im_id"), r.get("inst_id"))] = r
    return out


def angle_deg(a, b):
    c = (np.trace(np.asarray(a).T @ np.asarray(b)) - 1.0) / 2.0
    s = np.linalg.norm(np.asarray(a).T @ np.asarray(b) - np.asarray(b).T @ np.asarray(a)) / (2 * math.sqrt(2))
    return math.degrees(math.atan2(s, c))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    a, b = load(args.a), load(args.b)
    keys = sorted(set(a) & set(b), key=str)
    if not keys:
        sys.exit("no object with a pose in both files")
    rot = np.array([angle_deg(a[k]["rotation"], b[k]["rotation"]) for k in keys])
    tr = np.array([np.linalg.norm(np.subtract(a[k]["translation"], b[k]["translation"])) * 1e3 for k in keys])
    sz = np.array([np.linalg.norm(np.subtract(a[k]["size"], b[k]["size"])) / np.linalg.norm(a[k]["size"])
                   for k in keys])
    rep = dict(objects=len(keys), only_in_a=len(set(a) - set(b)), only_in_b=len(set(b) - set(a)),
               rotation_deg=dict(median=float(np.median(rot)), p90=float(np.percentile(rot, 90)),
                                 max=float(rot.max()), share_within_1deg=float((rot <= 1.0).mean()),
                                 share_over_10deg=float((rot > 10.0).mean())),
               translation_mm=dict(median=float(np.median(tr)), p90=float(np.percentile(tr, 90)),
                                   max=float(tr.max()), share_within_1mm=float((tr <= 1.0).mean())),
               size_rel=dict(median=float(np.median(sz)), p90=float(np.percentile(sz, 90))))
    if args.json:
        print(json.dumps(rep, indent=1))
        return
    r, t = rep["rotation_deg"], rep["translation_mm"]
    print(f"{len(keys)} objects in both ({rep['only_in_a']} only in {args.a}, {rep['only_in_b']} only in {args.b})")
    print(f"rotation difference: median {r['median']:.3f} deg, p90 {r['p90']:.3f}, max {r['max']:.1f}; "
          f"{100 * r['share_within_1deg']:.1f} % within 1 deg, {100 * r['share_over_10deg']:.1f} % over 10 deg")
    print(f"translation difference: median {t['median']:.3f} mm, p90 {t['p90']:.3f}, max {t['max']:.1f}; "
          f"{100 * t['share_within_1mm']:.1f} % within 1 mm")
    print(f"box size: median relative difference {rep['size_rel']['median']:.4f}")


if __name__ == "__main__":
    main()
