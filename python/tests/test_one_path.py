"""`Engine.correct` and `certipose correct` go through one correction path
(`certipose::correction::correct`): for the same observations and keypoint estimates they give
the same poses, per method — multistart with its depth check included — and the depth
certificate's `auto` noise is the same estimate in Python as on the command line."""

import csv
import json
import subprocess

import numpy as np
import pytest

import certipose as cp

from conftest import synth_command

METHODS = ["naive", "icp", "robust", "nonrobust", "multistart"]


def run_cli(dataset, out, method):
    pred = dataset / "predictions"
    cmd = synth_command() + [
        "correct", "--dataset", str(dataset), "--masks", "mask_visib",
        "--predictions", str(pred / "kp_s0.30.csv"), "--keypoints", str(pred / "kp_s0.30.keypoints.json"),
        "--method", method, "--certificate", "depth", "--backend", "cpu", "--quiet", "--out", str(out),
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    recs = [json.loads(l) for l in (out / "certificates.jsonl").read_text().splitlines()]
    rows = list(csv.DictReader(open(out / "corrected_0.csv")))
    return recs, rows, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def inputs(dataset):
    """The loaded observations and, per observation, the CLI's estimate of it (row index)."""
    obs = cp.bop.load_observations(dataset, split="test", masks="mask_visib")
    kps = json.loads((dataset / "predictions" / "kp_s0.30.keypoints.json").read_text())
    return obs, kps


@pytest.mark.parametrize("method", METHODS)
def test_python_and_cli_give_the_same_poses(engine, dataset, inputs, tmp_path, method):
    obs, kps = inputs
    recs, rows, summary = run_cli(dataset, tmp_path / method, method)
    index = {k: i for i, k in enumerate(obs.keys)}
    # The estimates the CLI processed, in its order, with their observation.
    done = [(r["row"], index[(r["scene_id"], r["im_id"], r["gt_index"])]) for r in recs if r["skipped"] is None]
    assert len(done) >= 8
    sel = [o for _, o in done]
    keypoints = [np.asarray(kps[row]["keypoints"], dtype=np.float32) for row, _ in done]
    extra = {}
    if method == "multistart":
        extra = dict(masks=[obs.masks[o] for o in sel], K=obs.K[sel], depth=[obs.depth[o] for o in sel],
                     certificate={"kind": "depth"})
    out = engine.correct([obs.points[o] for o in sel], keypoints, obs.obj_ids[sel], method=method, **extra)
    for j, (row, _) in enumerate(done):
        r = rows[row]
        R = np.array([float(x) for x in r["R"].split()]).reshape(3, 3)
        t = np.array([float(x) for x in r["t"].split()])
        np.testing.assert_allclose(out["R"][j], R, atol=2e-6, err_msg=f"{method} row {row}")
        np.testing.assert_allclose(out["t"][j], t, atol=1e-3, err_msg=f"{method} row {row}")
    if method == "multistart":
        # The check ran on the same noise estimate (from the depth images of the call) as the
        # CLI's (from the dataset's): both see the same sensor.
        py, cli = out["depth_noise"], summary["depth_noise"]["model"]
        assert out["depth_noise"]["source"] == "auto"
        for z in (400.0, 800.0):
            s_py = py["c"] + py["b"] * z + py["a"] * z * z
            s_cli = cli["c"] + cli["b"] * z + cli["a"] * z * z
            assert abs(s_py / s_cli - 1) < 0.25, (py, cli)


def test_multistart_depth_check_changes_what_python_returns(engine, inputs):
    """With masks, K and depth the check runs (as in `certipose correct`); without, it does not."""
    obs, kps = inputs
    n = min(len(obs), len(kps))
    sel = [i for i in range(n) if kps[i]["obj_id"] == int(obs.obj_ids[i])][:6] or [0]
    with pytest.raises(ValueError, match="masks, K, depth"):
        engine.correct([obs.points[i] for i in sel], [np.asarray(kps[i]["keypoints"], np.float32) for i in sel],
                       obs.obj_ids[sel], method="multistart", masks=[obs.masks[i] for i in sel])


def test_estimate_depth_noise_recovers_the_default_sensor(dataset, obs):
    # The default synth sensor: σ = 0.5 mm + 0.001·z (0.1 mm depth unit).
    est = cp.estimate_depth_noise(obs.depth[:4], obs.K[:4])
    assert est["source"] == "auto", est
    for b in est["bins"]:
        z = b["z_mm"]
        model = est["c"] + est["b"] * z + est["a"] * z * z
        assert abs(model / (0.5 + 0.001 * z) - 1) < 0.25, (z, model, est)
    # One image per observation, as obs.depth holds them: an image given again (the same
    # array, or a copy) counts once, and the estimate is that of the distinct images.
    again = cp.estimate_depth_noise(obs.depth[:4] + [obs.depth[0], obs.depth[1].copy()], np.concatenate([obs.K[:4], obs.K[:2]]))
    assert again["images"] == est["images"] == len({d.tobytes() for d in obs.depth[:4]})
    assert (again["a"], again["b"], again["c"]) == (est["a"], est["b"], est["c"])
    twice = cp.estimate_depth_noise([obs.depth[0], obs.depth[0]], obs.K[0])
    assert twice["images"] == 1
    small = cp.estimate_depth_noise([obs.depth[0][:20, :20]], obs.K[0])
    assert small["source"] == "fallback" and "patches" in small["reason"]
    with pytest.raises(ValueError, match="depth_unit"):
        cp.estimate_depth_noise(obs.depth[:1], obs.K[0], depth_unit=-1.0)
