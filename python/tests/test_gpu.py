"""GPU and CPU engines agree on a small batch (lavapipe in CI). Without a GPU adapter these
tests skip with the reason, unless CERTIPOSE_REQUIRE_GPU=1, where a missing adapter fails."""

import numpy as np
import pytest

import certipose as cp
from conftest import REQUIRE_GPU


@pytest.fixture(scope="module")
def gpu(dataset):
    try:
        return cp.Engine(dataset / "models", backend="gpu")
    except RuntimeError as e:
        if REQUIRE_GPU:
            pytest.fail(f"CERTIPOSE_REQUIRE_GPU=1 but no GPU engine: {e}")
        pytest.skip(f"no GPU adapter ({e}); install mesa-vulkan-drivers for lavapipe")


@pytest.fixture(scope="module")
def small(obs, gt, by_object, engine):
    obj, idx = by_object
    idx = idx[:4]
    rng = np.random.default_rng(2)
    b = engine.keypoints(obj).astype(np.float64)
    R, t = gt[0][idx], gt[1][idx]
    kp = np.einsum("bij,nj->bni", R, b) + t[:, None, :]
    kp = (kp + rng.normal(scale=0.1 * engine.diameter(obj), size=kp.shape)).astype(np.float32)
    return dict(points=[obs.points[i] for i in idx], masks=[obs.masks[i] for i in idx],
                K=obs.K[idx], obj_ids=obs.obj_ids[idx], kp=kp, R=R, t=t, d=engine.diameter(obj))


def angle(a, b):
    c = np.clip((np.trace(a.T @ b) - 1) / 2, -1.0, 1.0)
    return float(np.arccos(c))


def test_auto_backend_picks_a_hardware_gpu_and_not_a_software_one(gpu, dataset):
    """`backend="auto"` takes the GPU when it is real hardware; over a software adapter
    (lavapipe/llvmpipe, slower than the CPU twin) it takes the CPU and says why."""
    assert gpu.backend == "gpu"
    auto = cp.Engine(dataset / "models")
    software = any(s in gpu.device.lower() for s in ("llvmpipe", "lavapipe", "swiftshader", "software"))
    assert auto.backend == ("cpu" if software else "gpu"), (gpu.device, auto.backend_reason)
    if software:
        assert "software" in auto.backend_reason and gpu.device.split(" (")[0] in auto.backend_reason


def test_gpu_and_cpu_agree(gpu, engine, small):
    s = small
    params = {"max_iterations": 20, "tolerance": 0.0}
    a = gpu.correct(s["points"], s["kp"], s["obj_ids"], params=params)
    b = engine.correct(s["points"], s["kp"], s["obj_ids"], params=params)
    np.testing.assert_array_equal(a["iterations"], b["iterations"])
    for i in range(len(s["points"])):
        assert angle(a["R"][i], b["R"][i]) <= 2e-2, i
    np.testing.assert_allclose(a["t"], b["t"], atol=1e-2 * s["d"])
    ca = gpu.certify(s["R"], s["t"], s["points"], s["masks"], s["K"], s["obj_ids"])
    cb = engine.certify(s["R"], s["t"], s["points"], s["masks"], s["K"], s["obj_ids"])
    np.testing.assert_allclose(ca["frac3d"], cb["frac3d"], atol=2e-3)
    np.testing.assert_allclose(ca["ratio2d"], cb["ratio2d"], atol=2e-3)
    ests = [{"R": s["R"], "t": s["t"]}]
    frozen = {"max_iterations": 0}
    ta = gpu.training_step(s["points"], s["masks"], s["K"], s["obj_ids"], ests, corrector=frozen)[0]
    tb = engine.training_step(s["points"], s["masks"], s["K"], s["obj_ids"], ests, corrector=frozen)[0]
    np.testing.assert_array_equal(ta["oc"], tb["oc"])
    np.testing.assert_allclose(ta["loss"], tb["loss"], rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(ta["grad_t"], tb["grad_t"], rtol=1e-2, atol=1e-6)


def test_bop19_renders_on_the_gpu_give_the_cpu_recalls(gpu, dataset):
    # `gpu` only checks for an adapter; evaluate opens its own backend.
    results = dataset / "predictions" / "pose_s0.30.csv"
    c = cp.evaluate(dataset, results, bop19=True, backend="cpu")["bop19"]
    g = cp.evaluate(dataset, results, bop19=True, backend="gpu")["bop19"]
    # The z-buffers differ at most on triangle-edge pixels: VSD per estimate within 0.005.
    assert len(g["errors"]) == len(c["errors"])
    for a, b in zip(g["errors"], c["errors"]):
        assert (a["row"], a["gt_id"]) == (b["row"], b["gt_id"])
        assert np.max(np.abs(np.array(a["vsd"]) - np.array(b["vsd"]))) <= 0.005
        assert a["mssd"] == b["mssd"] and a["mspd"] == b["mspd"]
    assert abs(g["overall"]["ar_vsd"] - c["overall"]["ar_vsd"]) <= 0.01
