#!/usr/bin/env python3
"""Accuracy and time of the shipped model against the estimator settings (issue 5: pairs T,
sampler steps, RANSAC hops), measured by the Rust engine on a held-out synthetic set.

Each setting runs `unipose9d batch` with an EstimatorConfig JSON (the engine's defaults with one field
changed) and scores it with `unipose9d eval --protocol accuracy`; the table (Markdown) goes to
stdout and every report to OUT/<setting>/.

    cargo build --release --features cli
    target/release/unipose9d synth --out /tmp/heldout --scenes 40 --views 2 --seed 9000
    python3 conformance/sweep.py --dataset /tmp/heldout --weights weights/unipose9d.safetensors \
        --out /tmp/sweep

Needs only the Python standard library.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

SWEEPS = {
    "pairs": ("num_pairs", [256, 512, 1024, 2048, 4096]),
    "steps": ("sampler.num_steps", [4, 8, 16]),
    "hops": ("ransac.hops", [1, 3, 5]),
}


def set_path(cfg: dict, dotted: str, value):
    d = cfg
    keys = dotted.split(".")
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = value


def run(binary: str, dataset: Path, weights: Path, out: Path, cfg: dict, threads: int, min_visib: float) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(cfg, indent=1))
    res = out / "results.jsonl"
    if res.exists():
        res.unlink()
    t0 = time.time()
    subprocess.run([binary, "batch", "--dataset", str(dataset), "--out", str(res), "--weights", str(weights),
                    "--config", str(out / "config.json"), "--threads", str(threads), "--quiet"], check=True)
    wall = time.time() - t0
    subprocess.run([binary, "eval", "--results", str(res), "--dataset", str(dataset), "--protocol", "accuracy",
                    "--out", str(out / "eval"), "--no-plots", "--min-visib", str(min_visib)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rep = json.loads((out / "eval" / "report.json").read_text())
    n = rep["all"]["n_gt"]
    recs = [json.loads(l) for l in res.read_text().splitlines() if l.strip()]
    per_obj = [r["timings_ms"]["total"] for r in recs if r.get("timings_ms")]
    rep["wall_s"] = wall
    rep["ms_per_object"] = 1000.0 * wall / max(n, 1)
    rep["median_total_ms"] = sorted(per_obj)[len(per_obj) // 2] if per_obj else float("nan")
    return rep


def row(name: str, rep: dict) -> str:
    a = rep["all"]
    return (f"| {name} | {a['median_deg']:.2f} | {a['median_cm']:.2f} | {100 * a['iou25']:.1f} | "
            f"{100 * a['iou50']:.1f} | {100 * a['acc_5deg_2cm']:.1f} | {100 * a['acc_10deg_5cm']:.1f} | "
            f"{rep['ms_per_object']:.0f} |")


HEAD = ("| setting | Med° | Med cm | IoU25 | IoU50 | 5°2cm | 10°5cm | ms/object (batch wall) |\n"
        "|---|---|---|---|---|---|---|---|")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--weights", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--binary", default="target/release/unipose9d")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--min-visib", type=float, default=0.15, help="eval --min-visib (as in weights/README.md)")
    ap.add_argument("--only", choices=list(SWEEPS), action="append", help="run only these sweeps")
    args = ap.parse_args()
    base: dict = {}  # EstimatorConfig fields left out take the engine's defaults (the paper preset)
    print(HEAD)
    for sweep, (path, values) in SWEEPS.items():
        if args.only and sweep not in args.only:
            continue
        for v in values:
            cfg = json.loads(json.dumps(base))
            set_path(cfg, path, v)
            name = f"{sweep}={v}"
            rep = run(args.binary, args.dataset, args.weights, args.out / name.replace("=", "_"), cfg, args.threads, args.min_visib)
            print(row(name, rep), flush=True)


if __name__ == "__main__":
    main()
