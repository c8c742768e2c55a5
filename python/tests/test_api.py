"""The API round trip on a dataset written by `certipose synth`: models, BOP loading,
correct, certify, training_step, robust_centroid, threads."""

import json
import shutil
import threading

import numpy as np
import pytest

import certipose as cp
from conftest import posed_keypoints


def noisy_keypoints(engine, obs, gt, sigma, seed=0):
    """Ground-truth keypoints plus Gaussian noise of σ·D per coordinate, per observation."""
    rng = np.random.default_rng(seed)
    out = []
    for i, obj in enumerate(obs.obj_ids):
        y = posed_keypoints(engine, int(obj), gt[0][i], gt[1][i])
        out.append((y + rng.normal(scale=sigma * engine.diameter(int(obj)), size=y.shape)).astype(np.float32))
    return out


def keypoint_error(engine, obj_ids, R, t, gt_R, gt_t):
    """Mean distance (in D) between the model keypoints at the estimate and at the truth."""
    errs = []
    for i, obj in enumerate(obj_ids):
        a = posed_keypoints(engine, int(obj), R[i], t[i])
        b = posed_keypoints(engine, int(obj), gt_R[i], gt_t[i])
        errs.append(np.linalg.norm(a - b, axis=1).mean() / engine.diameter(int(obj)))
    return np.asarray(errs)


def test_engine_models(engine):
    assert engine.obj_ids == [1, 2, 3, 4]
    assert engine.backend == "cpu"
    assert isinstance(engine.device, str) and engine.device
    for obj in engine.obj_ids:
        kp = engine.keypoints(obj)
        assert kp.dtype == np.float32 and kp.ndim == 2 and kp.shape[1] == 3 and len(kp) >= 4
        assert 10.0 < engine.diameter(obj) < 1000.0
        # Keypoints lie on or near the model (model frame, mm): within one diameter of 0.
        assert np.linalg.norm(kp, axis=1).max() < engine.diameter(obj)
    assert "Engine(" in repr(engine)


def test_load_observations(dataset, obs, gt):
    assert len(obs) >= 10
    assert len(obs.masks) == len(obs.points) == len(obs.keys) == len(obs) == len(obs.obj_ids)
    assert obs.K.shape == (len(obs), 3, 3) and obs.K.dtype == np.float32
    assert obs.obj_ids.dtype == np.int64
    for p, m, (R, t) in zip(obs.points, obs.masks, zip(*gt)):
        assert p.dtype == np.float32 and p.ndim == 2 and p.shape[1] == 3 and len(p) > 0
        assert m.dtype == np.bool_ and m.shape == (240, 320)
        assert len(p) <= m.sum()
        # Observed points sit around the object's true translation (camera frame, mm).
        assert np.linalg.norm(np.median(p, axis=0) - t) < 200.0
    assert all(isinstance(s["reason"], str) for s in obs.skipped)
    # Every annotated instance is either an observation or skipped.
    total = 0
    for scene in sorted((dataset / "test").iterdir()):
        import json

        total += sum(len(v) for v in json.loads((scene / "scene_gt.json").read_text()).values())
    assert len(obs) + len(obs.skipped) == total
    sub = cp.bop.load_observations(dataset, obj_ids=[int(obs.obj_ids[0])], max_points=50, with_gt=True)
    assert set(sub.obj_ids.tolist()) == {int(obs.obj_ids[0])}
    assert all(len(p) <= 50 for p in sub.points)
    assert sub.gt_R.shape == (len(sub), 3, 3)
    j = obs.keys.index(sub.keys[0])
    np.testing.assert_allclose(sub.gt_R[0], gt[0][j], atol=1e-6)
    assert len(obs.subset([0, 2])) == 2


def test_load_observations_from_detections(dataset, tmp_path):
    """The detector's RLE file gives the same observations as its PNG folder, without
    scene_gt.json; low-scoring detections are left out; a broken file is a ValueError."""
    det = dataset / "detections_test.json"
    png = cp.bop.load_observations(dataset, masks="mask_detected", max_points=300, seed=3)
    # A copy of the dataset without scene_gt.json: the detections alone name the objects.
    bare = tmp_path / "bare"
    shutil.copytree(dataset, bare, ignore=shutil.ignore_patterns("scene_gt*.json"))
    assert not list(bare.glob("test/*/scene_gt.json"))
    got = cp.bop.load_observations(bare, detections=bare / "detections_test.json", max_points=300, seed=3)
    assert got.keys == png.keys and len(got) >= 10
    np.testing.assert_array_equal(got.obj_ids, png.obj_ids)
    for a, b, ma, mb in zip(got.points, png.points, got.masks, png.masks):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ma, mb)
    assert [s["key"] for s in got.skipped] == [s["key"] for s in png.skipped]
    scores = [d["score"] for d in json.loads(det.read_text())]
    high = cp.bop.load_observations(dataset, detections=det, det_score_min=0.9)
    assert 0 < len(high) < len(got) and len(high) <= sum(s >= 0.9 for s in scores)
    with pytest.raises(ValueError, match="with_gt"):
        cp.bop.load_observations(dataset, detections=det, with_gt=True)
    bad = tmp_path / "bad.json"
    bad.write_text(det.read_text().replace('"size":[240,320]', '"size":[240,321]', 1))
    with pytest.raises(ValueError, match=r"bad.json: \[0\].segmentation.counts: counts sum to 76800"):
        cp.bop.load_observations(dataset, detections=bad)


def test_missing_dataset_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="nowhere"):
        cp.bop.load_observations(tmp_path / "nowhere")


def test_correct_shapes_and_accuracy(engine, obs, gt):
    kp = noisy_keypoints(engine, obs, gt, sigma=0.3)
    out = engine.correct(obs.points, kp, obs.obj_ids)
    b = len(obs)
    assert out["R"].shape == (b, 3, 3) and out["t"].shape == (b, 3)
    assert out["objective"].shape == (b,) and out["iterations"].shape == (b,)
    # Different objects have different keypoint counts: keypoint outputs come back as lists.
    assert isinstance(out["keypoints"], list) and len(out["keypoints"]) == b
    for y, yt, d in zip(out["keypoints"], kp, out["delta"]):
        assert y.shape == yt.shape == d.shape
        np.testing.assert_allclose(y, yt + d, atol=1e-3)
    # Rotations are rotations.
    for R in out["R"]:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-4)
        assert np.linalg.det(R) > 0
    naive = engine.correct(obs.points, kp, obs.obj_ids, method="naive")
    assert np.isnan(naive["objective"]).all() and (naive["iterations"] == 0).all()
    e_raw = keypoint_error(engine, obs.obj_ids, naive["R"], naive["t"], *gt)
    e_rob = keypoint_error(engine, obs.obj_ids, out["R"], out["t"], *gt)
    assert np.median(e_rob) < np.median(e_raw), (e_rob, e_raw)
    icp = engine.correct(obs.points, kp, obs.obj_ids, method="icp")
    assert np.median(keypoint_error(engine, obs.obj_ids, icp["R"], icp["t"], *gt)) < np.median(e_raw)
    nonrobust = engine.correct(obs.points[:2], kp[:2], obs.obj_ids[:2], method="nonrobust",
                               params={"max_iterations": 5})
    assert (nonrobust["iterations"] <= 5).all()


def test_multistart_corrects_better_than_robust_at_high_noise(engine, obs, gt):
    kp = noisy_keypoints(engine, obs, gt, sigma=0.25, seed=4)
    robust = engine.correct(obs.points, kp, obs.obj_ids)
    ms = engine.correct(obs.points, kp, obs.obj_ids, method="multistart")
    e_rob = keypoint_error(engine, obs.obj_ids, robust["R"], robust["t"], *gt)
    e_ms = keypoint_error(engine, obs.obj_ids, ms["R"], ms["t"], *gt)
    assert np.mean(e_ms) < np.mean(e_rob) and np.median(e_ms) < 0.05, (e_ms, e_rob)
    # Every start's iterations count; corrected keypoints are the model's at the pose.
    assert (ms["iterations"] > robust["iterations"]).all()
    for y, R, t, obj in zip(ms["keypoints"], ms["R"], ms["t"], obs.obj_ids):
        np.testing.assert_allclose(y, posed_keypoints(engine, int(obj), R, t), atol=1e-2)


def test_depth_certificate_from_loaded_depth(engine, dataset, gt):
    det = cp.bop.load_observations(dataset, masks="mask_detected", with_gt=True)
    assert len(det.depth) == len(det) and det.depth[0].dtype == np.float32
    assert det.depth[0].shape == det.masks[0].shape and det.depth[0].max() > 100.0
    depth = {"kind": "depth"}
    truth = engine.certify(det.gt_R, det.gt_t, det.points, det.masks, det.K, det.obj_ids,
                           params=depth, depth=det.depth)
    paper = engine.certify(det.gt_R, det.gt_t, det.points, det.masks, det.K, det.obj_ids)
    assert truth["oc"].mean() >= 0.9 and truth["oc"].mean() >= paper["oc"].mean(), (truth, paper)
    # Ground truth moved by 0.1·D toward the camera renders in front of the observed surface.
    D = np.array([engine.diameter(int(i)) for i in det.obj_ids])
    moved = det.gt_t - (0.1 * D)[:, None] * det.gt_t / np.linalg.norm(det.gt_t, axis=1, keepdims=True)
    wrong = engine.certify(det.gt_R, moved, det.points, det.masks, det.K, det.obj_ids,
                           params=depth, depth=det.depth)
    assert wrong["oc"].mean() <= 0.1, wrong["oc"]
    with pytest.raises(ValueError, match="depth"):
        engine.certify(det.gt_R, det.gt_t, det.points, det.masks, det.K, det.obj_ids, params=depth)
    with pytest.raises(ValueError, match=r"depth\[0\]: expected shape"):
        engine.certify(det.gt_R, det.gt_t, det.points, det.masks, det.K, det.obj_ids,
                       params=depth, depth=[d[:10] for d in det.depth])


def test_correct_one_object_stacks_and_accepts_float64(engine, obs, gt, by_object):
    obj, idx = by_object
    sub = obs.subset(idx)
    kp = np.stack([k.astype(np.float64) for k in noisy_keypoints(engine, sub, (gt[0][idx], gt[1][idx]), 0.1)])
    pts64 = [p.astype(np.float64) for p in sub.points]
    a = engine.correct(pts64, kp, sub.obj_ids.astype(np.int32))
    b = engine.correct(sub.points, kp.astype(np.float32), sub.obj_ids)
    assert a["keypoints"].shape == kp.shape and a["delta"].shape == kp.shape
    np.testing.assert_array_equal(a["R"], b["R"])
    # Per-object params dict: only that object's corrector changes.
    c = engine.correct(sub.points, kp, sub.obj_ids, params={obj: {"max_iterations": 1}})
    assert (c["iterations"] <= 1).all()


def test_certify_ground_truth_and_wrong_poses(engine, obs, gt):
    cert = engine.certify(gt[0], gt[1], obs.points, obs.masks, obs.K, obs.obj_ids)
    b = len(obs)
    for key in ("frac3d", "oc3d", "ratio2d", "oc2d", "oc"):
        assert cert[key].shape == (b,)
    assert cert["oc"].dtype == np.bool_
    np.testing.assert_array_equal(cert["oc"], cert["oc3d"] & cert["oc2d"])
    # Noise-free depth under mask_visib: the true poses are certified almost everywhere.
    assert cert["oc"].mean() >= 0.8, cert
    shifted = gt[1] + np.array([0.0, 0.0, 300.0])
    bad = engine.certify(gt[0], shifted, obs.points, obs.masks, obs.K[0], obs.obj_ids)
    assert not bad["oc"].any()
    assert (bad["frac3d"] < cert["frac3d"]).all()
    strict = engine.certify(gt[0], gt[1], obs.points, obs.masks, obs.K, obs.obj_ids,
                            params={"eps_3d": 1e-4})
    assert not strict["oc3d"].any()


def test_training_step(engine, obs, gt, by_object):
    obj, idx = by_object
    sub = obs.subset(idx)
    R, t = gt[0][idx], gt[1][idx]
    kp = np.stack(noisy_keypoints(engine, sub, (R, t), 0.05, seed=3))
    steps = engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids,
                                 [{"keypoints": kp}, {"R": R, "t": t}])
    assert len(steps) == 2
    b, n = kp.shape[:2]
    for s in steps:
        for key in ("loss", "loss_self", "loss_sup", "loss_correction", "oc", "objective", "iterations"):
            assert s[key].shape == (b,), key
        assert s["R"].shape == (b, 3, 3) and s["t"].shape == (b, 3)
        assert s["keypoints"].shape == (b, n, 3) and s["delta"].shape == (b, n, 3)
        np.testing.assert_allclose(s["loss"], s["loss_self"] + s["loss_sup"] + s["loss_correction"], rtol=1e-5, atol=1e-7)
        assert (s["loss"] >= 0).all()
    assert steps[0]["grad_keypoints"].shape == (b, n, 3) and "grad_R" not in steps[0]
    assert steps[1]["grad_R"].shape == (b, 3, 3) and steps[1]["grad_t"].shape == (b, 3)
    assert "grad_keypoints" not in steps[1]
    # Near-true estimates of clean data are certified.
    assert steps[1]["oc"].mean() >= 0.5
    # Pose gradient = chain rule of the keypoint gradient through ỹ = R b + t.
    imp = engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids, [{"keypoints": kp}],
                               rule="implicit", weight=2.0)[0]
    d = engine.diameter(obj)
    np.testing.assert_allclose(imp["grad_keypoints"], -2.0 * 2.0 * imp["delta"] / (n * d * d), rtol=1e-4, atol=1e-9)


def test_the_pseudo_label_term_pulls_every_estimate_toward_the_first_certified_one(engine, obs, gt, by_object):
    """ν‖ỹ_k − ŷ*‖²/(N·D²) with ŷ* the corrected keypoints of the observation's first certified
    estimate; nothing where none certifies; gradient 2ν(ỹ_k − ŷ*)/(N·D²) (with λ = 0 and the
    implicit rule, the whole gradient); ν is in the loss and checked."""
    obj, idx = by_object
    sub = obs.subset(idx)
    R, t = gt[0][idx], gt[1][idx]
    b_model = engine.keypoints(obj).astype(np.float64)
    # A near-true pose estimate first (it certifies), a far-off keypoint estimate second.
    far = np.stack(noisy_keypoints(engine, sub, (R, t), 0.6, seed=5))
    ests = [{"R": R, "t": t}, {"keypoints": far}]
    nu = 0.8
    steps = engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids, ests, rule="implicit", weight=0.0,
                                 pseudo_label=nu)
    off = engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids, ests, rule="implicit", weight=0.0)
    n, d = b_model.shape[0], engine.diameter(obj)
    oc = np.stack([s["oc"] for s in steps])
    assert oc[0].mean() >= 0.5 and not oc.all(), oc
    first = np.where(oc.any(axis=0), oc.argmax(axis=0), -1)
    inputs = [np.einsum("bij,nj->bni", R, b_model) + t[:, None, :], far]
    pulled = 0
    for k, s in enumerate(steps):
        for o in range(len(idx)):
            if first[o] < 0:
                assert s["loss_pseudo"][o] == 0.0
                continue
            target = steps[first[o]]["keypoints"][o].astype(np.float64)
            r = inputs[k][o] - target
            np.testing.assert_allclose(s["loss_pseudo"][o], nu * (r**2).sum() / (n * d * d), rtol=1e-4, atol=1e-9)
            pulled += int(k != first[o])
            if "grad_keypoints" in s:
                np.testing.assert_allclose(s["grad_keypoints"][o], 2 * nu * r / (n * d * d), rtol=1e-3, atol=1e-9)
        np.testing.assert_allclose(s["loss"], s["loss_self"] + s["loss_sup"] + s["loss_correction"] + s["loss_pseudo"],
                                   rtol=1e-5, atol=1e-7)
        # Off by default: the same step without the term.
        assert (off[k]["loss_pseudo"] == 0).all()
        np.testing.assert_allclose(off[k]["loss"], s["loss"] - s["loss_pseudo"], rtol=1e-5, atol=1e-7)
    assert pulled >= 3, pulled
    with pytest.raises(ValueError, match="pseudo_label"):
        engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids, ests, pseudo_label=-1.0)
    # The scored pick: ŷ* is the certified estimate whose frac3d·ratio2d is largest (ties to order).
    scored = engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids, ests, rule="implicit", weight=0.0,
                                  pseudo_label=nu, pseudo_label_pick="scored")
    agree = np.stack([s["frac3d"].astype(np.float64) * s["ratio2d"].astype(np.float64) for s in scored])
    best = np.where(oc, agree, -np.inf).argmax(axis=0)
    for k, s in enumerate(scored):
        for o in np.flatnonzero(oc.any(axis=0)):
            r = inputs[k][o] - scored[best[o]]["keypoints"][o].astype(np.float64)
            np.testing.assert_allclose(s["loss_pseudo"][o], nu * (r**2).sum() / (n * d * d), rtol=1e-4, atol=1e-9)
    with pytest.raises(ValueError, match='pseudo_label_pick: unknown pick .best.'):
        engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids, ests, pseudo_label_pick="best")


def test_pose_gradient_is_the_keypoint_chain_rule(engine, obs, gt, by_object):
    obj, idx = by_object
    sub = obs.subset(idx[:3])
    R, t = gt[0][idx[:3]], gt[1][idx[:3]]
    b_model = engine.keypoints(obj).astype(np.float64)
    kp = np.einsum("bij,nj->bni", R, b_model) + t[:, None, :]
    ests = [{"keypoints": kp}, {"R": R, "t": t}]
    sk, sp = engine.training_step(sub.points, sub.masks, sub.K, sub.obj_ids, ests, weight=0.5)
    g = sk["grad_keypoints"].astype(np.float64)
    np.testing.assert_allclose(sp["grad_t"], g.sum(axis=1), rtol=1e-3, atol=1e-7)
    np.testing.assert_allclose(sp["grad_R"], np.einsum("bni,nj->bij", g, b_model), rtol=1e-3, atol=1e-6)


def test_robust_centroid(engine):
    rng = np.random.default_rng(1)
    inliers = rng.normal(scale=10.0, size=(200, 3)) + np.array([5.0, -3.0, 600.0])
    outliers = rng.uniform(-500, 500, size=(40, 3)) + np.array([0.0, 0.0, 600.0])
    pts = np.concatenate([inliers, outliers])
    c = cp.robust_centroid(pts, 100.0)
    assert c.shape == (3,) and c.dtype == np.float32
    assert np.linalg.norm(c - inliers.mean(axis=0)) < 5.0
    assert np.linalg.norm(pts.mean(axis=0) - inliers.mean(axis=0)) > np.linalg.norm(c - inliers.mean(axis=0))


def test_threads_share_one_engine(engine, obs, gt):
    kp = noisy_keypoints(engine, obs, gt, sigma=0.2)
    expected = engine.correct(obs.points, kp, obs.obj_ids)
    results = [None] * 4

    def work(i):
        results[i] = engine.correct(obs.points, kp, obs.obj_ids)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for r in results:
        np.testing.assert_array_equal(r["R"], expected["R"])
        np.testing.assert_array_equal(r["t"], expected["t"])


def test_adds_and_auc(engine, obs, gt):
    gt_R, gt_t = gt
    zero = engine.adds(gt_R, gt_t, gt_R, gt_t, obs.obj_ids)
    assert zero.shape == (len(obs),) and zero.dtype == np.float32
    assert np.all(zero < 1e-3)
    # A shift by s mm along x: ADD-S is positive and at most s (nearest posed vertex).
    shifted = engine.adds(gt_R, gt_t + np.array([10.0, 0, 0], np.float32), gt_R, gt_t, obs.obj_ids)
    assert np.all(shifted > 0.5) and np.all(shifted <= 10.0 + 1e-3)
    # The docs/ARCHITECTURE.md §9 example: errors [0.01, 0.02, 0.2], threshold 0.1 → 0.6333.
    assert abs(cp.auc([0.01, 0.02, 0.2], 0.1) - 0.63333) < 1e-4
    assert cp.auc([np.nan, 0.01], 0.1) == pytest.approx(cp.auc([np.inf, 0.01], 0.1))
    with pytest.raises(ValueError, match="threshold"):
        cp.auc([0.1], 0.0)
    with pytest.raises(ValueError, match="errors"):
        cp.auc(np.zeros((2, 2)), 0.1)
    with pytest.raises(ValueError, match="gt_t"):
        engine.adds(gt_R, gt_t, gt_R, gt_t[:1], obs.obj_ids)


def test_auto_backend_prefers_the_cpu_twin_over_a_software_adapter(dataset):
    eng = cp.Engine(dataset / "models", backend="auto")
    assert eng.backend_reason and eng.backend in ("gpu", "cpu")
    if eng.backend == "cpu":
        assert "software" in eng.backend_reason or "no GPU" in eng.backend_reason, eng.backend_reason
    else:
        assert "software" not in eng.backend_reason and "GPU adapter" in eng.backend_reason
    assert cp.Engine(dataset / "models", backend="cpu").backend_reason == "asked for"
