"""The committed performance table against its committed numbers, and the renderer's statistics.

`conformance/perf_table.py` renders each committed `docs/PERFORMANCE-<isa>.md` from its
`docs/PERFORMANCE-<isa>.json` (the raw numbers of one `bench_side_by_side.py` run): `avx2` (an
AVX2-only Zen 3, f32 only) and `avx512-bf16` (a Zen 5 with AVX-512 and AVX512-BF16, both
precisions). These tests need neither torch nor the engine: they check that each committed table is
what its numbers render to (so neither is edited alone), and that `--statistic min` reports the
best try of every cell, engine and torch alike.
"""

import importlib.util
import json
import re

import pytest

from conftest import ROOT

JSON = ROOT / "docs" / "PERFORMANCE-avx2.json"
# Every committed (numbers, table) pair, and whether its engine bf16 columns ran on bf16
# instructions (the AVX2 run skipped them with `--f32-only`).
PAIRS = {"avx2": False, "avx512-bf16": True}


@pytest.fixture(scope="module")
def perf_table():
    spec = importlib.util.spec_from_file_location("perf_table", ROOT / "conformance" / "perf_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def saved():
    return json.loads(JSON.read_text())


def render(perf_table, saved, tmp_path, statistic=None, name="table.md"):
    out = tmp_path / name
    perf_table.render(json.loads(json.dumps(saved)), str(out), statistic)
    return out.read_text()


def row(text, section, label):
    """The cells of the first table row starting with `label` under the `## {section}` heading."""
    part = text.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    for line in part.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == label:
            return cells
    raise AssertionError(f"no row {label!r} under {section!r}")


@pytest.fixture(scope="module", params=list(PAIRS))
def pair(request):
    """(name, saved numbers, committed table text) of one committed pair."""
    name = request.param
    saved = json.loads((ROOT / "docs" / f"PERFORMANCE-{name}.json").read_text())
    return name, saved, (ROOT / "docs" / f"PERFORMANCE-{name}.md").read_text()


def engine_per_object(rounds, precision, objects, statistic):
    """The engine's ms per object of the `objects`-object call under the statistic: the best frame
    time of any repeat of any round over `objects`, or the round whose frame median is the median."""
    calls = [next(e for e in r[f"engine_{precision}"]["end_to_end"] if e["objects"] == objects)
             for r in rounds]
    if statistic == "min":
        return min(e["ms_per_frame_min"] for e in calls) / objects
    return sorted(calls, key=lambda e: e["ms_per_frame_median"])[len(calls) // 2]["ms_per_object"]


def test_committed_table_is_what_its_numbers_render_to(perf_table, pair, tmp_path):
    name, saved, table = pair
    got = render(perf_table, saved, tmp_path)
    assert got == table, (
        f"docs/PERFORMANCE-{name}.md differs from what docs/PERFORMANCE-{name}.json renders to: "
        "regenerate both with conformance/bench_side_by_side.py (or render with perf_table.py)")


def best_torch(run, key, stat_key, precision="f32"):
    """The faster torch mode's value under the statistic, and whether it was the compiled one."""
    cells = {m: res[key][stat_key] for m, res in run[f"torch_{precision}_modes"].items() if key in res}
    mode = min(cells, key=cells.get)
    return cells[mode], mode == "compile"


@pytest.mark.parametrize("statistic", ["median", "min"])
def test_cells_follow_the_statistic_on_both_sides(perf_table, pair, tmp_path, statistic):
    name, saved, _ = pair
    text = render(perf_table, saved, tmp_path, statistic)
    stat_key = {"median": "ms_median", "min": "ms_min"}[statistic]
    assert len(saved["runs"]) == 2
    for run in saved["runs"]:
        th = run["threads"]
        section = f"{th} thread{'s' if th > 1 else ''}"
        rounds = run["rounds"]
        assert len(rounds) == saved["meta"]["rounds"] > 1
        # The engine's DINOv2 cell: the median over rounds of the round medians, or the best
        # repeat of any round.
        per_round = [next(s for s in r["engine_f32"]["stages"] if s["key"] == "dinov2")
                     for r in rounds]
        if statistic == "min":
            want = min(s["ms_min"] for s in per_round)
        else:
            want = sorted(s["ms_median"] for s in per_round)[len(per_round) // 2]
        cells = row(text, section, "DINOv2-S/14 224 px")
        assert cells[2] == f"{want:.1f}"
        # Torch's cell: the faster mode under the same statistic, marked when compiled.
        t, compiled = best_torch(run, "dinov2", stat_key)
        assert cells[4] == f"{t:.1f}" + ("ᶜ" if compiled else "")
        # Network + sampler: the engine's whole 1-object call.
        e1 = engine_per_object(rounds, "f32", 1, statistic)
        cells = row(text, section, "network + sampler, 1 object")
        t, _ = best_torch(run, "network_sampler", stat_key)
        assert cells[2] == f"{e1:.1f}"
        assert cells[7] == f"{e1 / t:.2f}"
        # The bf16 ratio: the engine's bf16 call against torch's autocast, only where the
        # engine's bf16 tier ran on bf16 instructions.
        assert perf_table.bf16_on_hardware(saved["meta"]) == PAIRS[name]
        if not PAIRS[name]:
            assert cells[8] == "—"
        else:
            b1 = engine_per_object(rounds, "bf16", 1, statistic)
            t16, _ = best_torch(run, "network_sampler", stat_key, "bf16")
            assert cells[3] == f"{b1:.1f}"
            assert cells[8] == f"{b1 / t16:.2f}"
        # Four objects: per object, and against one object.
        e4 = engine_per_object(rounds, "f32", 4, statistic)
        cells = row(text, section, "4")
        assert cells[1:3] == [f"{e4:.1f}", f"{e4 / e1:.2f}"]


def test_best_of_says_so_and_warns_about_unequal_repeats(perf_table, saved, tmp_path):
    assert "equal_repeats" not in saved["meta"]  # this run gave torch's sampler half the repeats
    text = render(perf_table, saved, tmp_path, "min")
    assert "best (minimum) time over every repeat of every round" in text
    assert "Times are best times in ms" in text
    assert "Caution: this run gave torch's sampler and end-to-end cells half" in text
    assert re.search(r"measured f32 peak \d+ GFLOP/s, the best round's", text)
    equal = json.loads(json.dumps(saved))
    equal["meta"]["equal_repeats"] = True
    text = render(perf_table, equal, tmp_path, "min", "equal.md")
    assert "Caution" not in text
    median = render(perf_table, saved, tmp_path, "median", "median.md")
    assert "Times are medians in ms" in median and "best (minimum)" not in median


def test_unknown_statistic_is_refused(perf_table, saved, tmp_path):
    bad = json.loads(json.dumps(saved))
    bad["meta"]["statistic"] = "mean"
    with pytest.raises(KeyError):
        perf_table.write_markdown(str(tmp_path / "bad.md"), bad["runs"], bad["meta"])
    assert not (tmp_path / "bad.md").exists()
