"""`.ci/emulated-cpu/compare_estimates.py`: the comparison docs/EMULATED-CPUS.md reports.

It decides whether an estimate made on an emulated CPU is bitwise the one made here (timings and
the mask's path aside) and otherwise measures the pose differences; these tests pin both.
"""

import copy
import importlib.util
import json
import math

import pytest

from conftest import ROOT


@pytest.fixture(scope="module")
def compare():
    path = ROOT / ".ci" / "emulated-cpu" / "compare_estimates.py"
    spec = importlib.util.spec_from_file_location("compare_estimates", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def estimate(quaternion, translation, size, mask="a.png", encode_s=0.1):
    return {
        "kernels": {"precision": "f32", "matmul": "f32", "isa": "avx2", "ops": "fast"},
        "objects": [
            {
                "index": 0,
                "mask": mask,
                "ok": True,
                "camera_from_object": {"rotation": None, "translation": translation, "size": size},
                "quaternion_wxyz": quaternion,
                "estimate": {"inlier_ratio": 0.25, "timings": {"encode_s": encode_s}},
            }
        ],
    }


def write(tmp_path, name, doc):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return str(path)


def test_timings_and_mask_path_do_not_count(compare, tmp_path, capsys):
    base = estimate([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.1, 0.1, 0.1])
    other = estimate(
        [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.1, 0.1, 0.1], mask="/abs/a.png", encode_s=9.0
    )
    assert compare.main(["x", write(tmp_path, "a.json", base), write(tmp_path, "b.json", other)]) == 0
    assert "identical to the base" in capsys.readouterr().out


def test_any_other_field_is_a_difference(compare, tmp_path, capsys):
    base = estimate([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.1, 0.1, 0.1])
    other = copy.deepcopy(base)
    other["objects"][0]["estimate"]["inlier_ratio"] = 0.2500001
    compare.main(["x", write(tmp_path, "a.json", base), write(tmp_path, "b.json", other)])
    out = capsys.readouterr().out
    assert "differs" in out
    assert "rotation 0.000 deg, translation 0.000 mm, size 0.000 mm" in out


def test_pose_differences_in_degrees_and_millimetres(compare, tmp_path, capsys):
    half = math.sqrt(0.5)
    base = estimate([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.1, 0.2, 0.3])
    # 90° about z, 3 mm along x, 2 mm on the largest size difference; -q is the same rotation.
    turned = estimate([-half, 0.0, 0.0, -half], [0.003, 0.0, 0.5], [0.1, 0.202, 0.299])
    compare.main(["x", write(tmp_path, "a.json", base), write(tmp_path, "b.json", turned)])
    assert "rotation 90.000 deg, translation 3.000 mm, size 2.000 mm" in capsys.readouterr().out


def test_rotation_is_accurate_for_tiny_angles(compare):
    angle = math.radians(1e-4)
    q = [math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0]
    assert compare.rotation_deg([1.0, 0.0, 0.0, 0.0], q) == pytest.approx(1e-4, rel=1e-6)
