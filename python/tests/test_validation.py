"""No silent garbage: every parameter and array is checked once (docs/ARCHITECTURE.md §20), a
diverging corrector is a result (`diverged`), not a pose, and bounded functions reject inputs
that break their bound. Each case is a row of the issue's table: what passed silently before,
and the one-line error or flag now."""

import csv
import json
import pickle
import subprocess

import numpy as np
import pytest

import certipose as cp
from conftest import posed_keypoints, synth_command


@pytest.fixture(scope="module")
def case(engine, obs, gt):
    """Three observations of one object with keypoints 3 mm off their true positions."""
    sel = np.flatnonzero(obs.obj_ids == obs.obj_ids[0])[:3]
    R, t = gt
    rng = np.random.default_rng(0)
    oid = int(obs.obj_ids[sel[0]])
    kp = np.stack([posed_keypoints(engine, oid, R[i], t[i]) for i in sel]) + rng.normal(0, 3, (len(sel), len(engine.keypoints(oid)), 3))
    return obs.subset(sel), kp.astype(np.float32), R[sel], t[sel]


def correct(engine, case, method="robust", **kw):
    o, kp, _, _ = case
    return engine.correct(o.points, kp, o.obj_ids, method=method, **kw)


@pytest.mark.parametrize("method", ["robust", "multistart"])
@pytest.mark.parametrize("lr", [0.2, 0.5])
def test_a_diverging_corrector_is_flagged_and_keeps_the_input_pose(engine, case, method, lr):
    """Before: lr 0.2 gave F ≈ 1e13 and lr 0.5 NaN poses, returned as if fine; multistart
    failed with "keypoints: contains NaN" on finite input."""
    out = correct(engine, case, method, params={"lr": lr})
    naive = correct(engine, case, "naive")
    assert out["diverged"].dtype == bool and out["diverged"].all()
    np.testing.assert_array_equal(out["R"], naive["R"])
    np.testing.assert_array_equal(out["t"], naive["t"])
    np.testing.assert_array_equal(out["delta"], 0)
    assert not correct(engine, case, method)["diverged"].any(), "the default step never diverges here"


@pytest.mark.parametrize("key,value,allowed", [
    ("lr", float("nan"), "> 0"), ("lr", float("inf"), "> 0"), ("kappa", float("nan"), ">= 0"),
    ("tolerance", float("nan"), ">= 0"), ("momentum", 1.0, "in [0, 1)"),
])
def test_bad_numbers_are_one_line_errors_naming_the_key_and_range(engine, case, key, value, allowed):
    """Before: NaN/∞ gave "params: expected a dict" (json.dumps wrote NaN)."""
    with pytest.raises(ValueError) as e:
        correct(engine, case, params={key: value})
    msg = str(e.value)
    assert "\n" not in msg and key in msg and f"allowed: finite, {allowed}" in msg, msg


def test_certificate_thresholds_are_checked_alike(engine, case):
    o, _, R, t = case
    with pytest.raises(ValueError, match=r"params: p_3d = NaN .*allowed: finite, in \[0, 1\]"):
        engine.certify(R, t, o.points, o.masks, o.K, o.obj_ids, params={"p_3d": float("nan")})
    with pytest.raises(ValueError, match=r"tau_2d.*allowed: finite, in \[0, 1\]"):
        engine.certify(R, t, o.points, o.masks, o.K, o.obj_ids, params={"tau_2d": 1.5})


def test_numpy_scalars_are_numbers(engine, case):
    """Before: "params: not JSON-serialisable" for np.float32 and numpy integers."""
    plain = correct(engine, case, params={"lr": 0.05, "max_iterations": 50})
    numpy = correct(engine, case, params={"lr": np.float32(0.05), "max_iterations": np.int64(50)})
    np.testing.assert_array_equal(plain["R"], numpy["R"])
    np.testing.assert_array_equal(plain["iterations"], numpy["iterations"])
    with pytest.raises(ValueError, match=r"params: lr: expected a number, bool or string, got object"):
        correct(engine, case, params={"lr": object()})


def test_keys_the_method_ignores_warn_once_naming_them(engine, case):
    """Before: {"robust": False} and multistart's max_iterations were ignored without a word."""
    with pytest.warns(UserWarning, match=r"^params: robust ignored \(set by method\)$"):
        correct(engine, case, params={"robust": False})
    with pytest.warns(UserWarning, match=r"params: max_iterations, tolerance ignored \(multistart"):
        correct(engine, case, "multistart", params={"max_iterations": 3, "tolerance": 0.1, "kappa": 10.0})


def test_the_loader_rejects_empty_selections(dataset):
    """Before: max_points=-1 OverflowError; 0 skipped everything; obj_ids=[99] an empty result."""
    for n in (-1, 0):
        with pytest.raises(ValueError, match=f"max_points: must be at least 1 .*got {n}"):
            cp.bop.load_observations(dataset, "test", max_points=n)
    with pytest.raises(ValueError, match=r"obj_ids: obj_id 99 has no model in .*models"):
        cp.bop.load_observations(dataset, "test", obj_ids=[99])


def test_masks_convert_only_when_lossless(engine, case):
    """0/1 floats, 0/255 or 0/1 integers and bools are the same mask; other floats (0.5, NaN)
    are errors (before: accepted, a NaN mask gave ratio2d 0.02)."""
    o, _, R, t = case
    ratio = lambda masks: engine.certify(R, t, o.points, masks, o.K, o.obj_ids)["ratio2d"]
    base = ratio(o.masks)
    for conv in (lambda m: m.astype(np.float32), lambda m: m.astype(np.uint8) * 255, lambda m: m.astype(np.int64)):
        np.testing.assert_array_equal(ratio([conv(m) for m in o.masks]), base)
    for bad in (lambda m: m * 0.5, lambda m: np.where(m, np.nan, 0.0), lambda m: m.astype(np.uint8) * 7):
        with pytest.raises(ValueError, match=r"masks\[0\]: .*mask must hold only"):
            ratio([bad(m) for m in o.masks])


def test_lossy_or_out_of_bound_arrays_are_errors(engine, case):
    o, kp, _, _ = case
    with pytest.raises(ValueError, match="keypoints: float16"):
        engine.correct(o.points, kp.astype(np.float16), o.obj_ids)
    ints = engine.correct(o.points, np.round(kp).astype(np.int32), o.obj_ids)
    assert np.isfinite(ints["t"]).all()
    with pytest.raises(ValueError, match=r"errors: contains -5"):
        cp.auc(np.array([1.0, -5.0]), 10.0)
    assert cp.auc(np.array([np.nan, np.inf, 0.0]), 10.0) == pytest.approx(1 / 3)


def test_the_engine_pickles_by_reopening_its_models(engine):
    again = pickle.loads(pickle.dumps(engine))
    assert again.obj_ids == engine.obj_ids and again.backend == engine.backend
    np.testing.assert_array_equal(again.keypoints(engine.obj_ids[0]), engine.keypoints(engine.obj_ids[0]))


def test_the_command_line_skips_diverged_estimates_and_warns(dataset, tmp_path):
    """`correct` with a step too large: every record `diverged`, skipped with the reason,
    never certified, the input pose kept in the corrected CSV; `summary.json` counts them."""
    pred = dataset / "predictions"
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"default": {"corrector": {"lr": 0.5, "robust": False}}}))
    out = tmp_path / "run"
    res = subprocess.run(synth_command() + [
        "correct", "--dataset", str(dataset), "--masks", "mask_visib", "--predictions", str(pred / "kp_s0.30.csv"),
        "--keypoints", str(pred / "kp_s0.30.keypoints.json"), "--method", "robust", "--backend", "cpu", "--quiet",
        "--config", str(config), "--out", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "corrector robust ignored by --method robust (set by method)" in res.stderr
    assert "warning: the corrector diverged on" in res.stderr
    recs = [json.loads(l) for l in (out / "certificates.jsonl").read_text().splitlines()]
    processed = [r for r in recs if r["skipped"] is None or r["diverged"]]
    assert processed and all(r["diverged"] and not r["oc"] for r in processed)
    assert all(r["skipped"] == "corrector diverged (lr too large?)" for r in processed)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] == len(processed) and summary["certified"] == 0
    inputs = list(csv.DictReader(open(pred / "kp_s0.30.csv")))
    corrected = list(csv.DictReader(open(out / "corrected_0.csv")))
    assert [r["R"] for r in corrected] == [r["R"] for r in inputs]


def test_the_torch_loss_checks_its_configuration_when_built_and_refuses_second_derivatives(engine, case):
    """Before: SelfTrainingLoss(certificate={"p3d": 1}) failed only at the first forward, and
    create_graph=True returned a gradient with requires_grad=False."""
    torch = pytest.importorskip("torch")
    from certipose.torch import SelfTrainingLoss

    with pytest.raises(ValueError, match='certificate: unknown parameter "p3d"'):
        SelfTrainingLoss(engine, certificate={"p3d": 1})
    with pytest.raises(ValueError, match=r"corrector: lr = NaN"):
        SelfTrainingLoss(engine, corrector={"lr": float("nan")})
    with pytest.raises(ValueError, match="weight: -1.0 is out of range"):
        SelfTrainingLoss(engine, weight=-1)
    with pytest.raises(ValueError, match="method: unknown method"):
        SelfTrainingLoss(engine, method="best")
    loss = SelfTrainingLoss(engine, method="robust", certificate={"p_3d": 0.8})
    assert "method='robust'" in repr(loss) and "'p_3d': 0.8" in repr(loss)

    o, kp, _, _ = case
    y = torch.tensor(kp, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(loss(list(o.points), o.masks, o.K, o.obj_ids, [y]), y)
    assert torch.isfinite(g).all() and g.abs().sum() > 0
    with pytest.raises(RuntimeError, match="no second-order gradients"):
        torch.autograd.grad(loss(list(o.points), o.masks, o.K, o.obj_ids, [y]), y, create_graph=True)


def test_thresholds_of_the_other_certificate_kind_warn(engine, case):
    o, _, R, t = case
    with pytest.warns(UserWarning, match=r'^params: p_3d ignored \(thresholds of the paper.s certificate; kind is "depth"\)$'):
        engine.certify(R, t, o.points, o.masks, o.K, o.obj_ids, params={"kind": "depth", "p_3d": 0.5}, depth=o.depth)
    with pytest.warns(UserWarning, match=r'^params: depth_k ignored \(used by kind "depth" only\)$'):
        engine.certify(R, t, o.points, o.masks, o.K, o.obj_ids, params={"depth_k": 2.0})
