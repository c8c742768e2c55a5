"""certipose.torch: the self-training loss as an autograd Function (skipped without torch)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="PyTorch is not installed (pip install torch)")
import certipose.torch as cpt  # noqa: E402

FROZEN = {"max_iterations": 0}  # Δ = 0: the corrector does not move the estimate
LOOSE = {"eps_3d": 0.2, "p_3d": 0.5, "tau_2d": 0.3}  # certify estimates a few % of D off


@pytest.fixture(scope="module")
def batch(obs, gt, by_object, engine):
    """Three observations of one object with near-true keypoints (certified, so L_self trains)."""
    obj, idx = by_object
    idx = idx[:3]
    b = engine.keypoints(obj).astype(np.float64)
    R, t = gt[0][idx], gt[1][idx]
    rng = np.random.default_rng(5)
    kp = np.einsum("bij,nj->bni", R, b) + t[:, None, :]
    kp = kp + rng.normal(scale=0.01 * engine.diameter(obj), size=kp.shape)
    return dict(points=[obs.points[i] for i in idx], masks=[obs.masks[i] for i in idx],
                K=obs.K[idx], obj_ids=obs.obj_ids[idx], kp=kp, R=R, t=t)


def test_backward_fills_grad_and_last(engine, batch):
    loss_fn = cpt.SelfTrainingLoss(engine)
    kp = torch.tensor(batch["kp"], dtype=torch.float32, requires_grad=True)
    R = torch.tensor(batch["R"], dtype=torch.float64, requires_grad=True)
    t = torch.tensor(batch["t"], dtype=torch.float64, requires_grad=True)
    loss = loss_fn(batch["points"], batch["masks"], batch["K"], batch["obj_ids"], [kp, (R, t)])
    assert loss.ndim == 0 and loss.dtype == torch.float32
    loss.backward()
    assert kp.grad is not None and kp.grad.shape == kp.shape and kp.grad.dtype == torch.float32
    assert R.grad is not None and R.grad.shape == R.shape and R.grad.dtype == torch.float64
    assert t.grad is not None and t.grad.shape == t.shape
    assert torch.isfinite(kp.grad).all() and kp.grad.abs().sum() > 0
    last = loss_fn.last
    assert len(last) == 2 and last[0]["oc"].shape == (3,) and last[1]["R"].shape == (3, 3, 3)
    total = sum(float(s["loss"].sum()) for s in last) / 3
    assert abs(loss.item() - total) <= 1e-5 * max(1.0, total)
    # The backward pass hands torch exactly the engine's gradients (mean over B → 1/B).
    np.testing.assert_allclose(kp.grad.numpy(), last[0]["grad_keypoints"] / 3, rtol=1e-6)
    np.testing.assert_allclose(R.grad.numpy(), last[1]["grad_R"] / 3, rtol=1e-6)


def test_gradient_matches_central_differences(engine, batch):
    """One estimator, λ = 0, straight-through, frozen corrector: the gradient is exactly the
    derivative of the forward value. The estimates are shifted by 0.05·D (loose certificate
    thresholds keep them certified) so that the gradient stands well above the engine's f32
    round-off (~1e-6 /mm). Central differences with h = 0.05 mm; tolerance: 5% of the
    gradient's norm per observation, plus 1e-6 /mm."""
    loss_fn = cpt.SelfTrainingLoss(engine, rule="straight_through", weight=0.0, corrector=FROZEN,
                                   certificate=LOOSE, reduction="sum")
    obs = (batch["points"], batch["masks"], batch["K"], batch["obj_ids"])
    d = engine.diameter(int(batch["obj_ids"][0]))
    base = batch["kp"] + np.array([0.05 * d, -0.02 * d, 0.03 * d])
    kp0 = torch.tensor(base, dtype=torch.float64, requires_grad=True)
    loss = loss_fn(*obs, [kp0])
    assert loss_fn.last[0]["oc"].all(), "the near-true estimates must be certified"
    assert (loss_fn.last[0]["iterations"] == 0).all()
    loss.backward()
    grad = kp0.grad.numpy()
    h = 0.05
    fd = np.zeros_like(grad)
    with torch.no_grad():
        for idx in np.ndindex(*grad.shape):
            plus, minus = base.copy(), base.copy()
            plus[idx] += h
            minus[idx] -= h
            fp = float(loss_fn(*obs, [torch.tensor(plus)]))
            fm = float(loss_fn(*obs, [torch.tensor(minus)]))
            fd[idx] = (fp - fm) / (2 * h)
    for o in range(grad.shape[0]):
        err = np.linalg.norm(fd[o] - grad[o])
        assert np.linalg.norm(grad[o]) > 2e-5
        assert err <= 0.05 * np.linalg.norm(grad[o]) + 1e-6, (o, err, np.linalg.norm(grad[o]))


def test_sgd_step_on_a_learnable_offset_lowers_the_loss(engine, batch):
    """A tiny estimator: fixed noisy keypoints plus a learnable (N, 3) offset (mm)."""
    rng = np.random.default_rng(11)
    bias = rng.normal(scale=8.0, size=(1, batch["kp"].shape[1], 3))
    detected = torch.tensor(batch["kp"] + bias, dtype=torch.float32)
    offset = torch.nn.Parameter(torch.zeros(detected.shape[1:]))
    opt = torch.optim.SGD([offset], lr=2.0e4)
    loss_fn = cpt.SelfTrainingLoss(engine, rule="straight_through", weight=1.0)
    obs = (batch["points"], batch["masks"], batch["K"], batch["obj_ids"])
    loss0 = loss_fn(*obs, [detected + offset])
    opt.zero_grad()
    loss0.backward()
    assert offset.grad is not None and offset.grad.abs().sum() > 0
    opt.step()
    with torch.no_grad():
        loss1 = loss_fn(*obs, [detected + offset])
    assert loss1.item() < loss0.item(), (loss0.item(), loss1.item())


def test_bad_outputs_are_value_errors(engine, batch):
    loss_fn = cpt.SelfTrainingLoss(engine)
    obs = (batch["points"], batch["masks"], batch["K"], batch["obj_ids"])
    with pytest.raises(ValueError, match="^outputs: no estimators"):
        loss_fn(*obs, [])
    with pytest.raises(ValueError, match=r"^outputs\[0\]: expected"):
        loss_fn(*obs, [np.zeros((3, 4, 3))])
    with pytest.raises(ValueError, match="^rule: unknown rule"):
        cpt.SelfTrainingLoss(engine, rule="exact")
    with pytest.raises(ValueError, match=r"estimates\[0\]\[\"keypoints\"\]"):
        loss_fn(*obs, [torch.zeros(3, 2, 3, requires_grad=True)])


def test_the_loss_takes_the_method_and_the_depth_certificate(engine, obs, batch, by_object):
    """`method="multistart"` with the depth certificate corrects and certifies against the depth
    images (as `certipose correct --method multistart --certificate depth`); the depth kind
    without depth is a clear error."""
    obj, idx = by_object
    depth = [obs.depth[i] for i in idx[:3]]
    kp = torch.tensor(batch["kp"], dtype=torch.float32, requires_grad=True)
    args = (batch["points"], batch["masks"], batch["K"], batch["obj_ids"], [kp])
    new = cpt.SelfTrainingLoss(engine, method="multistart", certificate={"kind": "depth"})
    loss = new(*args, depth=depth)
    loss.backward()
    assert torch.isfinite(kp.grad).all()
    # Near-true keypoints: the depth certificate passes them.
    assert new.last[0]["oc"].all(), new.last[0]
    direct = engine.correct(batch["points"], batch["kp"].astype(np.float32), batch["obj_ids"], method="multistart",
                            masks=batch["masks"], K=batch["K"], depth=depth, certificate={"kind": "depth"})
    np.testing.assert_allclose(new.last[0]["R"], direct["R"], atol=1e-6)
    with pytest.raises(ValueError, match="depth"):
        new(*args)
    with pytest.raises(ValueError, match="method"):
        cpt.SelfTrainingLoss(engine, method="best")(*args, depth=depth)


def test_a_mixed_object_batch_takes_one_keypoint_tensor_per_observation(engine, obs, gt):
    """Objects with different keypoint counts in one batch: a list of B (N_i, 3) tensors per
    estimator. Each gets the engine's gradient of its own observation, the same as when that
    observation is alone in its object's batch (the loss is a mean over the batch: × B)."""
    picks = []
    for oid in engine.obj_ids[:3]:
        i = np.flatnonzero(obs.obj_ids == oid)
        if len(i):
            picks.append(int(i[0]))
    assert len({len(engine.keypoints(int(obs.obj_ids[i]))) for i in picks}) > 1, "needs different N"
    R, t = gt
    rng = np.random.default_rng(3)
    kps = []
    for i in picks:
        b = engine.keypoints(int(obs.obj_ids[i])).astype(np.float64)
        kps.append(b @ R[i].T + t[i] + rng.normal(scale=2.0, size=b.shape))
    loss_fn = cpt.SelfTrainingLoss(engine, certificate=LOOSE)
    ys = [torch.tensor(k, requires_grad=True) for k in kps]
    sel = np.array(picks)
    loss = loss_fn([obs.points[i] for i in picks], [obs.masks[i] for i in picks], obs.K[sel], obs.obj_ids[sel], [ys])
    loss.backward()
    for j, i in enumerate(picks):
        alone = [torch.tensor(kps[j][None], requires_grad=True)]
        single = loss_fn([obs.points[i]], [obs.masks[i]], obs.K[[i]], obs.obj_ids[[i]], alone)
        single.backward()
        assert ys[j].grad.shape == kps[j].shape
        np.testing.assert_allclose(ys[j].grad.numpy() * len(picks), alone[0].grad.numpy()[0], rtol=1e-5, atol=1e-9)
    with pytest.raises(ValueError, match=r"outputs\[0\]: expected .* a list of B = 3"):
        loss_fn([obs.points[i] for i in picks], [obs.masks[i] for i in picks], obs.K[sel], obs.obj_ids[sel], [ys[:2]])


def test_the_loss_and_the_engine_take_multistarts_near_symmetric_turns(engine, obs, gt):
    """`turns` reaches multistart in the loss's step as in `Engine.correct(multistart=...)`: started
    from the bundled mug's true poses turned by 90° about its axis, the turns bring results back
    toward the truth where the depth image shows the handle; without them they stay turned. Out of
    range is refused up front."""
    idx = np.flatnonzero(obs.obj_ids == 3)[:6]
    assert len(idx) >= 3, "the test set needs mugs"
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    R, t = gt[0][idx] @ quarter, gt[1][idx]
    kp = (np.einsum("bij,nj->bni", R, engine.keypoints(3).astype(np.float64)) + t[:, None, :]).astype(np.float32)
    args = ([obs.points[i] for i in idx], [obs.masks[i] for i in idx], obs.K[idx], obs.obj_ids[idx])
    depth = [obs.depth[i] for i in idx]

    def off(r):
        return np.degrees(np.arccos(np.clip((np.einsum("bij,bij->b", r, gt[0][idx]) - 1) / 2, -1, 1)))

    got = {}
    for turns in (0.0, 0.03):
        loss_fn = cpt.SelfTrainingLoss(engine, method="multistart", certificate={"kind": "depth"}, turns=turns)
        loss_fn(*args, [torch.tensor(kp, requires_grad=True)], depth=depth).backward()
        direct = engine.correct(*args[:1], kp, args[3], method="multistart", masks=args[1], K=args[2], depth=depth,
                                certificate={"kind": "depth"}, multistart={"turns": turns})
        np.testing.assert_allclose(loss_fn.last[0]["R"], direct["R"], atol=1e-6)
        got[turns] = off(direct["R"])
    # (4 mugs here: 34°, 87°, 95° and 80° off without the turns; 56°, 67°, 0.2° and 6.4° with.)
    assert (got[0.0] > 30).all(), got
    assert (got[0.03] < 15).sum() >= 2, got
    with pytest.raises(ValueError, match="turns: 1.5 is out of range"):
        cpt.SelfTrainingLoss(engine, method="multistart", turns=1.5)
