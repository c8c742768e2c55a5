"""Property test of the Python API's checks (hypothesis): parameter sets and arrays drawn from
the whole allowed space and from just outside it. Inside: finite outputs, or the `diverged`
flag. Outside: a one-line `ValueError` naming the argument. Never another exception, never a
crash of the interpreter. The counts print at the end (`pytest -s`); `derandomize` makes the draws the same on every run."""

import collections
import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from conftest import posed_keypoints  # noqa: E402

COUNTS = collections.Counter()

# (key, inside, outside): values the corrector accepts, and values just outside its range.
CORRECTOR = {
    "kappa": (st.floats(0, 100), st.sampled_from([-1e-3, -1.0])),
    "theta": (st.floats(0, 200), st.sampled_from([-1e-3])),
    "c_bar": (st.floats(1e-3, 1.0), st.sampled_from([0.0, -0.1])),
    "lr": (st.floats(1e-4, 1.0), st.sampled_from([0.0, -1e-3])),
    "momentum": (st.floats(0, 0.99), st.sampled_from([1.0, -0.01, 1.5])),
    "max_iterations": (st.integers(0, 60), st.sampled_from([-1])),
    "tolerance": (st.floats(0, 1e-2), st.sampled_from([-1e-6])),
}
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
NUMPY = [float, np.float32, np.float64]


@st.composite
def corrector_params(draw):
    """(params, outside_key): outside_key names the one key drawn out of range, or None."""
    keys = draw(st.lists(st.sampled_from(sorted(CORRECTOR)), unique=True, max_size=4))
    bad = draw(st.sampled_from([None] + keys)) if keys else None
    params = {}
    for k in keys:
        inside, outside = CORRECTOR[k]
        if k == bad:
            v = draw(st.one_of(outside, NON_FINITE)) if k != "max_iterations" else draw(outside)
        else:
            v = draw(inside)
        if isinstance(v, float):
            v = draw(st.sampled_from(NUMPY))(v)
        elif k == "max_iterations":
            v = draw(st.sampled_from([int, np.int32, np.int64]))(v)
        params[k] = v
    return params, bad


@pytest.fixture(scope="module")
def case(engine, obs, gt):
    sel = np.flatnonzero(obs.obj_ids == obs.obj_ids[0])[:2]
    R, t = gt
    oid = int(obs.obj_ids[sel[0]])
    kp = np.stack([posed_keypoints(engine, oid, R[i], t[i]) for i in sel]).astype(np.float32)
    return obs.subset(sel), kp, R[sel], t[sel]


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(drawn=corrector_params(), method=st.sampled_from(["robust", "nonrobust", "multistart"]),
       noise=st.floats(0, 30), nan_keypoint=st.booleans(), dtype=st.sampled_from(["float32", "float64", "int32", "float16"]))
def test_correct_inside_and_outside_the_allowed_space(engine, case, drawn, method, noise, nan_keypoint, dtype):
    params, bad = drawn
    o, kp, _, _ = case
    rng = np.random.default_rng(int(noise * 1000))
    y = kp + rng.normal(0, noise, kp.shape).astype(np.float32)
    if nan_keypoint:
        y[0, 0, 0] = np.nan
    y = y.astype(dtype) if dtype != "int32" else np.round(y).astype(np.int32) if not nan_keypoint else y
    outside = bad is not None or nan_keypoint or dtype == "float16"
    COUNTS["correct: cases"] += 1
    try:
        with np.errstate(all="ignore"), __import__("warnings").catch_warnings():
            __import__("warnings").simplefilter("ignore")
            out = engine.correct(o.points, y, o.obj_ids, method=method, params=params)
    except ValueError as e:
        msg = str(e)
        assert outside, f"rejected an allowed input {params} {dtype}: {msg}"
        assert "\n" not in msg
        if msg.startswith("keypoints") and (nan_keypoint or dtype == "float16"):
            COUNTS["correct: error: keypoints"] += 1
        else:
            assert bad is not None and bad in msg, msg
            COUNTS["correct: error: params"] += 1
        return
    assert not outside, f"accepted {params} / NaN keypoint {nan_keypoint} / {dtype}"
    ok = np.isfinite(out["R"]).all(axis=(1, 2)) & np.isfinite(out["t"]).all(axis=1)
    assert ok.all(), "a returned pose is not finite"
    assert (np.isfinite(out["objective"]) | out["diverged"]).all()
    COUNTS["correct: inside: diverged" if out["diverged"].any() else "correct: inside: finite"] += 1


@settings(max_examples=200, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["eps_3d", "p_3d", "tau_2d"]), value=st.one_of(st.floats(-0.5, 1.5), NON_FINITE),
       mask_kind=st.sampled_from(["bool", "float01", "uint8_255", "float_half", "float_nan"]))
def test_certify_inside_and_outside_the_allowed_space(engine, case, key, value, mask_kind):
    o, _, R, t = case
    value = float(np.float32(value))  # what the engine sees
    inside_value = math.isfinite(value) and (value > 0 if key == "eps_3d" else 0 <= value <= 1)
    conv = {
        "bool": lambda m: m, "float01": lambda m: m.astype(np.float32), "uint8_255": lambda m: m.astype(np.uint8) * 255,
        "float_half": lambda m: m * 0.5, "float_nan": lambda m: np.where(m, np.nan, 0.0),
    }[mask_kind]
    inside_mask = mask_kind in ("bool", "float01", "uint8_255")
    COUNTS["certify: cases"] += 1
    try:
        out = engine.certify(R, t, o.points, [conv(m) for m in o.masks], o.K, o.obj_ids, params={key: np.float32(value)})
    except ValueError as e:
        msg = str(e)
        assert not (inside_value and inside_mask), msg
        assert "\n" not in msg and (key in msg or msg.startswith("masks")), msg
        COUNTS["certify: error: " + ("certificate" if key in msg else "masks")] += 1
        return
    assert inside_value and inside_mask, f"accepted {key}={value} with {mask_kind} masks"
    assert ((out["ratio2d"] >= 0) & (out["ratio2d"] <= 1)).all()
    assert ((out["frac3d"] >= 0) & (out["frac3d"] <= 1)).all()
    COUNTS["certify: inside: finite"] += 1


def test_report_counts():
    """Runs last in this file: prints what the property tests drew."""
    print("property test:", dict(COUNTS))
    if COUNTS["correct: cases"] and COUNTS["certify: cases"]:
        for kind in ("correct: error: params", "correct: error: keypoints", "correct: inside: finite",
                     "certify: error: certificate", "certify: error: masks", "certify: inside: finite"):
            assert COUNTS[kind] > 0, kind
