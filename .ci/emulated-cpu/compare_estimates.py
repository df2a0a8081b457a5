#!/usr/bin/env python3
"""Compares `unipose9d estimate` JSON files object by object (docs/EMULATED-CPUS.md).

    compare_estimates.py BASE.json OTHER.json [OTHER.json ...]

For each OTHER file: whether its objects equal BASE's exactly once the timings and the mask's path
are left out (`estimate.timings`, `mask`; the f32 kernels of every ISA must agree to the bit), else each object's
rotation difference (degrees, from the unit quaternions: 4·atan2(|q1 − q2|, |q1 + q2|) with the
sign of q2 chosen nearer q1), translation difference (mm) and largest box-size difference (mm). Plain
Python, no dependencies.
"""

import json
import math
import sys


def objects(path):
    doc = json.load(open(path))
    out = []
    for obj in doc["objects"]:
        obj.pop("mask", None)  # the input's path as given on the command line
        est = obj.get("estimate")
        if isinstance(est, dict):
            est.pop("timings", None)
        out.append(obj)
    return doc.get("kernels", {}), out


def pose(obj):
    transform = obj.get("camera_from_object") or {}
    return obj.get("quaternion_wxyz"), transform.get("translation"), transform.get("size")


def rotation_deg(q1, q2):
    if sum(a * b for a, b in zip(q1, q2)) < 0:
        q2 = [-v for v in q2]
    d = math.sqrt(sum((a - b) ** 2 for a, b in zip(q1, q2)))
    s = math.sqrt(sum((a + b) ** 2 for a, b in zip(q1, q2)))
    return math.degrees(4.0 * math.atan2(d, s))


def main(argv):
    if len(argv) < 3:
        print(__doc__.strip())
        return 2
    base_kernels, base = objects(argv[1])
    print(f"base {argv[1]}: {base_kernels}")
    for path in argv[2:]:
        kernels, other = objects(path)
        if other == base:
            print(f"{path}: {kernels}: identical to the base (timings and mask path aside)")
            continue
        print(f"{path}: {kernels}: differs")
        for i, (a, b) in enumerate(zip(base, other)):
            qa, ta, sa = pose(a)
            qb, tb, sb = pose(b)
            if None in (qa, ta, sa, qb, tb, sb):
                print(f"  object {i}: ok={a.get('ok')} / {b.get('ok')}")
                continue
            rot = rotation_deg(qa, qb)
            trans = 1e3 * math.dist(ta, tb)
            size = 1e3 * max(abs(x - y) for x, y in zip(sa, sb))
            print(f"  object {i}: rotation {rot:.3f} deg, translation {trans:.3f} mm, size {size:.3f} mm")
        if len(base) != len(other):
            print(f"  object count {len(base)} vs {len(other)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
