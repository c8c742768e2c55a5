"""Self-training under torch.distributed (issue 19 item 4): `torchrun --nproc_per_node=2 -m
certipose.selftrain` with the gloo backend on the CPU gives the loss curve, the certified
fractions and the weights of one process with the same global batch (within float rounding),
its gradients are those of the global-batch mean (not N times it: Adam would hide that from the
loss curve), every rank holds the same weights, and a checkpoint resumes on another number of
processes.

Each run launches `python -m torch.distributed.run`, which imports `certipose` as installed
(`pip install ./python`). The file is also the worker of the gradient test (run as a script
under torchrun, see `_worker`).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

OBJ = 4
CERT = ["--method", "robust", "--certificate", "paper", "--p-3d", "0.5", "--tau-2d", "0.5"]  # fast, certifies some
# Loss curves of 1 and 2 processes agree within float rounding: float32 sums in another order,
# amplified by Adam from the second step on. Measured, relative, over 10 iterations: 2.7e-5 at
# most on a 2-core AMD EPYC (AVX2); on a 2-core Intel Xeon with AVX-512, 1.0e-8 at the first
# iteration (the same weights on both sides) and 3.8e-4 at most after it. A wrong share of the
# global batch or a missing all-reduce moves the loss by percents from the first steps on.
RTOL_FIRST = 1e-5
RTOL = 1e-3

if not (torch.distributed.is_available() and torch.distributed.is_gloo_available()):
    pytest.skip("torch.distributed with gloo is not available", allow_module_level=True)


def _env():
    """This environment without a surrounding torchrun job's variables, one thread per process."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "LOCAL_WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT", "GROUP_RANK")}
    env["OMP_NUM_THREADS"] = "1"
    return env


def _launch(nproc, args, timeout=300):
    """`args` (after `-m certipose.selftrain` or a script) under torchrun with `nproc` processes,
    or in a plain process when `nproc` is 0."""
    head = [sys.executable] if nproc == 0 else [sys.executable, "-m", "torch.distributed.run", "--standalone",
                                               f"--nproc_per_node={nproc}"]
    out = subprocess.run(head + args, capture_output=True, text=True, env=_env(), timeout=timeout)
    assert out.returncode == 0, f"{head + args}\nstdout:\n{out.stdout}\nstderr:\n{out.stderr}"
    return out


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from conftest import synth_command

    root = tmp_path_factory.mktemp("selftrain_dist")
    base = synth_command()
    for name, seed, sensor, detector in [("sim", 1, "ideal", "perfect"), ("real", 2, "structured-light", "leaky")]:
        subprocess.run(base + ["synth", "--out", str(root / name), "--seed", str(seed), "--scenes", "6", "--images", "4",
                               "--split", "train", "--sensor", sensor, "--detector", detector, "--upright"],
                       check=True, capture_output=True)
    return root


def _cli(root, out, *extra):
    return ["-m", "certipose.selftrain", "--models", str(root / "sim" / "models"), "--sim", str(root / "sim"),
            "--real", str(root / "real"), "--split", "train", "--objects", str(OBJ), "--pretrain-epochs", "1",
            "--batch-size", "7", "--backend", "cpu", "--threads", "1", "--quiet", "--out", str(out), *CERT, *extra]


def _log(out):
    return [json.loads(line) for line in (out / f"obj_{OBJ:06d}" / "log.jsonl").read_text().splitlines()]


def _weights(out, name):
    return torch.load(out / f"obj_{OBJ:06d}" / name, weights_only=False, map_location="cpu")


def _same_curve(a, b):
    assert [r["iteration"] for r in a] == [r["iteration"] for r in b]
    for x, y in zip(a, b):
        rtol = RTOL_FIRST if x["iteration"] == 1 else RTOL
        assert y["loss"] == pytest.approx(x["loss"], rel=rtol), (x, y)
        # Counts over the same global batch: exactly equal (a certificate flipped by rounding would show here).
        assert y["certified"] == x["certified"] and y["certified_ensemble"] == x["certified_ensemble"], (x, y)


def _close_weights(a, b, rtol=1e-3):
    """Weights that agree on average: Adam turns rounding noise in a gradient component near
    zero into a step of about ±lr, so a few entries may differ by that much."""
    for sa, sb in zip(a, b):
        for name, p in sa.items():
            assert float((p - sb[name]).abs().mean()) <= rtol * float(p.abs().mean()) + 1e-12, name


def _close_grads(g, h, step):
    """Gradients of the same step within float rounding, relative to each tensor's largest entry:
    2e-4 at the first step (the same weights on both sides; measured 4.5e-6 with the authors' loss,
    1.04e-4 with the default pseudo-label term, on the robust pooling's score weights, whose
    gradient is small against the rounding of the sums that reach it), 1e-3 after it (the weights
    differ by the rounding of the earlier steps, amplified by Adam)."""
    assert set(g) == set(h)
    tol = 2e-4 if step == 0 else 1e-3
    for name in g:
        scale = float(g[name].abs().max())
        assert float((g[name] - h[name]).abs().max()) <= tol * scale + 1e-12, (step, name, scale)


def test_two_processes_give_the_loss_curve_of_one_and_a_checkpoint_resumes_on_any_n(data, tmp_path):
    """One process for 10 iterations; against it, 2 processes for 6 iterations (checkpoint at 6,
    evaluation every 3 on rank 0), resumed by 1 process to 10."""
    one, two = tmp_path / "one", tmp_path / "two"
    evals = ["--eval", str(data / "real"), "--eval-split", "train", "--eval-every", "3"]
    _launch(0, _cli(data, one, "--iterations", "10", "--checkpoint-every", "0", *evals))
    out = _launch(2, _cli(data, two, "--iterations", "6", "--checkpoint-every", "6", *evals))
    assert "[rank 0/2] backend: cpu" in out.stderr and "[rank 1/2] backend: cpu" in out.stderr
    a, b = _log(one), _log(two)
    _same_curve(a[:6], b)
    assert len((two / f"obj_{OBJ:06d}" / "log.jsonl").read_text().splitlines()) == 6  # written by rank 0 alone
    # Evaluation runs on rank 0 alone, every --eval-every iterations and in eval.json.
    assert [("eval" in r) for r in b] == [False, False, True, False, False, True]
    for x, y in zip(a, b):
        for key in x.get("eval", {}):
            assert y["eval"][key] == pytest.approx(x["eval"][key], rel=1e-3, abs=1e-3, nan_ok=True), key
    ra = json.loads((one / f"obj_{OBJ:06d}" / "eval.json").read_text())
    rb = json.loads((two / f"obj_{OBJ:06d}" / "eval.json").read_text())
    assert rb["sim_only"] == ra["sim_only"]  # before self-training: the same pre-trained weights
    # Pre-training on rank 0 is the single process's, bit for bit.
    for sa, sb in zip(_weights(one, "pretrained.pt"), _weights(two, "pretrained.pt")):
        assert all(torch.equal(p, sb[n]) for n, p in sa.items())

    # Resume across N: the checkpoint of 2 processes resumed by 1 (to 10): the uninterrupted
    # single process's curve and weights (1 -> 2: the gradient test's worker).
    _launch(0, _cli(data, two, "--iterations", "10", "--checkpoint-every", "5", "--resume", *evals))
    c = _log(two)
    _same_curve(a, c)
    _close_weights(_weights(one, "final.pt"), _weights(two, "final.pt"))
    ckpt = torch.load(two / f"obj_{OBJ:06d}" / "checkpoint.pt", weights_only=False, map_location="cpu")
    assert ckpt["iteration"] == 10 and len(ckpt["log"]) == 10


def test_gradients_are_those_of_the_global_batch_mean_and_every_rank_agrees(data, tmp_path):
    """Through `self_train(..., distributed=init())` under 2 processes (batch 5: shares of 3 and
    2; batch 1: rank 1 gets none), against one process (rank 0 running the single-process loop
    first): the gradients after each step are one process's within float rounding, both ranks
    hold identical gradients and weights although rank 1 starts from other weights (self_train
    broadcasts rank 0's), and a checkpoint of one process resumes on two."""
    _launch(2, [str(Path(__file__).resolve()), "--worker", str(data), str(tmp_path)])
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=False)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=False)
    ref = r0["single"]
    assert r0["world_size"] == r1["world_size"] == 2
    for bs in (5, 1):
        assert len(ref[bs]["log"]) == len(r0[bs]["log"]) == 2
        for x, y in zip(ref[bs]["log"], r0[bs]["log"]):
            assert y["loss"] == pytest.approx(x["loss"], rel=RTOL) and y["certified"] == x["certified"], (bs, x, y)
        assert r0[bs]["log"] == r1[bs]["log"]
        assert len(ref[bs]["grads"]) == len(r0[bs]["grads"]) == 2
        for step, (g, g0, g1) in enumerate(zip(ref[bs]["grads"], r0[bs]["grads"], r1[bs]["grads"])):
            assert set(g0) == set(g1) and all(torch.equal(g0[n], g1[n]) for n in g0), (bs, step)
            _close_grads(g, g0, step)
        for s0, s1 in zip(r0[bs]["weights"], r1[bs]["weights"]):
            assert all(torch.equal(p, s1[n]) for n, p in s0.items()), bs
    # Resumed on 2 from 1 process's checkpoint at iteration 2: the uninterrupted single run's 4 rows.
    assert [r["iteration"] for r in r0["resumed"]["log"]] == [1, 2, 3, 4]
    for x, y in zip(ref["uninterrupted"]["log"], r0["resumed"]["log"]):
        assert y["loss"] == pytest.approx(x["loss"], rel=RTOL) and y["certified"] == x["certified"], (x, y)
    for step, (g, g0) in enumerate(zip(ref["uninterrupted"]["grads"][2:], r0["resumed"]["grads"]), start=2):
        _close_grads(g, g0, step)
    _close_weights(ref["uninterrupted"]["weights"], r0["resumed"]["weights"])
    for s0, s1 in zip(r0["resumed"]["weights"], r1["resumed"]["weights"]):
        assert all(torch.equal(p, s1[n]) for n, p in s0.items())


def _worker(root: Path, out: Path) -> None:
    """Under torchrun with 2 processes: see the test above."""
    import certipose as cp
    from certipose.selftrain import SelfTrainConfig, default_estimators, prepare, reproducible, self_train
    from certipose.selftrain.distributed import init

    dist = init()
    reproducible(0, 1)
    engine = cp.Engine(root / "sim" / "models", backend="cpu")
    real = prepare(cp.bop.load_observations(root / "real", "train", masks="mask_detected", max_points=500, obj_ids=[OBJ]),
                   engine, OBJ)
    config = lambda **kw: SelfTrainConfig(**{"iterations": 2, "lr": 1e-4, "method": "robust", "checkpoint_every": 0,
                                             "certificate": {"p_3d": 0.5, "tau_2d": 0.5}, **kw})

    def run(bs, d, perturb=False, **kw):
        torch.manual_seed(0)
        est = default_estimators(real)
        if perturb:  # must be overwritten by rank 0's weights
            with torch.no_grad():
                for e in est:
                    for p in e.parameters():
                        p.add_(0.5)
        grads = []
        named = lambda: {f"{k}.{n}": p.grad.detach().clone() for k, e in enumerate(est) for n, p in e.named_parameters()
                         if p.grad is not None}
        cfg = config(batch_size=bs, **{k: v for k, v in kw.items() if k in ("iterations", "checkpoint_every")})
        log = self_train(engine, est, real, cfg, out=kw.get("out"), resume=kw.get("resume", False), progress=False,
                         callback=lambda row: grads.append(named()), distributed=d)
        return {"log": log, "grads": grads, "weights": [e.state_dict() for e in est]}

    result = {"world_size": dist.world_size}
    if dist.is_main:  # the single-process loop, as one process runs it
        result["single"] = {bs: run(bs, None) for bs in (5, 1)}
        result["single"]["uninterrupted"] = run(5, None, iterations=4)
        run(5, None, iterations=2, checkpoint_every=2, out=out / "ckpt")
    dist.barrier()
    for bs in (5, 1):
        result[bs] = run(bs, dist, perturb=dist.rank > 0)
    result["resumed"] = run(5, dist, perturb=dist.rank > 0, iterations=4, checkpoint_every=2, out=out / "ckpt", resume=True)
    torch.save(result, out / f"rank{dist.rank}.pt")
    dist.barrier()
    dist.shutdown()


if __name__ == "__main__" and len(sys.argv) == 4 and sys.argv[1] == "--worker":
    _worker(Path(sys.argv[2]), Path(sys.argv[3]))
