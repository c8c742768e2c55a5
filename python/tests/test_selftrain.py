"""The self-training loop (docs/ARCHITECTURE.md §14) on tiny datasets written by `certipose synth`: the
command line's help and errors, checkpoints and an exact resume, labels never read while
self-training, and the evaluation's ensemble rule."""

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import certipose as cp  # noqa: E402
from certipose.selftrain import (  # noqa: E402
    SelfTrainConfig,
    default_estimators,
    evaluate,
    prepare,
    pretrain,
    reproducible,
    self_train,
)
from conftest import synth_command  # noqa: E402

OBJ = 4
CLAIMS_OBJ = 1  # the can: see test_self_training_raises_the_accuracy_and_the_certified_fraction
CERT = {"p_3d": 0.8, "tau_2d": 0.8}


@pytest.fixture(scope="session")
def selftrain_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("selftrain")
    base = synth_command()
    for name, seed, split, sensor, detector in [
        ("sim", 1, "train", "ideal", "perfect"),
        ("real", 2, "train", "structured-light", "leaky"),
        ("real", 3, "test", "structured-light", "leaky"),
    ]:
        subprocess.run(base + ["synth", "--out", str(root / name), "--seed", str(seed), "--scenes", "6", "--images", "4",
                               "--split", split, "--sensor", sensor, "--detector", detector, "--upright"],
                       check=True, capture_output=True)
    engine = cp.Engine(root / "sim" / "models", backend="cpu")
    load = lambda d, split, masks, gt: prepare(
        cp.bop.load_observations(root / d, split, masks=masks, max_points=500, obj_ids=[OBJ], with_gt=gt), engine, OBJ)
    return root, engine, load("sim", "train", "mask_visib", True), load("real", "train", "mask_detected", False), \
        load("real", "test", "mask_detected", True)


class Poison:
    """Raises on any use: stands for labels that must not be read."""

    def __getitem__(self, _):
        raise AssertionError("self-training read a ground-truth pose")

    def __len__(self):
        raise AssertionError("self-training read a ground-truth pose")


def assert_resumes_exactly(engine, base, real, config, stop, out, straight, log):
    """A run of `config` from `base` stopped after `stop` iterations (checkpoint in `out`) and
    resumed to the end gives the uninterrupted run's losses (`log`) and weights (`straight`)."""
    self_train(engine, copy.deepcopy(base), real, SelfTrainConfig(**{**config.__dict__, "iterations": stop}), out=out, progress=False)
    resumed = copy.deepcopy(base)
    log2 = self_train(engine, resumed, real, config, out=out, resume=True, progress=False)
    assert [r["loss"] for r in log2] == [r["loss"] for r in log]
    for a, b in zip(straight, resumed):
        for (name, p), q in zip(a.state_dict().items(), b.state_dict().values()):
            assert torch.equal(p, q), name


def test_command_line_help_and_errors(tmp_path):
    out = subprocess.run([sys.executable, "-m", "certipose.selftrain", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--sim" in out.stdout and "--resume" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "certipose.selftrain", "--models", str(tmp_path / "nope"),
                          "--sim", str(tmp_path), "--real", str(tmp_path), "--out", str(tmp_path / "o"), "--quiet"],
                         capture_output=True, text=True)
    assert bad.returncode == 1
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "nope" in lines[0], bad.stderr
    # --augment is checked before anything runs, naming the field (here and in the experiment).
    for cli, extra, message in [
        ("certipose.selftrain", ["--models", "m", "--sim", "s", "--real", "r", "--out", "o", "--augment", '{"q": 1}'], "unknown field 'q'"),
        ("certipose.selftrain", ["--models", "m", "--sim", "s", "--real", "r", "--out", "o", "--augment", '{"p": 2}'], "augment.p: 2"),
        ("certipose.selftrain.experiment", ["--augment", "[1]"], "--augment: augment: expected a dict"),
        ("certipose.selftrain.experiment", ["--pseudo-label", "-1"], "--pseudo-label: -1 is out of range"),
        ("certipose.selftrain.experiment", ["--refresh-every", "-1"], "--refresh-every: -1 is out of range"),
        ("certipose.selftrain.experiment", ["--turns", "2"], "--turns: 2 is out of range"),
        ("certipose.selftrain", ["--models", "m", "--sim", "s", "--real", "r", "--out", "o", "--refresh-every", "x"],
         "--refresh-every: 'x' is not an integer"),
        ("certipose.selftrain", ["--models", "m", "--sim", "s", "--real", "r", "--out", "o", "--weight", "nan"],
         "--weight: nan is out of range"),
        ("certipose.selftrain.experiment", ["--supervised-augment", "--augment", "none"], "--supervised-augment: needs the augmented-input term"),
    ]:
        out = subprocess.run([sys.executable, "-m", cli, *extra], capture_output=True, text=True, cwd=tmp_path)
        assert out.returncode == 2 and message in out.stderr, (extra, out.stderr)


def test_checkpoint_resume_is_exact_and_labels_are_never_read(selftrain_data, tmp_path):
    _, engine, sim, real, _ = selftrain_data
    torch.manual_seed(0)
    base = default_estimators(sim)
    pretrain(base, sim, epochs=2, progress=False)
    real.obs.gt_R = real.obs.gt_t = Poison()
    config = SelfTrainConfig(iterations=6, batch_size=8, lr=1e-3, checkpoint_every=3, certificate=CERT, method="robust")

    straight = copy.deepcopy(base)
    log = self_train(engine, straight, real, config, out=tmp_path / "a", progress=False)
    assert [r["iteration"] for r in log] == list(range(1, 7))
    assert all(len(r["certified"]) == 2 and 0 <= r["certified_ensemble"] <= 1 for r in log)
    assert (tmp_path / "a" / "checkpoint.pt").exists()
    assert len((tmp_path / "a" / "log.jsonl").read_text().splitlines()) == 6

    # Stop after 3 iterations, then resume to 6: the same log and the same weights.
    assert_resumes_exactly(engine, base, real, config, 3, tmp_path / "b", straight, log)
    with pytest.raises(ValueError, match="no checkpoint"):
        self_train(engine, copy.deepcopy(base), real, config, out=tmp_path / "c", resume=True, progress=False)
    # Other settings than the checkpoint's are refused, naming them; more iterations are not.
    other = SelfTrainConfig(**{**config.__dict__, "lr": 3e-4, "method": "naive"})
    with pytest.raises(ValueError, match=r"other settings \(lr 0.001 -> 0.0003, method 'robust' -> 'naive'\)"):
        self_train(engine, copy.deepcopy(base), real, other, out=tmp_path / "b", resume=True, progress=False)
    # A checkpoint from before the pseudo-label term ran without it: it resumes with ν = 0 only.
    ckpt = tmp_path / "b" / "checkpoint.pt"
    state = torch.load(ckpt, weights_only=False)
    del state["config"]["pseudo_label"]
    torch.save(state, ckpt)
    with pytest.raises(ValueError, match=r"other settings \(pseudo_label 0.0 -> 1.0\)"):
        self_train(engine, copy.deepcopy(base), real, config, out=tmp_path / "b", resume=True, progress=False)
    old = SelfTrainConfig(**{**config.__dict__, "pseudo_label": 0.0, "iterations": 7})
    assert len(self_train(engine, copy.deepcopy(base), real, old, out=tmp_path / "b", resume=True, progress=False)) == 7
    # A run without resume removes the earlier checkpoint, and the callback sees every row.
    rows = []
    self_train(engine, copy.deepcopy(base), real, SelfTrainConfig(**{**config.__dict__, "iterations": 2, "checkpoint_every": 0}),
               out=tmp_path / "b", progress=False, callback=rows.append)
    assert [r["iteration"] for r in rows] == [1, 2] and not (tmp_path / "b" / "checkpoint.pt").exists()


def test_evaluation_picks_the_first_certified_estimate(selftrain_data):
    _, engine, sim, _, test = selftrain_data
    torch.manual_seed(0)
    est = default_estimators(sim)
    pretrain(est, sim, epochs=2, progress=False)
    ev = evaluate(engine, est, test, certificate=CERT)
    m = len(test)
    assert ev.adds.shape == ev.adds_raw.shape == ev.oc.shape == (2, m)
    for i in range(m):
        certified = np.flatnonzero(ev.oc[:, i])
        k = certified[0] if len(certified) else 0
        assert ev.adds_ensemble[i] == ev.adds[k, i]
        assert ev.oc_ensemble[i] == ev.oc[:, i].any()
    s = ev.summary()
    assert 0 <= s["auc_ensemble"] <= 100 and 0 <= s["certified_ensemble"] <= 100
    # The scored ensemble: the certificate's agreement of each corrected pose, in [0, 1].
    assert ev.score.shape == (2, m) and np.all((ev.score >= 0) & (ev.score <= 1))
    assert 0 <= s["auc_ensemble_scored"] <= 100


def test_the_scored_ensemble_takes_the_best_certified_estimate():
    from certipose.selftrain.loop import Evaluation

    # Three estimators, five observations (ADD-S in mm, D = 100 mm).
    adds = np.array([[1.0, 2.0, 3.0, 4.0, 5.0], [10.0, 20.0, 30.0, 40.0, 50.0], [7.0, 8.0, 9.0, 6.0, 5.5]])
    oc = np.array([[True, True, False, False, True], [True, False, True, False, True], [False, True, False, False, True]])
    score = np.array([[0.5, 0.9, 0.99, 0.7, 0.8], [0.8, 0.3, 0.6, 0.9, 0.8], [0.99, 0.95, 0.1, 0.2, 0.6]])
    first = oc.argmax(axis=0)
    ev = Evaluation(adds, adds, oc, adds[first, range(5)], oc[first, range(5)], 100.0, score)
    # 0: the certified 1 beats 0 (the uncertified 2 scores higher but does not count); 1: the
    # certified 2 beats 0; 2: only 1 is certified; 3: none is, so estimator 0; 4: 0 and 1 tie
    # at 0.8, preference order takes 0.
    assert ev.scored_pick().tolist() == [1, 2, 1, 0, 0]
    s = ev.summary()
    assert s["acc_ensemble_scored"] == pytest.approx(100 * np.mean(adds[[1, 2, 1, 0, 0], range(5)] < 5.0))
    assert "auc_ensemble_scored" not in Evaluation(adds, adds, oc, adds[0], oc[0], 100.0).summary()


@pytest.fixture(scope="session")
def claims_data(tmp_path_factory):
    """A reduced version of docs/SELF_TRAINING.md's experiment (one object, fewer views)."""
    root = tmp_path_factory.mktemp("claims")
    base = synth_command()
    for name, seed, split, scenes, sensor, detector in [
        ("sim", 1, "train", 50, "ideal", "perfect"),
        ("real", 2, "train", 24, "structured-light", "leaky"),
        ("real", 3, "test", 12, "structured-light", "leaky"),
    ]:
        subprocess.run(base + ["synth", "--out", str(root / name), "--seed", str(seed), "--scenes", str(scenes),
                               "--images", "8", "--split", split, "--sensor", sensor, "--detector", detector,
                               "--upright"], check=True, capture_output=True)
    engine = cp.Engine(root / "sim" / "models", backend="cpu")
    load = lambda d, split, masks, gt: prepare(
        cp.bop.load_observations(root / d, split, masks=masks, max_points=2000, obj_ids=[CLAIMS_OBJ], with_gt=gt), engine,
        CLAIMS_OBJ)
    return engine, load("sim", "train", "mask_visib", True), load("real", "train", "mask_detected", False), \
        load("real", "test", "mask_detected", True)


@pytest.mark.parametrize("loss", [dict(weight=1.0, pseudo_label=0.0), dict(weight=0.0, pseudo_label=1.0)],
                         ids=["authors_loss", "default_loss"])
def test_self_training_raises_the_accuracy_and_the_certified_fraction(claims_data, loss):
    """The claims of the experiment that reproduce (docs/SELF_TRAINING.md), on a reduced run of
    the can (the L bracket, object 4, does not gain under the paper's pair even in the full
    experiment): from the sim-only start, self-training through the engine raises the
    ensemble's AUC and its certified fraction on held-out real views, with the paper's loss and
    the authors' correction term (``weight=1, pseudo_label=0``) and with the default, the
    pseudo-label term in its place (``weight=0, pseudo_label=1``, the best-agreeing certified
    estimate as the label); no augmented copies either way.

    The default loss, 9 runs of this body (seeds 0, 1, 2 × ATEN_CPU_CAPABILITY default / avx2 /
    avx512, 2 threads) on a 2-core AMD EPYC with AVX-512 (2026-12-24; `python
    benches/claims_margins.py --objects 1 --loss default`; avx2 and avx512 gave the same numbers):
    AUC +7.0 to +21.4 points, certified on test +5.2 to +10.4; after self-training the AUC
    differs by at most 0.2 points between levels at one seed (with the first certified estimate
    as the label, `--loss first`: +8.3 to +21.8 and +7.3 to +10.4). On a 2-core AMD EPYC of
    family 25 (Zen 3, AVX2, no AVX-512; 2026-12-24, 6 runs: seeds 0, 1, 2 × default / avx2;
    `python benches/claims_margins.py --objects 1 --capabilities default,avx2 --loss default`):
    AUC +7.5 to +20.5, certified on test +2.1 (seed 0, default level: 52.1 -> 54.2; avx2 51.0 ->
    56.2) to +9.3. So the default loss's certified gain at this test's seed differs by 3.1
    points between levels, more than its smallest value: only "it does not fall" is asserted for
    it; its AUC gain (at least +7.0 on every run, at most 2.4 points between levels at one seed)
    keeps the +4. The authors' loss:

    Margins from 9 runs of this body on the can (seeds 0, 1, 2 × ATEN_CPU_CAPABILITY default /
    avx2 / avx512, 2 threads, on the development machine; avx2 and avx512 gave the same numbers;
    `python benches/claims_margins.py --objects 1` reruns them): AUC +8.8
    to +20.8 points, certified on test +5.2 to +9.4 points. The asserted +4 and +2 hold on
    every one of them with a margin above the
    spread across instruction sets (AUC ≤ 1.7 points between levels at one seed). The certified
    fraction of the *training batches* rose by only 0.003 on seed 1, so it is printed, not asserted.
    On a 2-core Intel Xeon with AVX-512 (2026-12-22), this test at each level: default 58.3 -> 67.8
    AUC and 51.0 -> 60.4 certified on test; avx2 and avx512 both 61.1 -> 68.2 and 53.1 -> 58.3.
    On a 2-core AMD EPYC with AVX2 and no AVX-512 (2026-12-22): default 56.5 -> 67.9 and
    52.1 -> 57.3; avx2 54.6 -> 67.7 and 51.0 -> 58.3. On a 2-core AMD EPYC with AVX-512
    (2026-12-23): default 57.3 -> 66.7 and 51.0 -> 57.3; avx2 and avx512 both 51.5 -> 67.8 and
    51.0 -> 57.3. On the Zen 3 EPYC (2026-12-24): default 56.5 -> 67.9 and 52.1 -> 57.3; avx2
    54.6 -> 67.7 and 51.0 -> 58.3, the numbers of the AVX2 EPYC of 2026-12-22 to the digit.
    """
    engine, sim, real, test = claims_data
    reproducible(0)
    est = default_estimators(sim)
    pretrain(est, sim, epochs=20, progress=False)
    before = evaluate(engine, est, test, certificate=CERT).summary()
    log = self_train(engine, est, real, SelfTrainConfig(iterations=150, lr=3e-4, certificate=CERT, checkpoint_every=0, method="robust",
                                                        augment=None, **loss), progress=False)
    after = evaluate(engine, est, test, certificate=CERT).summary()
    first = np.mean([r["certified_ensemble"] for r in log[:30]])
    last = np.mean([r["certified_ensemble"] for r in log[-30:]])
    print(f"certified (training batches) {first:.2f} -> {last:.2f}; ensemble AUC {before['auc_ensemble']:.1f} -> "
          f"{after['auc_ensemble']:.1f}; certified on test {before['certified_ensemble']:.1f} -> {after['certified_ensemble']:.1f}")
    assert after["auc_ensemble"] >= before["auc_ensemble"] + 4.0
    # The authors' loss: +2 (smallest gain seen +5.2); the default loss: no fall (see above).
    certified_gain = 2.0 if loss["pseudo_label"] == 0.0 else 0.0
    assert after["certified_ensemble"] >= before["certified_ensemble"] + certified_gain


def test_the_estimator_contract_is_checked_up_front_everywhere(selftrain_data):
    """pretrain, self_train and evaluate reject an estimator without `kind` with one ValueError
    naming it, before any work (today's self_train ignored it, the others hit AttributeError)."""
    _, engine, sim, real, test = selftrain_data

    class NoKind(torch.nn.Module):
        def forward(self, data, index):
            return torch.zeros(len(index), 3, 3)

    bad = [NoKind()]
    for call in (lambda: pretrain(bad, sim, epochs=1, progress=False),
                 lambda: self_train(engine, bad, real, SelfTrainConfig(iterations=1), progress=False),
                 lambda: evaluate(engine, bad, test)):
        with pytest.raises(ValueError, match=r"estimators\[0\] \(NoKind\): needs an attribute kind"):
            call()
    with pytest.raises(ValueError, match="non-empty list"):
        evaluate(engine, [], test)


def test_command_line_self_trains_on_detections_without_scene_gt(selftrain_data, tmp_path):
    """`--real-detections FILE`: the unlabeled set is read through a detector's COCO-RLE file,
    so it needs no scene_gt.json (d31c753: `real_nogt/train/000001/scene_gt.json: No such file`)."""
    import shutil

    root = selftrain_data[0]
    real = tmp_path / "real_nogt"
    shutil.copytree(root / "real", real)
    for gt in real.glob("train/*/scene_gt.json"):
        gt.unlink()
    out = subprocess.run(
        [sys.executable, "-m", "certipose.selftrain", "--models", str(root / "sim" / "models"), "--sim", str(root / "sim"),
         "--real", str(real), "--real-detections", str(real / "detections_train.json"), "--split", "train",
         "--objects", str(OBJ), "--pretrain-epochs", "1", "--iterations", "2", "--batch-size", "4", "--backend", "cpu",
         "--out", str(tmp_path / "run"), "--quiet"],
        capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "run" / f"obj_{OBJ:06d}" / "final.pt").exists()
    assert "backend: cpu" in out.stderr


def test_command_line_eval_json_names_the_estimators_and_a_new_run_clears_old_outputs(selftrain_data, tmp_path):
    import json

    root = selftrain_data[0]
    run_dir = tmp_path / "run"
    stale = run_dir / f"obj_{OBJ:06d}" / "checkpoint.pt"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"an earlier run")
    out = subprocess.run(
        [sys.executable, "-m", "certipose.selftrain", "--models", str(root / "sim" / "models"), "--sim", str(root / "sim"),
         "--real", str(root / "real"), "--eval", str(root / "real"), "--split", "train", "--objects", str(OBJ),
         "--pretrain-epochs", "1", "--iterations", "2", "--batch-size", "4", "--checkpoint-every", "0",
         "--method", "robust", "--certificate", "paper", "--backend", "cpu", "--out", str(run_dir), "--quiet"],
        capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    report = json.loads((run_dir / f"obj_{OBJ:06d}" / "eval.json").read_text())
    assert report["estimators"] == ["PoseCNN", "KeypointNet"]  # default_estimators, in preference order
    assert {"auc_0", "auc_1", "auc_ensemble"} <= set(report["self_trained"])
    assert not stale.exists(), "an earlier run's checkpoint was left for a later --resume"


def test_the_depth_noise_is_estimated_once_per_run_not_per_batch(selftrain_data):
    """self_train and evaluate fix the depth certificate's `auto` noise once from their data
    (structured light: σ_z = 6e-6·z²), so every training step certifies with the same tolerance."""
    from certipose.selftrain.loop import with_estimated_noise

    _, _, _, real, _ = selftrain_data
    cert = with_estimated_noise({"kind": "depth"}, real.obs)
    sigma = cert["depth_noise_c"] + cert["depth_noise_b"] * 800.0 + cert["depth_noise_a"] * 800.0**2
    assert abs(sigma / (6e-6 * 800.0**2) - 1) < 0.25, cert
    assert with_estimated_noise({"kind": "depth"}, real.obs) == cert
    for unchanged in (None, CERT, {"kind": "depth", "depth_noise_a": 0.0}):
        assert with_estimated_noise(unchanged, real.obs) == unchanged


def test_self_training_on_a_users_own_batches_mixing_objects(engine, obs, gt):
    """`self_train_batches` takes any iterable of batch dicts (here an endless generator of
    batches mixing objects with different keypoint counts) and estimators of the batch form
    `estimator(batch)`; it stops after `config.iterations`, steps the estimators and logs."""
    from certipose.selftrain import self_train_batches

    R, t = gt
    rng = np.random.default_rng(0)
    kps = [engine.keypoints(int(o)).astype(np.float64) @ R[i].T + t[i] + rng.normal(0, 3, (len(engine.keypoints(int(o))), 3))
           for i, o in enumerate(obs.obj_ids)]

    class Shift(torch.nn.Module):
        kind = "keypoints"

        def __init__(self):
            super().__init__()
            self.shift = torch.nn.Parameter(torch.zeros(3, dtype=torch.float64))

        def forward(self, batch):
            return [torch.as_tensor(k) + self.shift for k in batch["keypoints"]]

    def batches():
        while True:
            idx = rng.choice(len(obs.points), 4, replace=False)
            yield {"points": [obs.points[i] for i in idx], "masks": [obs.masks[i] for i in idx], "K": obs.K[idx],
                   "obj_ids": obs.obj_ids[idx], "keypoints": [kps[i] for i in idx]}

    assert len({len(k) for k in kps}) > 1, "the batches must mix keypoint counts"
    est = Shift()
    rows = []
    config = SelfTrainConfig(iterations=3, lr=0.5, method="robust", certificate={"eps_3d": 0.2, "p_3d": 0.5, "tau_2d": 0.3})
    log = self_train_batches(engine, [est], batches(), config, callback=rows.append, progress=False)
    assert [r["iteration"] for r in log] == [1, 2, 3] and rows == log
    assert est.shift.detach().abs().sum() > 0, "the estimator was not stepped"
    with pytest.raises(ValueError, match=r"batches\[0\]: missing masks"):
        self_train_batches(engine, [est], [{"points": [], "K": obs.K[:1], "obj_ids": obs.obj_ids[:1]}], config, progress=False)


class _Seen(Exception):
    """Raised by a probe estimator with the devices its parameters and inputs are on."""


def test_the_estimators_device_is_where_their_inputs_go(selftrain_data):
    """`device=` moves the estimators there and hands them their inputs there, in supervise,
    pretrain, self_train, self_train_batches and evaluate; without it the inputs follow the
    estimators' parameters. CI has no CUDA, so torch's `meta` device (shapes without values)
    stands in: a probe estimator records where its inputs are before anything crosses to the
    engine. A device torch cannot use is refused, naming it, before any step."""
    from certipose.selftrain import place, self_train_batches, supervise

    _, engine, sim, real, test = selftrain_data

    class Probe(torch.nn.Module):
        kind = "keypoints"

        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))

        def forward(self, data, index=None):
            inputs = [data["cloud"]] if isinstance(data, dict) else [data.clouds, data.centroids, data.crops, index]
            raise _Seen({str(self.w.device)} | {str(x.device) for x in inputs})

    config = SelfTrainConfig(iterations=1, batch_size=4, certificate=CERT, method="robust", checkpoint_every=0)
    runs = {
        "supervise": lambda p, d: supervise([p], sim, steps=1, progress=False, device=d),
        "pretrain": lambda p, d: pretrain([p], sim, epochs=1, progress=False, device=d),
        "self_train": lambda p, d: self_train(engine, [p], real, config, progress=False, device=d),
        "self_train_batches": lambda p, d: self_train_batches(
            engine, [p], [{"points": [], "masks": [], "K": np.eye(3), "obj_ids": [], "cloud": torch.zeros(2, 3)}], config,
            progress=False, device=d),
        "evaluate": lambda p, d: evaluate(engine, [p], test, device=d),
    }
    for name, run in runs.items():
        with pytest.raises(_Seen) as seen:
            run(Probe(), "meta")
        assert seen.value.args[0] == {"meta"}, name
        with pytest.raises(_Seen) as seen:  # no device: where the parameters are
            run(Probe().to("meta"), None)
        assert seen.value.args[0] == {"meta"}, name
        with pytest.raises(ValueError, match=rf"{name}: device 'nonsense' is not usable here"):
            run(Probe(), "nonsense")
    assert place([Probe()]) == torch.device("cpu")
    with pytest.raises(ValueError, match=r"several devices \(cpu, meta\)"):
        place([Probe(), Probe().to("meta")])
    bad = subprocess.run([sys.executable, "-m", "certipose.selftrain", "--models", "m", "--sim", "s", "--real", "r",
                          "--out", "o", "--device", "nonsense", "--quiet"], capture_output=True, text=True)
    assert bad.returncode == 1 and bad.stderr.startswith("error: --device: device 'nonsense' is not usable here"), bad.stderr


def test_augmented_inputs_change_only_what_the_estimators_see(selftrain_data, tmp_path):
    from certipose.selftrain.augment import Augment, augment_batch

    _, engine, sim, real, _ = selftrain_data
    real.obs.gt_R = real.obs.gt_t = Poison()  # augmenting never reads a pose
    index = np.arange(min(12, len(real)))
    clouds, crops, points = real.clouds.clone(), real.crops.clone(), [p.copy() for p in real.obs.points]
    # p = 0: the rows as they are.
    same = augment_batch(real, index, (0, 0, 1), Augment(p=0.0))
    assert torch.equal(same.clouds, real.clouds[index]) and torch.equal(same.crops, real.crops[index])
    # Cut only: every row with enough points (a cut keeps >= 30) loses half of them on one side,
    # so its robust centroid moves.
    cut = augment_batch(real, index, (0, 0, 1), Augment(p=1.0, p_bleed=0.0, keep_min=0.5, keep_max=0.5))
    big = np.array([len(real.obs.points[i]) >= 62 for i in index])
    moved = (cut.centroids - real.centroids[index]).norm(dim=1).numpy() > 0
    assert big.sum() >= 4 and (moved == big).all(), (moved, [len(real.obs.points[i]) for i in index])
    # Bleed only: another observation's points beside it move the centroid by up to ~0.8·D.
    bled = augment_batch(real, index, (0, 0, 1), Augment(p=1.0, p_cut=0.0, bleed_min=0.4, bleed_max=0.4))
    shift = (bled.centroids - real.centroids[index]).norm(dim=1) / real.diameter
    assert shift.max() > 0.05 and shift.max() < 1.0
    # Deterministic per observation, whatever else is in the batch; the set itself untouched.
    again = augment_batch(real, index[3:7], (0, 0, 1), Augment(p=1.0))
    full = augment_batch(real, index, (0, 0, 1), Augment(p=1.0))
    assert torch.equal(again.clouds, full.clouds[3:7]) and torch.equal(again.crops, full.crops[3:7])
    assert torch.equal(real.clouds, clouds) and torch.equal(real.crops, crops)
    assert all(np.array_equal(a, b) for a, b in zip(points, real.obs.points))
    assert augment_batch(real, index, (0, 1, 1), Augment(p=1.0)).clouds.ne(full.clouds).any()
    with pytest.raises(ValueError, match="augment.p: 1.5"):
        Augment(p=1.5)
    with pytest.raises(ValueError, match="p_cut and p_bleed are both 0"):
        Augment(p_cut=0.0, p_bleed=0.0)
    for bad, message in [({"p": "x"}, "augment.p: 'x' is not a number"), ({"min_points": 2}, "augment.min_points: 2"),
                         ({"offset_min": -1.0}, "augment.offset_min: -1.0"), ({"keep_min": 0.9, "keep_max": 0.5}, "_min must be <="),
                         ({"weight": float("nan")}, "augment.weight: nan"), ({"pp": 1}, "unknown field 'pp'")]:
        with pytest.raises(ValueError, match=message):
            Augment.from_dict(bad)

    # In the loop: another run than without it, resumed exactly, and the setting is checked.
    torch.manual_seed(0)
    base = default_estimators(sim)
    pretrain(base, sim, epochs=2, progress=False)
    # With the authors' correction term (λ = 1, ν = 0): its loss is non-zero where nothing certifies, so the
    # two runs' logs can differ (the default loss here would log 0.0 with and without the term).
    config = SelfTrainConfig(iterations=4, batch_size=8, lr=1e-3, checkpoint_every=2, certificate=CERT, method="robust", augment={"p": 1.0},
                             weight=1.0, pseudo_label=0.0)
    log = self_train(engine, copy.deepcopy(base), real, config, out=tmp_path / "a", progress=False)
    plain = self_train(engine, copy.deepcopy(base), real, SelfTrainConfig(**{**config.__dict__, "augment": None}), progress=False)
    assert [r["loss"] for r in log] != [r["loss"] for r in plain]
    self_train(engine, copy.deepcopy(base), real, SelfTrainConfig(**{**config.__dict__, "iterations": 2}), out=tmp_path / "b", progress=False)
    resumed = self_train(engine, copy.deepcopy(base), real, config, out=tmp_path / "b", resume=True, progress=False)
    assert [r["loss"] for r in resumed] == [r["loss"] for r in log]
    with pytest.raises(ValueError, match="augment"):
        self_train(engine, copy.deepcopy(base), real, SelfTrainConfig(**{**config.__dict__, "augment": None}), out=tmp_path / "b",
                   resume=True, progress=False)
    # Supervision with the same term: other weights than without it, the same ones run twice.
    from certipose.selftrain import supervise

    _, _, _, _, test = selftrain_data
    runs = []
    for augment in [None, {"p": 1.0}, {"p": 1.0}]:
        est = copy.deepcopy(base)
        supervise(est, test, steps=2, batch_size=8, progress=False, augment=augment)
        runs.append(torch.cat([p.detach().flatten() for e in est for p in e.parameters()]))
    assert not torch.equal(runs[0], runs[1]) and torch.equal(runs[1], runs[2])


def test_supervision_evaluated_along_the_way_trains_the_same_weights(selftrain_data):
    """`supervise`'s curve (the experiment plots it beside self-training's): an evaluation every
    two steps reports at steps 2 and 4 and leaves the weights those of the run without it,
    although `evaluate` puts the estimators in eval mode."""
    from certipose.selftrain import supervise

    _, engine, sim, _, test = selftrain_data
    torch.manual_seed(0)
    base = default_estimators(sim)
    weights, rows = [], []
    for evaluator in [None, lambda: evaluate(engine, est, test, config=SelfTrainConfig(method="robust", certificate=CERT)).summary()]:
        est = copy.deepcopy(base)
        supervise(est, test, steps=4, batch_size=8, progress=False, evaluator=evaluator, eval_every=2, callback=rows.append)
        weights.append(torch.cat([p.detach().flatten() for e in est for p in e.parameters()]))
        assert all(e.training for e in est)
    assert torch.equal(weights[0], weights[1])
    assert [r["iteration"] for r in rows] == [2, 4] and all("auc_ensemble" in r["eval"] for r in rows)


def test_the_augmented_term_pulls_each_estimator_toward_the_ensembles_certified_estimate(selftrain_data):
    from certipose.selftrain.loop import _distill

    _, _, _, real, _ = selftrain_data
    n = len(real.model_keypoints)

    class Fixed(torch.nn.Module):
        """Keypoints that ignore the input: `value` everywhere."""

        kind = "keypoints"

        def __init__(self, value):
            super().__init__()
            self.value = torch.nn.Parameter(torch.tensor(float(value)))

        def forward(self, data, index):
            return self.value * torch.ones(len(index), n, 3)

    index = np.arange(4)
    d = real.diameter
    kp = lambda v: np.full((4, n, 3), v, np.float32)
    # Observation 0: estimator 0 certified (its keypoints 0 are the label); 1: only estimator 1
    # (label 1·D); 2: both (with the first pick the first in preference order wins: 0); 3:
    # neither (adds nothing).
    # With the scored pick (the default) observation 2's label is estimator 1's, whose
    # certificate agrees better there (frac3d · ratio2d 0.9 against 0.5).
    ones = np.ones(4, np.float32)
    steps = [{"oc": np.array([True, False, True, False]), "keypoints": kp(0.0), "frac3d": ones,
              "ratio2d": np.array([1.0, 1.0, 0.5, 1.0], np.float32)},
             {"oc": np.array([False, True, True, False]), "keypoints": kp(d), "frac3d": ones,
              "ratio2d": np.array([1.0, 1.0, 0.9, 1.0], np.float32)}]
    for pick, cases in [("first", [(0.0, 1.0), (d, 2.0)]), ("scored", [(0.0, 2.0), (d, 1.0)])]:
        config = SelfTrainConfig(augment={"weight": 2.0}, pseudo_label_pick=pick)
        for value, expected in cases:
            got = _distill([Fixed(value)], real, index, steps, torch.device("cpu"), config, 0)
            # Rows with the other label are off by D in each of x, y, z: ‖·‖²/D² = 3.
            assert got.item() == pytest.approx(2.0 * 3.0 * expected), (pick, value, got)
    none = [{"oc": np.zeros(4, bool), "keypoints": kp(0.0), "frac3d": ones, "ratio2d": ones}]
    assert _distill([Fixed(5.0)], real, index, none, torch.device("cpu"), config, 0).item() == 0.0


def test_a_teacher_refreshed_every_r_iterations_labels_the_certified_observations(selftrain_data, tmp_path):
    """`refresh_every = R`: at iterations 1, R + 1, … the estimators as they are label every
    observation with a certified estimate (the best-agreeing certified corrected estimate, the
    default pick, computed here by hand with the engine), the batches come from those observations only, the loss is
    ν Σ_k mean ‖ỹ_k − ŷ*‖²/D², labels are never read, and a run resumed mid-round trains on the
    labels it had (the checkpoint holds them), giving the uninterrupted run's log and weights."""
    from certipose.selftrain.estimators import keypoints_of
    from certipose.selftrain.loop import self_train_batches, with_estimated_noise

    _, engine, sim, real, _ = selftrain_data
    torch.manual_seed(0)
    base = default_estimators(sim)
    pretrain(base, sim, epochs=2, progress=False)
    real.obs.gt_R = real.obs.gt_t = Poison()
    config = SelfTrainConfig(iterations=6, batch_size=8, lr=1e-3, refresh_every=4, checkpoint_every=2, pseudo_label=0.5)

    # The teacher's labels by hand: every estimator on every observation, corrected, certified.
    obs, m = real.obs, len(real)
    b = torch.from_numpy(real.model_keypoints)
    cert = with_estimated_noise({"kind": "depth"}, obs)
    outs, ocs, agree = [], [], []
    for e in copy.deepcopy(base):
        e.eval()
        with torch.no_grad():
            kp = keypoints_of(e, e(real, torch.arange(m)), b).numpy()
        c = engine.correct(obs.points, kp, obs.obj_ids, method="multistart", masks=obs.masks, K=obs.K, depth=obs.depth,
                           certificate=cert)
        certified = engine.certify(c["R"], c["t"], obs.points, obs.masks, obs.K, obs.obj_ids, params=cert, depth=obs.depth)
        ocs.append(np.asarray(certified["oc"], bool))
        agree.append(certified["frac3d"].astype(np.float64) * certified["ratio2d"].astype(np.float64))
        outs.append(np.asarray(c["keypoints"], np.float32))
    oc = np.stack(ocs)
    pool = np.flatnonzero(oc.any(axis=0))
    assert 8 < len(pool) < m, "the test needs some observations certified and some not"
    # The default pick: the certified estimate whose certificate agrees best (ties: the first).
    labels = np.stack(outs)[np.where(oc, np.stack(agree), -np.inf).argmax(axis=0), np.arange(m)]
    # The first iteration's batch and loss, by hand, with the estimators before any step.
    index = pool[np.random.default_rng([config.seed, 0]).choice(len(pool), 8, replace=False)]
    first = copy.deepcopy(base)
    expected = 0.0
    for e in first:
        e.train()
        with torch.no_grad():
            kp = keypoints_of(e, e(real, torch.from_numpy(index)), b)
        expected += float(((kp - torch.from_numpy(labels[index])) ** 2).sum(-1).mean()) / real.diameter**2
    expected *= 0.5

    straight = copy.deepcopy(base)
    log = self_train(engine, straight, real, config, out=tmp_path / "a", progress=False)
    assert [r["refreshed"] for r in log] == [True, False, False, False, True, False]
    assert log[0]["loss"] == pytest.approx(expected, rel=1e-5)
    assert log[0]["pseudo_labels"] == len(pool) and log[0]["certified"] == pytest.approx(oc.mean(axis=1).tolist())
    assert all(r["pseudo_labels"] == log[0]["pseudo_labels"] for r in log[:4])
    # The last row also has the trained estimators' own fractions, in the log file too.
    assert [("certified_after" in r) for r in log] == [False] * 5 + [True]
    assert 0 <= log[-1]["certified_ensemble_after"] <= 1 and len(log[-1]["certified_after"]) == 2
    assert json.loads((tmp_path / "a" / "log.jsonl").read_text().splitlines()[-1]) == log[-1]

    # Interrupted at 2 (mid-round), resumed to 6: the labels of iteration 1, not of the weights at 2.
    assert_resumes_exactly(engine, base, real, config, 2, tmp_path / "b", straight, log)
    # A checkpoint of the online loop does not resume as a teacher run.
    online = SelfTrainConfig(**{**config.__dict__, "refresh_every": 0, "iterations": 2})
    self_train(engine, copy.deepcopy(base), real, online, out=tmp_path / "c", progress=False)
    with pytest.raises(ValueError, match=r"other settings \(refresh_every 0 -> 4\)"):
        self_train(engine, copy.deepcopy(base), real, config, out=tmp_path / "c", resume=True, progress=False)

    # Settings the teacher excludes are refused before any work, naming the setting.
    for bad, message in [({"refresh_every": -1}, "refresh_every: -1 is out of range"),
                         ({"refresh_every": 2.5}, "refresh_every: 2.5 is out of range"),
                         ({"pseudo_label": 0.0}, "pseudo_label must be > 0"),
                         ({"weight": 1.0}, "weight must be 0 and augment None"),
                         ({"augment": {}}, "weight must be 0 and augment None"),
                         ({"pseudo_label_pick": "best"}, "pseudo_label_pick: unknown pick 'best'")]:
        with pytest.raises(ValueError, match=message):
            self_train(engine, copy.deepcopy(base), real, SelfTrainConfig(**{**config.__dict__, **bad}), progress=False)
    with pytest.raises(ValueError, match="self_train_batches: refresh_every > 0 needs the whole unlabeled set"):
        self_train_batches(engine, copy.deepcopy(base), iter([]), config, progress=False)


def test_sim_replay_adds_the_supervised_loss_of_a_seeded_labelled_batch(selftrain_data):
    """With ``sim_replay`` μ > 0, an iteration's loss is the plain loop's plus μ times every
    estimator's supervised loss on the labelled batch seeded by (seed, iteration, 2); it needs
    the labelled set, with poses, and runs only in the online loop."""
    from certipose.selftrain.data import gt_keypoints
    from certipose.selftrain.loop import _supervised_loss

    _, engine, sim, real, _ = selftrain_data
    torch.manual_seed(0)
    base = default_estimators(sim)
    pretrain(base, sim, epochs=1, progress=False)
    plain = SelfTrainConfig(iterations=1, batch_size=6, lr=1e-3, checkpoint_every=0, certificate=CERT, method="robust", seed=5)
    replay = SelfTrainConfig(**{**plain.__dict__, "sim_replay": 0.5})
    loss_plain = self_train(engine, copy.deepcopy(base), real, plain, progress=False)[0]["loss"]
    loss_replay = self_train(engine, copy.deepcopy(base), real, replay, progress=False, labelled=sim)[0]["loss"]
    index = np.random.default_rng([5, 0, 2]).choice(len(sim), 6, replace=False)
    gt = gt_keypoints(sim)
    with torch.no_grad():
        ests = copy.deepcopy(base)
        for e in ests:
            e.train()
        term = sum(float(_supervised_loss(e, sim, torch.from_numpy(index), gt)) for e in ests)
    assert term > 0
    assert loss_replay - loss_plain == pytest.approx(0.5 * term, rel=1e-4)
    with pytest.raises(ValueError, match="needs the labelled set"):
        self_train(engine, copy.deepcopy(base), real, replay, progress=False)
    with pytest.raises(ValueError, match="online loop in one process"):
        self_train(engine, copy.deepcopy(base), real, SelfTrainConfig(**{**replay.__dict__, "refresh_every": 2}), progress=False, labelled=sim)
