"""The C ABI: the header compiles as C and C++, and the C example (plain `cc`) gives the CLI's
poses on the shipped sample."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import MASKS, ROOT, SAMPLE

TOL = 1e-9


def lib_dir():
    env = os.environ.get("UNIPOSE9D_CAPI_DIR")
    dirs = [Path(env)] if env else [ROOT / "target" / "debug", ROOT / "target" / "release"]
    for d in dirs:
        if (d / "libunipose9d_c.so").exists() or (d / "libunipose9d_c.dylib").exists():
            return d
    pytest.skip("libunipose9d_c not built (cargo build -p unipose9d-capi)")


def cc():
    exe = os.environ.get("CC") or shutil.which("cc")
    if exe is None:
        pytest.skip("no C compiler")
    return exe


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    d = lib_dir()
    out = tmp_path_factory.mktemp("c") / "estimate_c"
    subprocess.run(
        [cc(), "-std=c11", "-Wall", "-Wextra", "-Werror", "-I", str(ROOT / "include"),
         str(ROOT / "capi" / "examples" / "estimate.c"), "-L", str(d), "-lunipose9d_c",
         f"-Wl,-rpath,{d}", "-o", str(out)],
        check=True,
    )
    return out


def test_header_compiles_as_c_and_cpp(tmp_path):
    src = tmp_path / "h.c"
    src.write_text('#include "unipose9d.h"\nint main(void) { return unipose9d_last_error() == 0; }\n')
    subprocess.run([cc(), "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fsyntax-only",
                    "-I", str(ROOT / "include"), str(src)], check=True)
    cxx = shutil.which("c++")
    if cxx:
        subprocess.run([cxx, "-Wall", "-Werror", "-fsyntax-only", "-x", "c++",
                        "-I", str(ROOT / "include"), str(src)], check=True)


def run_example(example, masks, seed=0):
    args = [str(example), str(ROOT / "weights" / "unipose9d.safetensors"), str(SAMPLE / "rgb.png"),
            str(SAMPLE / "depth.png"), "1.0", str(SAMPLE / "intrinsics.json"), str(seed)]
    return subprocess.run(args + [str(m) for m in masks], capture_output=True, text=True, cwd=ROOT)


def test_c_example_matches_the_cli(example, cli_result):
    r = run_example(example, MASKS)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 2
    for line, obj in zip(lines, cli_result["objects"]):
        f = line.split()
        assert f[2] == "ok", line
        v = np.array([float(x) for x in f[3:]])
        p = obj["camera_from_object"]
        np.testing.assert_allclose(v[:9].reshape(3, 3), np.array(p["rotation"]), rtol=0, atol=TOL)
        np.testing.assert_allclose(v[9:12], p["translation"], rtol=0, atol=TOL)
        np.testing.assert_allclose(v[12:15], p["size"], rtol=0, atol=TOL)
        assert abs(v[15] - obj["estimate"]["inlier_ratio"]) <= TOL


def test_c_example_reports_errors(example, tmp_path):
    r = run_example(example, [tmp_path / "missing.png"])
    assert r.returncode == 1 and r.stdout == ""
    assert "missing.png" in r.stderr, r.stderr
