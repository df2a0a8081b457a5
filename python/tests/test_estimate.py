"""The Python binding against the CLI and on hostile input (docs/EMBEDDING.md)."""

import copy
import threading
import time

import numpy as np
import pytest

import unipose9d

TOL = 1e-9


def assert_pose_matches(e, obj):
    """`e` (an Estimate) equals the CLI's JSON object `obj` to TOL."""
    assert e.ok and obj["ok"], (e.error, obj.get("error"))
    p = obj["camera_from_object"]
    np.testing.assert_allclose(e.rotation, np.array(p["rotation"]), rtol=0, atol=TOL)
    np.testing.assert_allclose(e.translation, p["translation"], rtol=0, atol=TOL)
    np.testing.assert_allclose(e.size, p["size"], rtol=0, atol=TOL)
    np.testing.assert_allclose(e.matrix4, np.array(obj["matrix4"]), rtol=0, atol=TOL)
    np.testing.assert_allclose(e.quaternion_wxyz, obj["quaternion_wxyz"], rtol=0, atol=TOL)
    assert abs(e.inlier_ratio - obj["estimate"]["inlier_ratio"]) <= TOL


def without_run_details(d):
    """A CLI object without what differs between two runs or inputs (timings, the mask's name) and
    the CLI's own per-object `seed` annotation (the binding derives the same seed but does not
    report it)."""
    d = copy.deepcopy(d)
    d.pop("mask", None)
    d.pop("seed", None)
    d.get("estimate", {}).pop("timings", None)
    return d


def test_sample_seed0_equals_the_cli(estimator, sample, cli_result):
    rgb, depth, k, masks = sample
    est = estimator.estimate(rgb, depth, k, masks, depth_scale=1.0, seed=0)
    assert len(est) == len(cli_result["objects"]) == 2
    for e, obj in zip(est, cli_result["objects"]):
        assert_pose_matches(e, obj)
        assert without_run_details(e.to_dict()) == without_run_details(obj)
        assert e.rotation.dtype == np.float64 and e.rotation.shape == (3, 3)
        assert e.translation.shape == (3,) and e.size.shape == (3,)
        assert e.matrix4.shape == (4, 4) and e.quaternion_wxyz.shape == (4,)
        assert e.error is None


def test_other_input_forms_give_the_same_poses(estimator, sample, cli_result):
    rgb, depth, k, masks = sample
    objs = cli_result["objects"]
    h, w = depth.shape
    K = np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]])
    depth_m = np.where((depth == 0) | (depth == 65535), 0, depth.astype(np.float32) * np.float32(1e-3))
    ids = np.zeros((h, w), np.uint16)
    ids[masks[0]] = 3
    ids[masks[1] & ~masks[0]] = 9
    # A strided view (rows padded, read in place) and a Fortran-order copy (copied once).
    big = np.zeros((h, w + 7, 3), np.uint8)
    big[:, :w] = rgb
    rgb_strided = big[:, :w]
    assert not rgb_strided.flags.c_contiguous
    depth_f = np.asfortranarray(depth)
    masks_u8 = [np.asfortranarray(m.astype(np.uint8) * 255) for m in masks]
    for args in [
        (rgb, depth_m, k, masks, 1.0),
        (rgb_strided, depth_f, K, masks_u8, 1.0),
        (rgb, (depth // 2).astype(np.uint16), tuple(k), masks, 2.0) if not (depth % 2).any() else None,
    ]:
        if args is None:
            continue
        r, d, kk, mm, scale = args
        est = estimator.estimate(r, d, kk, mm, depth_scale=scale, seed=0)
        for e, obj in zip(est, objs):
            assert_pose_matches(e, obj)
    # The id map: objects are its nonzero ids in ascending order (3, then 9).
    if not (masks[0] & masks[1]).any():
        est = estimator.estimate(rgb, depth, k, ids, seed=0)
        assert len(est) == 2
        for e, obj in zip(est, objs):
            assert_pose_matches(e, obj)
        assert est[0].to_dict()["mask"].endswith("#3")
        wide = ids.astype(np.int64)
        est = estimator.estimate(rgb, depth, k, wide, seed=0)
        for e, obj in zip(est, objs):
            assert_pose_matches(e, obj)


def test_seed_changes_the_draws_and_repeats(estimator, sample):
    rgb, depth, k, masks = sample
    a = estimator.estimate(rgb, depth, k, masks[:1], seed=5)[0]
    b = estimator.estimate(rgb, depth, k, masks[:1], seed=5)[0]
    c = estimator.estimate(rgb, depth, k, masks[:1], seed=6)[0]
    assert np.array_equal(a.rotation, b.rotation) and np.array_equal(a.translation, b.translation)
    assert not np.array_equal(a.translation, c.translation)


def test_a_failed_object_does_not_stop_the_others(estimator, sample, cli_result):
    rgb, depth, k, masks = sample
    empty = np.zeros_like(masks[0])
    est = estimator.estimate(rgb, depth, k, [masks[0], empty], seed=0)
    assert_pose_matches(est[0], cli_result["objects"][0])
    bad = est[1]
    assert not bad.ok and "empty" in bad.error
    assert bad.rotation is None and bad.translation is None and bad.inlier_ratio is None
    d = bad.to_dict()
    assert d["ok"] is False and "empty" in d["error"] and "camera_from_object" not in d


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: {**a, "rgb": a["rgb"].astype(np.float32)}, "uint8"),
        (lambda a: {**a, "rgb": a["rgb"][:, :, :2]}, "HxWx3"),
        (lambda a: {**a, "depth": a["depth"][:-1]}, "depth"),
        (lambda a: {**a, "depth": a["depth"].astype(np.int32)}, "uint16"),
        (lambda a: {**a, "masks": [a["masks"][0][:-1]]}, "masks[0]"),
        (lambda a: {**a, "masks": []}, "no objects"),
        (lambda a: {**a, "masks": [np.zeros((2, 2, 2), bool)]}, "masks[0]"),
        (lambda a: {**a, "intrinsics": (np.nan, 1.0, 1.0, 1.0)}, "not finite"),
        (lambda a: {**a, "intrinsics": (-5.0, 1.0, 1.0, 1.0)}, "positive"),
        (lambda a: {**a, "intrinsics": np.eye(2)}, "3x3"),
        (lambda a: {**a, "intrinsics": [[1, 2, 3], [0, 1, 1], [0, 0, 1]]}, "[[fx, 0, cx]"),
        (lambda a: {**a, "depth_scale": -1.0}, "depth"),
        (lambda a: {**a, "depth_scale": float("nan")}, "depth"),
        (lambda a: {**a, "depth": a["depth"].astype(np.float32), "depth_scale": 2.0}, "metres"),
        (lambda a: {**a, "masks": np.full(a["depth"].shape, -1, np.int64)}, "instance ids"),
    ],
)
def test_bad_input_raises_value_error(estimator, sample, change, message):
    rgb, depth, k, masks = sample
    args = change({"rgb": rgb, "depth": depth, "intrinsics": k, "masks": masks, "depth_scale": 1.0})
    with pytest.raises(ValueError, match=None) as info:
        estimator.estimate(**args, seed=0)
    assert message in str(info.value), str(info.value)


def test_estimator_arguments():
    e = unipose9d.Estimator(preset="fast", threads=1, config={"num_pairs": 256, "ransac": {"hops": 2}})
    assert e.threads == 1
    assert e.config["num_pairs"] == 256
    assert e.config["ransac"]["hops"] == 2
    assert e.config["sampler"] == unipose9d.Estimator(preset="fast").config["sampler"]
    assert e.weights == "<shipped>"
    assert e.model_config["image_size"] > 0
    with pytest.raises(ValueError, match="preset"):
        unipose9d.Estimator(preset="nope")
    with pytest.raises(ValueError, match="num_pairs"):
        unipose9d.Estimator(config={"num_pairs": 1})
    with pytest.raises(ValueError, match="unknown field"):
        unipose9d.Estimator(config='{"no_such_field": 1}')
    with pytest.raises(OSError, match="missing.safetensors"):
        unipose9d.Estimator(weights="missing.safetensors")


def test_bf16_tier_reports_its_path_and_emulation_stays_near_f32(sample):
    """The config picks the precision tier; `kernels` says what ran. Emulated bf16 runs on any
    CPU and moves the pose by the rounding only."""
    rgb, depth, k, masks = sample
    f32 = unipose9d.Estimator(threads=1)
    assert f32.kernels["precision"] == "f32" and f32.kernels["matmul"] == "f32"
    hw = unipose9d.Estimator(threads=1, config={"precision": "bf16"})
    assert hw.kernels["matmul"] in ("amx", "avx512-bf16", "f32")
    emu = unipose9d.Estimator(threads=1, config={"precision": "bf16", "kernels": {"bf16": "emulated"}})
    assert emu.kernels == {**f32.kernels, "precision": "bf16", "matmul": "bf16-emulated"}
    assert emu.config["kernels"]["bf16"] == "emulated"
    a = f32.estimate(rgb, depth, k, masks[:1], seed=0)[0]
    b = emu.estimate(rgb, depth, k, masks[:1], seed=0)[0]
    assert a.ok and b.ok
    angle = np.degrees(np.arccos(np.clip((np.trace(a.rotation.T @ b.rotation) - 1) / 2, -1, 1)))
    assert angle < 2.0 and np.linalg.norm(a.translation - b.translation) < 5e-3
    assert not np.array_equal(a.rotation, b.rotation)
    with pytest.raises(ValueError, match="expected `hardware` or `emulated`"):
        unipose9d.Estimator(config={"kernels": {"bf16": "fake"}})


def test_explicit_weights_path_gives_the_shipped_result(sample):
    from conftest import ROOT

    rgb, depth, k, masks = sample
    a = unipose9d.Estimator(weights=ROOT / "weights" / "unipose9d.safetensors")
    b = unipose9d.Estimator()
    ea = a.estimate(rgb, depth, k, masks[:1], seed=0)[0]
    eb = b.estimate(rgb, depth, k, masks[:1], seed=0)[0]
    assert np.array_equal(ea.matrix4, eb.matrix4)


def test_the_gil_is_released_while_estimating(estimator, sample):
    """While one thread estimates, this thread keeps running Python code: it sees the worker
    inside `estimate` many times over (with the GIL held it could not run at all then)."""
    rgb, depth, k, masks = sample
    inside = threading.Event()
    done = threading.Event()

    def work():
        inside.set()
        estimator.estimate(rgb, depth, k, masks, seed=0)
        done.set()

    seen = 0
    t = threading.Thread(target=work)
    t.start()
    inside.wait()
    while not done.is_set():
        seen += 1
        time.sleep(0.001)
    t.join()
    assert seen >= 20, seen
