"""Side-by-side CPU timings of the engine and the PyTorch reference, in one run, and
docs/PERFORMANCE.md regenerated from them.

For each thread count (default 1 and 2), in this order:
  1. torch f32 (each torch mode): the reference network's stages and the GM-ODE sampler (golden
     ViT-S/14 weights, the inputs of the vits14_224 case with T = 2048 pairs);
  2. torch bf16 autocast (`torch.autocast("cpu", torch.bfloat16)`) on the same calls (each mode);
  3. `unipose9d bench --json` (f32, then bf16; a precision the engine refuses is reported as such).
The reference's numpy RANSAC is timed once per thread count and reported apart: it is not a peer
of the engine's pose recovery, and not a network stage.

    cd conformance && PYTHONPATH=. .venv/bin/python bench_side_by_side.py \
        --engine ../target/release/unipose9d [--threads 1,2] [--repeats 5] [--rounds 3] \
        [--torch-modes eager,compile] [--f32-only] [--out ../docs/PERFORMANCE.md]

Torch runs in each of `--torch-modes` (default both): eager, and `compile` = `torch.compile`
(inductor, default options) on the reference's stage functions and the backbone, compiled in
untimed warm-up calls; each torch cell is the faster mode's (marked ᶜ when compiled), so the peer
is torch at its best without changing its code. `--f32-only` skips both bf16 columns (for a CPU
without bf16 instructions, where torch's autocast and the engine's bf16 tier are slow or f32
fallbacks).

Run it on a quiet machine (nothing else using the cores); ratios are engine / torch time, < 1
means the engine is faster. On a shared host whose speed drifts from minute to minute, pass
`--rounds R`: the whole sequence above (every thread count, all four measurements) runs R times
back to back and each cell is the median of its R round medians, so a slow spell of the host falls
on every column instead of on one. Each thread count's header gives the range of the engine's
register-only FMA peak over the rounds: it moves only when the host takes CPU time away, so a wide
range marks a disturbed run (parallel cells suffer most: a fork-join waits for its slowest thread).
Where the cores are now and then shared with another tenant (slow spells of about a second), pass
`--statistic min` as well: each cell is then the best time over every repeat of every round, for
the engine and torch alike (every torch stage runs the engine's repeat count), which such spells
only lengthen. `--from-json FILE --statistic min|median` renders a saved run either way.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np
import torch

from unipose9d_ref import config, golden_init
from unipose9d_ref import model as M
from unipose9d_ref import pipeline as PL
from unipose9d_ref.scene import make_frame

import dump_cases  # noqa: E402  (inputs are built exactly like the golden cases)
from perf_table import (STAGES, STATISTICS, best_of_modes, engine_row, fmt,  # noqa: E402
                        per_object, ratio, render, write_markdown)

COMPILED_FUNCTIONS = ("run_visual", "run_pointnet", "run_pairs", "run_nocs_head", "run_stack")


def timeit(fn, repeats: int, warmup: int = 1):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return {"ms_median": statistics.median(ts), "ms_min": min(ts)}


# The reference's stage functions as imported, so that the compiled mode (`--torch-modes`) can wrap
# fresh copies for every measurement (and an eager measurement after a compiled one runs them
# unwrapped).
EAGER = {name: getattr(M, name) for name in COMPILED_FUNCTIONS}


def use_torch_compile(compiled: bool):
    """Route the reference's stage functions (and so the sampler, which calls
    `M.run_nocs_head`) through `torch.compile` (inductor, default options; the compile caches
    reset first, so every thread count and precision compiles for itself) or back to eager."""
    if compiled:
        torch._dynamo.reset()
    for name, fn in EAGER.items():
        setattr(M, name, torch.compile(fn) if compiled else fn)


@torch.inference_mode()
def torch_stages(threads: int, repeats: int, bf16: bool, compiled: bool = False,
                 ransac: bool = True) -> dict:
    torch.set_num_threads(threads)
    cfg = config.vits14()
    model = M.UniPose9D(cfg).eval()
    golden_init.init_golden_(model, 1)
    frame = make_frame(101)
    n, t = 1024, 2048
    inp, params = dump_cases.network_inputs(frame, n, t, 102, (224, 224))
    crop, pts, uv = inp["input.crop"], inp["input.points"], inp["input.uv"]
    pairs, x_t, tt = inp["input.pairs"], inp["input.x_t"], inp["input.t"]
    noise = torch.randn(t, 6, generator=torch.Generator().manual_seed(0))
    ctx = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if bf16 else contextlib.nullcontext
    with ctx():
        vis = M.run_visual(model, crop, uv, params)
        pn = M.run_pointnet(model, pts)
        pf = torch.cat([vis["visual.proj"], pn["pointnet.proj"]], dim=1)
        r = M.roi_scale(pts)
        pair_feat = M.run_pairs(model, pts, pf, r, pairs)

    use_torch_compile(compiled)
    backbone = torch.compile(model.visual.backbone) if compiled else model.visual.backbone

    def network_sampler():
        v = M.run_visual(model, crop, uv, params)
        g = M.run_pointnet(model, pts)
        f = torch.cat([v["visual.proj"], g["pointnet.proj"]], dim=1)
        pfe = M.run_pairs(model, pts, f, M.roi_scale(pts), pairs)
        b = M.run_stack(model.box_head, pfe)
        x, _ = PL.gm_ode_sample(model, pfe, noise)
        return x, b

    fns = {
        "dinov2": lambda: backbone(crop),
        "visual": lambda: M.run_visual(model, crop, uv, params),
        "pointnet": lambda: M.run_pointnet(model, pts),
        "pair_encoder": lambda: M.run_pairs(model, pts, pf, r, pairs),
        "box_head": lambda: M.run_stack(model.box_head, pair_feat),
        "nocs_eval": lambda: M.run_nocs_head(model, pair_feat, x_t, tt),
        "sampler": lambda: PL.gm_ode_sample(model, pair_feat, noise),
        "network_sampler": network_sampler,
    }
    out = {}
    try:
        with ctx():
            for k, f in fns.items():
                # Every stage gets the engine's repeat count (so a best-of statistic compares
                # as many tries on both sides). Compiled: the first calls compile (untimed), one
                # more settles the caches.
                out[k] = timeit(f, repeats, warmup=2 if compiled else 1)
    finally:
        use_torch_compile(False)  # the RANSAC inputs below, and any later eager call, run eager
    if not bf16 and ransac:  # numpy, so the same in every torch mode: timed in one of them
        nocs, _ = PL.gm_ode_sample(model, pair_feat, noise)
        box = M.run_stack(model.box_head, pair_feat)
        pts_np, pairs_np = pts.numpy(), pairs.numpy()
        keep, _, _, _ = PL.calibrate(pts_np, pairs_np, nocs.numpy())
        hyp = PL.draw_hypotheses(int(keep.sum()), 3, 512, np.random.default_rng(0))
        out["numpy_ransac"] = timeit(
            lambda: PL.recover_pose(pts_np, pairs_np, nocs.numpy(), box.numpy(), hyp), repeats)
    return out


def engine_bench(engine: str, threads: int, repeats: int, precision: str, objects: str) -> dict:
    cmd = [engine, "bench", "--json", "--threads", str(threads), "--repeats", str(repeats),
           "--precision", precision, "--objects", objects]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=os.path.dirname(os.path.abspath(__file__)) + "/..")
    if p.returncode != 0:
        lines = p.stderr.strip().splitlines()
        # anyhow prints "Error: …" then its causes; keep those, not a backtrace.
        keep, causes = [], False
        for ln in lines:
            if ln.startswith("Error:"):
                keep.append(ln)
            elif ln.startswith("Caused by:"):
                causes = True
            elif causes and ln.startswith("    ") and ln.strip():
                keep.append(ln.strip())
            elif causes:
                break
        return {"error": ": ".join(keep) or (lines or ["exit %d" % p.returncode])[-1]}
    return json.loads(p.stdout)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--engine", default="../target/release/unipose9d")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--objects", default="1,4,16")
    ap.add_argument("--rounds", type=int, default=1,
                    help="repeat the whole interleaved sequence this many times; cells are medians over rounds")
    ap.add_argument("--torch-modes", default="eager,compile",
                    help="how torch runs, comma separated: eager, compile (torch.compile, inductor); "
                         "with both, each torch cell is the faster mode's")
    ap.add_argument("--f32-only", action="store_true",
                    help="skip torch bf16 autocast and the engine's bf16 tier (for a CPU without "
                         "bf16 instructions, where both are slow fallbacks)")
    ap.add_argument("--statistic", choices=sorted(STATISTICS), default=None,
                    help="what a cell reports: median (the median over rounds of each round's "
                         "median; the default) or min (the best time over every repeat of every "
                         "round, for a host whose cores are sometimes shared); with --from-json, "
                         "default: the file's")
    ap.add_argument("--out", default="../docs/PERFORMANCE.md")
    ap.add_argument("--json-out", default=None, help="also write every raw number here")
    ap.add_argument("--from-json", default=None, help="only rewrite --out from a --json-out file "
                    "(re-asking the engine why a refused precision was refused)")
    args = ap.parse_args()
    args.engine = os.path.abspath(args.engine)
    if args.from_json:
        with open(args.from_json) as f:
            saved = json.load(f)
        for run in saved["runs"]:
            for prec in ("f32", "bf16"):
                # A column skipped on purpose (`--f32-only`) is not a refusal to re-ask about.
                if run[f"engine_{prec}"].get("error") not in (None, "--f32-only"):
                    run[f"engine_{prec}"] = engine_bench(args.engine, run["threads"], 1, prec, "1")
                    if "error" not in run[f"engine_{prec}"]:
                        sys.exit(f"engine {prec} runs now: measure again instead of re-rendering")
        render(saved, args.out, args.statistic)
        return
    threads = [int(x) for x in args.threads.split(",")]
    modes = [m.strip() for m in args.torch_modes.split(",") if m.strip()]
    if not modes or any(m not in ("eager", "compile") for m in modes):
        sys.exit(f"--torch-modes: expected eager and/or compile, got {args.torch_modes!r}")
    n_rounds = max(1, args.rounds)
    rounds = {th: [] for th in threads}
    commit = git_commit()  # the checkout as the run starts
    for rnd in range(n_rounds):
        for th in threads:
            tag = f"[round {rnd + 1}/{n_rounds}, {th} threads]"
            tf, tb = {}, {}
            for m in modes:
                print(f"{tag} torch f32 ({m})", file=sys.stderr)
                tf[m] = torch_stages(th, args.repeats, bf16=False, compiled=m == "compile",
                                     ransac=m == modes[0])
            for m in modes if not args.f32_only else []:
                print(f"{tag} torch bf16 autocast ({m})", file=sys.stderr)
                tb[m] = torch_stages(th, args.repeats, bf16=True, compiled=m == "compile")
            print(f"{tag} engine f32", file=sys.stderr)
            ef = engine_bench(args.engine, th, args.repeats, "f32", args.objects)
            if args.f32_only:
                eb = {"error": "--f32-only"}
            else:
                print(f"{tag} engine bf16", file=sys.stderr)
                eb = engine_bench(args.engine, th, args.repeats, "bf16", args.objects)
            rounds[th].append({"torch_f32": tf, "torch_bf16": tb, "engine_f32": ef, "engine_bf16": eb})
    # The engine's name, ISA and bf16 kernel are the same in every report; the last one's.
    meta = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {os.cpu_count()} logical CPUs",
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "engine": ef.get("engine", "?"),
        "commit": commit,
        "isa": ef.get("isa", "?"),
        "bf16_matmul": eb.get("matmul", "?"),  # "?" with --f32-only
        "rounds": n_rounds,
        "torch_modes": modes,
        "f32_only": args.f32_only,
        "statistic": args.statistic or "median",
        "equal_repeats": True,  # torch's stages get the engine's repeat count
        **cpu_info(),
    }
    runs = []
    for th in threads:
        rs = rounds[th]
        per_mode = {prec: {m: merge_torch([r[f"torch_{prec}"][m] for r in rs])
                           for m in (modes if prec == "f32" or not args.f32_only else [])}
                    for prec in ("f32", "bf16")}
        run = {"threads": th,
               "torch_f32": best_of_modes(per_mode["f32"]),
               "torch_bf16": best_of_modes(per_mode["bf16"]),
               "torch_f32_modes": per_mode["f32"],
               "torch_bf16_modes": per_mode["bf16"],
               "engine_f32": merge_engine([r["engine_f32"] for r in rs]),
               "engine_bf16": merge_engine([r["engine_bf16"] for r in rs]),
               "rounds": rs if len(rs) > 1 else None}
        runs.append(run)
        ratios(th, run, meta["statistic"])
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump({"meta": meta, "runs": runs}, f, indent=2)
    write_markdown(args.out, runs, meta)
    print(f"wrote {args.out}", file=sys.stderr)


def merge_torch(rs: list) -> dict:
    """Per stage, the median over rounds of each round's median (and the best minimum)."""
    if len(rs) == 1:
        return rs[0]
    return {k: {"ms_median": statistics.median(r[k]["ms_median"] for r in rs),
                "ms_min": min(r[k]["ms_min"] for r in rs)} for k in rs[0]}


def merge_engine(rs: list) -> dict:
    """One `bench --json` report whose times are medians over rounds (the first round's report
    otherwise: shapes, FLOP counts and the peak are the same in every round; the peak is the
    median too, the RSS the largest)."""
    ok = [r for r in rs if "error" not in r]
    if len(rs) == 1 or not ok:
        return rs[0]
    med = statistics.median
    out = json.loads(json.dumps(ok[0]))
    out["peak_gflops"] = med(r["peak_gflops"] for r in ok)
    for i, st in enumerate(out["stages"]):
        st["ms_median"] = med(r["stages"][i]["ms_median"] for r in ok)
        st["ms_min"] = min(r["stages"][i]["ms_min"] for r in ok)
        st["gflops"] = st["gflop"] / (st["ms_median"] * 1e-3)
    for i, e in enumerate(out["end_to_end"]):
        es = sorted((r["end_to_end"][i] for r in ok), key=lambda x: x["ms_per_frame_median"])
        mid = es[len(es) // 2]
        for k in ("ms_per_frame_median", "ms_per_object", "phases_ms_per_object"):
            if k in mid:
                e[k] = mid[k]
        e["ms_per_frame_min"] = min(x["ms_per_frame_min"] for x in es)
        rss = [x["peak_rss_mb"] for x in es if x.get("peak_rss_mb") is not None]
        e["peak_rss_mb"] = max(rss) if rss else None
    return out


def git_commit():
    """The checkout's commit (short hash, `+dirty` with uncommitted changes), or None outside git."""
    root = os.path.dirname(os.path.abspath(__file__)) + "/.."
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty" if dirty else "")


def cpu_info() -> dict:
    """The CPU's model name, family and model numbers and its bf16 instruction sets, from
    /proc/cpuinfo (Linux; a VM may show only the vendor's family name)."""
    first, flags = {}, set()
    try:
        with open("/proc/cpuinfo") as f:
            for ln in f:
                key, _, val = ln.partition(":")
                key = key.strip()
                if key in ("model name", "cpu family", "model") and key not in first:
                    first[key] = val.strip()
                elif key == "flags" and not flags:
                    flags = set(val.split())
    except OSError:
        pass
    bf16 = [n for f, n in (("avx512_bf16", "AVX512-BF16"), ("amx_bf16", "AMX-BF16")) if f in flags]
    return {"cpu_model": first.get("model name", "?"), "cpu_family": first.get("cpu family"),
            "cpu_model_number": first.get("model"), "cpu_bf16": ", ".join(bf16) or "none",
            "cpu_topology": cpu_topology()}


def cpu_topology() -> str:
    """How the logical CPUs this process may run on sit on cores, from the kernel's sibling
    lists (two threads of one SMT core share its FMA units and L1, so their scaling differs from
    two cores'); '?' where sysfs does not say."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        cores = set()
        for c in cpus:
            with open(f"/sys/devices/system/cpu/cpu{c}/topology/thread_siblings_list") as f:
                cores.add(f.read().strip())
    except (OSError, AttributeError):
        return "?"
    per_core = len(cpus) / max(len(cores), 1)
    return (f"{len(cpus)} logical CPUs on {len(cores)} cores "
            f"({per_core:g} thread{'s' if per_core != 1 else ''} per core as the OS sees it)")


def ratios(th, run, stat):
    key_ms = STATISTICS[stat]
    ef, eb = run["engine_f32"], run["engine_bf16"]
    tf, tb = best_of_modes(run["torch_f32_modes"], key_ms), best_of_modes(run["torch_bf16_modes"], key_ms)
    e32, e16 = engine_row(ef, stat), engine_row(eb, stat)
    print(f"\n{th} threads ({stat}): ms (engine f32 | engine bf16 | torch f32 | torch bf16) and "
          "engine/torch ratios")
    for key, label in STAGES:
        a, b = e32.get(key), e16.get(key)
        c, d = tf.get(key, {}).get(key_ms), tb.get(key, {}).get(key_ms)
        print(f"  {label:<50} {fmt(a):>8} {fmt(b):>8} {fmt(c):>8} {fmt(d):>8}   "
              f"f32 {fmt(ratio(a, c), 2):>5}  bf16 {fmt(ratio(b, d), 2):>5}")
    print(f"  numpy RANSAC (reference, apart): {fmt(tf.get('numpy_ransac', {}).get(key_ms))} ms")
    for e in ef.get("end_to_end", []):
        print(f"  engine f32 {e['objects']:>2} objects: {per_object(e, stat):.1f} ms / object, "
              f"peak RSS {fmt(e['peak_rss_mb'], 0)} MB")


if __name__ == "__main__":
    main()
