"""Every bad input raises ValueError with a one-line message naming the field — never a panic."""

import numpy as np
import pytest

import certipose as cp


@pytest.fixture(scope="module")
def small(obs, gt, by_object, engine):
    """Two observations of one object, with true keypoints and poses."""
    obj, idx = by_object
    idx = idx[:2]
    b = engine.keypoints(obj).astype(np.float64)
    R, t = gt[0][idx], gt[1][idx]
    kp = (np.einsum("bij,nj->bni", R, b) + t[:, None, :]).astype(np.float32)
    return dict(points=[obs.points[i] for i in idx], masks=[obs.masks[i] for i in idx],
                K=obs.K[idx], obj_ids=obs.obj_ids[idx], kp=kp, R=R, t=t, obj=obj)


def raises(match, fn, *args, **kwargs):
    with pytest.raises(ValueError, match=match) as info:
        fn(*args, **kwargs)
    assert "\n" not in str(info.value)
    assert "panicked" not in str(info.value)
    return str(info.value)


def with_item(seq, i, value):
    out = list(seq)
    out[i] = value
    return out


@pytest.mark.filterwarnings("ignore:overflow encountered in cast")
def test_correct_bad_inputs(engine, small):
    s = small
    c = engine.correct
    raises(r"^points: expected", c, None, s["kp"], s["obj_ids"])
    raises(r"^points: expected", c, "abc", s["kp"], s["obj_ids"])
    raises(r"^points: no observations", c, [], s["kp"], s["obj_ids"])
    raises(r"^points\[1\]: expected an \(n, 3\) array, got shape \(5, 2\)", c,
           with_item(s["points"], 1, np.zeros((5, 2))), s["kp"], s["obj_ids"])
    raises(r"^points\[0\]: is empty", c, with_item(s["points"], 0, np.zeros((0, 3))), s["kp"], s["obj_ids"])
    nan = s["points"][0].copy()
    nan[3, 1] = np.nan
    raises(r"^points\[0\]: contains NaN", c, with_item(s["points"], 0, nan), s["kp"], s["obj_ids"])
    raises(r"^points\[0\]: contains NaN or infinity", c,
           with_item(s["points"], 0, np.full((4, 3), 1e300)), s["kp"], s["obj_ids"])
    raises(r"^points\[1\]: cannot be read as a float32 array", c,
           with_item(s["points"], 1, [["a", "b", "c"]]), s["kp"], s["obj_ids"])
    raises(r"^keypoints: expected a \(B, N, 3\) array", c, s["points"], s["kp"][0], s["obj_ids"])
    raises(r"^keypoints: has 1 entries for 2 observations", c, s["points"], s["kp"][:1], s["obj_ids"])
    raises(r"^keypoints\[0\]: has \d+ keypoints, obj_id \d+ has \d+", c, s["points"], s["kp"][:, :-1], s["obj_ids"])
    inf = s["kp"].copy()
    inf[1, 0, 0] = np.inf
    raises(r"^keypoints: contains NaN or infinity", c, s["points"], inf, s["obj_ids"])
    raises(r"^obj_ids\[1\]: unknown obj_id 99", c, s["points"], s["kp"], [s["obj"], 99])
    raises(r"^obj_ids\[0\]: unknown obj_id -1", c, s["points"], s["kp"], [-1, s["obj"]])
    raises(r"^obj_ids: expected a \(B,\) array of integers, got dtype float64", c, s["points"], s["kp"], [1.5, 2.0])
    raises(r"^obj_ids: has 1 entries for 2 observations", c, s["points"], s["kp"], s["obj_ids"][:1])
    raises(r"^obj_ids: expected .* got shape \(\)", c, s["points"], s["kp"], 3)
    raises(r"^method: unknown method 'fast'|^method: unknown method \"fast\"", c, s["points"], s["kp"], s["obj_ids"], method="fast")
    raises(r"^params: unknown parameter \"kapa\"", c, s["points"], s["kp"], s["obj_ids"], params={"kapa": 1.0})
    raises(r"lr", c, s["points"], s["kp"], s["obj_ids"], params={"lr": -1.0})
    raises(r"^params: ", c, s["points"], s["kp"], s["obj_ids"], params={"max_iterations": "many"})
    raises(r"^params\[99\]: unknown obj_id", c, s["points"], s["kp"], s["obj_ids"], params={99: {}})
    raises(r"^params: expected a dict", c, s["points"], s["kp"], s["obj_ids"], params=[1])
    raises(r"^params: not used by method \"naive\"", c, s["points"], s["kp"], s["obj_ids"], method="naive", params={})


def test_certify_bad_inputs(engine, small):
    s = small
    args = [s["R"], s["t"], s["points"], s["masks"], s["K"], s["obj_ids"]]

    def call(i, value, **kw):
        return engine.certify(*with_item(args, i, value), **kw)

    raises(r"^R: expected a \(B, 3, 3\) array, got shape \(2, 9\)", call, 0, s["R"].reshape(2, 9))
    raises(r"^R: has 1 entries for 2 observations", call, 0, s["R"][:1])
    raises(r"R: not orthonormal", call, 0, s["R"] * 2.0)
    raises(r"R: is a reflection", call, 0, -s["R"])
    bad_t = s["t"].copy()
    bad_t[0, 2] = np.nan
    raises(r"^t: contains NaN", call, 1, bad_t)
    raises(r"^masks: has 1 entries for 2 observations", call, 3, s["masks"][:1])
    raises(r"^masks\[1\]: is 100×320 \(H×W\) but masks\[0\] is 240×320", call, 3, [s["masks"][0], s["masks"][1][:100]])
    raises(r"^masks\[0\]: expected an \(H, W\) mask", call, 3, [s["masks"][0].ravel(), s["masks"][1]])
    raises(r"^K: expected a \(3, 3\) or \(B, 3, 3\) array", call, 4, s["K"][:, :2])
    raises(r"^K: has 3 entries for 2 observations", call, 4, np.stack([s["K"][0]] * 3))
    k = s["K"].copy()
    k[1, 0, 2] = 1000.0
    raises(r"^K\[1\]: principal point \(1000, .*\) lies outside the 320×240", call, 4, k)
    k = s["K"][0].copy()
    k[2, 2] = 2.0
    raises(r"^K: not a pinhole matrix", call, 4, k)
    raises(r"p_3d", engine.certify, *args, params={"p_3d": 1.5})
    raises(r"^params: unknown parameter \"tau\"", engine.certify, *args, params={"tau": 0.5})
    raises(r"^obj_ids\[0\]: unknown obj_id 77", call, 5, [77, 1])


def test_training_step_bad_inputs(engine, small):
    s = small
    obs = [s["points"], s["masks"], s["K"], s["obj_ids"]]
    ts = engine.training_step
    raises(r"^estimates: expected a list of dicts", ts, *obs, {"keypoints": s["kp"]})
    raises(r"^estimates: no estimators", ts, *obs, [])
    raises(r"^estimates\[0\]: expected a dict", ts, *obs, [s["kp"]])
    raises(r'^estimates\[1\]: has keys \["R"\]', ts, *obs, [{"keypoints": s["kp"]}, {"R": s["R"]}])
    raises(r'^estimates\[0\]: has keys \["keypoints", "t"\]', ts, *obs, [{"keypoints": s["kp"], "t": s["t"]}])
    raises(r"^estimates\[0\]\[\"keypoints\"\]\[0\]: has \d+ keypoints", ts, *obs, [{"keypoints": s["kp"][:, 1:]}])
    raises(r"^estimates\[0\]\[\"keypoints\"\]: has 1 entries", ts, *obs, [{"keypoints": s["kp"][:1]}])
    raises(r"^estimates\[0\]\[\"R\"\]: expected a \(B, 3, 3\)", ts, *obs, [{"R": s["R"][0], "t": s["t"]}])
    bad = s["R"].copy()
    bad[0, 0, 0] = np.inf
    raises(r"^estimates\[0\]\[\"R\"\]: contains NaN", ts, *obs, [{"R": bad, "t": s["t"]}])
    raises(r"rule.*unknown rule", ts, *obs, [{"keypoints": s["kp"]}], rule="exact")
    raises(r"^weight: -1(\.0)? is out of range", ts, *obs, [{"keypoints": s["kp"]}], weight=-1.0)
    raises(r"^corrector: unknown parameter \"momentun\"", ts, *obs, [{"keypoints": s["kp"]}], corrector={"momentun": 0.5})
    raises(r"momentum", ts, *obs, [{"keypoints": s["kp"]}], corrector={"momentum": 1.5})
    raises(r"^certificate: unknown parameter", ts, *obs, [{"keypoints": s["kp"]}], certificate={"eps": 0.1})
    raises(r"^masks\[1\]: is", ts, s["points"], [s["masks"][0], s["masks"][1][:, :10]], s["K"], s["obj_ids"],
           [{"keypoints": s["kp"]}])


def test_engine_and_helpers_bad_inputs(engine, dataset, tmp_path):
    raises(r"^backend: unknown backend \"metal\"", cp.Engine, dataset / "models", backend="metal")
    raises(r"nowhere", cp.Engine, tmp_path / "nowhere")
    raises(r"no obj_XXXXXX.ply", cp.Engine, tmp_path)
    raises(r"^obj_id: unknown obj_id 99", engine.diameter, 99)
    raises(r"^obj_id: unknown obj_id -3", engine.keypoints, -3)
    raises(r"^points: is empty", cp.robust_centroid, np.zeros((0, 3)), 10.0)
    raises(r"^points: expected an \(n, 3\) array", cp.robust_centroid, np.zeros((4, 2)), 10.0)
    raises(r"^diameter: ", cp.robust_centroid, np.zeros((4, 3)), 0.0)
    raises(r"^diameter: ", cp.robust_centroid, np.zeros((4, 3)), float("nan"))
