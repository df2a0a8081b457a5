#!/usr/bin/env python3
"""Checks that train.py's checkpoints resume exactly: N steps in one sitting against N/2 + resume N/2
(the second sitting a new process), bit for bit on every weight and optimizer moment.

    conformance/.venv/bin/python conformance/check_resume.py --data DIR [--steps 12] [--bf16]
"""
import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

here = Path(__file__).resolve().parent
ap = argparse.ArgumentParser()
ap.add_argument("--data", required=True)
ap.add_argument("--steps", type=int, default=12)
ap.add_argument("--bf16", action="store_true")
ap.add_argument("--max-images", type=int, default=8)
a = ap.parse_args()
with tempfile.TemporaryDirectory() as d:
    common = [sys.executable, str(here / "train.py"), "--data", a.data, "--steps", str(a.steps), "--warmup", "4",
              "--batch", "2", "--points", "256", "--pairs", "64", "--max-images", str(a.max_images),
              "--cache", f"{d}/cache", "--log-every", "1"] + (["--bf16"] if a.bf16 else [])
    subprocess.run(common + ["--out", f"{d}/one"], check=True, stdout=subprocess.DEVNULL)
    # The same run in two processes: a sitting capped at half the steps, then --resume.
    subprocess.run(common + ["--out", f"{d}/two", "--run-steps", str(a.steps // 2)], check=True,
                   stdout=subprocess.DEVNULL)
    subprocess.run(common + ["--out", f"{d}/two", "--resume"], check=True, stdout=subprocess.DEVNULL)
    one = torch.load(f"{d}/one.ckpt", weights_only=False)
    two = torch.load(f"{d}/two.ckpt", weights_only=False)
    bad = [k for k in one["model"] if not torch.equal(one["model"][k], two["model"][k])]
    for k, st in one["opt"]["state"].items():
        for n in ("exp_avg", "exp_avg_sq"):
            if not torch.equal(st[n], two["opt"]["state"][k][n]):
                bad.append(f"opt[{k}].{n}")
    print(f"steps {one['step']} vs {two['step']} in {len(two['runs'])} sittings; log rows {len(one['log'])} vs "
          f"{len(two['log'])}; differing tensors: {bad[:5] or 'none'}")
    same_log = [{k: v for k, v in r.items() if k not in ("t", "sitting")} for r in one["log"]] == \
        [{k: v for k, v in r.items() if k not in ("t", "sitting")} for r in two["log"]]
    print(f"loss log identical: {same_log}")
    sys.exit(0 if not bad and same_log and len(two["runs"]) == 2 else 1)
