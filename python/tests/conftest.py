"""Shared fixtures: the repository root, the shipped sample and the CLI's result on it."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "samples" / "synth"
MASKS = [SAMPLE / "mask_0.png", SAMPLE / "mask_1.png"]


def cli_command():
    """The `unipose9d` binary: $UNIPOSE9D_CLI, else target/{debug,release}, else `cargo run`."""
    env = os.environ.get("UNIPOSE9D_CLI")
    if env:
        return [env]
    for profile in ("debug", "release"):
        exe = ROOT / "target" / profile / "unipose9d"
        if exe.exists():
            return [str(exe)]
    cargo = shutil.which("cargo")
    if cargo is None:
        pytest.skip("no unipose9d CLI: set UNIPOSE9D_CLI or build with cargo")
    return [cargo, "run", "--quiet", "--features", "cli", "--"]


def run_cli_estimate(out: Path, seed: int = 0):
    args = cli_command() + [
        "estimate",
        "--rgb", str(SAMPLE / "rgb.png"),
        "--depth", str(SAMPLE / "depth.png"),
        "--intrinsics", str(SAMPLE / "intrinsics.json"),
        "--seed", str(seed),
        "--out", str(out),
    ]
    for m in MASKS:
        args += ["--mask", str(m)]
    subprocess.run(args, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())


@pytest.fixture(scope="session")
def cli_result(tmp_path_factory):
    return run_cli_estimate(tmp_path_factory.mktemp("cli") / "pose.json")


@pytest.fixture(scope="session")
def sample():
    import unipose9d

    rgb = unipose9d.read_rgb(SAMPLE / "rgb.png")
    depth = unipose9d.read_depth(SAMPLE / "depth.png")
    k = unipose9d.read_intrinsics(SAMPLE / "intrinsics.json")
    masks = [unipose9d.read_mask(m) for m in MASKS]
    return rgb, depth, k, masks


@pytest.fixture(scope="session")
def estimator():
    import unipose9d

    return unipose9d.Estimator()
