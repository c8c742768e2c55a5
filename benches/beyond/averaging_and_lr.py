"""Two levers on self-training's last gap to supervision, tried on one object and seed from an
experiment's data (docs/SELF_TRAINING.md, "Averaged weights and the learning rate"):

- ``--probe average``: the experiment's self-training and supervision (400 iterations of 20
  observations at 3e-4), each also evaluated with averaged weights: exponential moving averages
  (decay 0.98 and 0.995, updated after every iteration or step) and the plain average of the
  second half of the run (SWA).
- ``--probe lr``: both trained at other learning rates (``--lrs``; the experiment uses 3e-4).

Every condition is evaluated on real-test as the experiment does (ensemble AUC@0.1·D and
certified fraction, multistart + depth certificate); sim-only is the experiment's pre-training
(40 epochs, same seed). One line per condition, and ``--out`` gets them as JSON.

    python benches/beyond/averaging_and_lr.py EXPERIMENT_OUT/data --object 4 --seed 0 --probe average --out avg.json

EXPERIMENT_OUT is a ``python -m certipose.selftrain.experiment`` output folder (its ``data/sim``
and ``data/real``). About 5 min (average) or 12 min (lr) on one core.
"""

import argparse
import copy
import json
from pathlib import Path

import torch

from certipose.selftrain import SelfTrainConfig, evaluate, reproducible, self_train, supervise
from experiment_data import load_experiment

ITERATIONS = 400


class Average:
    """Averaged copies of an ensemble's weights: ``decay`` (exponential) or ``"swa"`` (the plain
    mean of the updates from the second half of the run on). Integer buffers are copied."""

    def __init__(self, estimators, decay) -> None:
        self.decay, self.n = decay, 0
        self.copy = copy.deepcopy(estimators)

    def update(self, estimators, it: int) -> None:
        swa = self.decay == "swa"
        for c, e in zip(self.copy, estimators):
            mine, cur = c.state_dict(), e.state_dict()
            for k in mine:
                if not torch.is_floating_point(mine[k]) or (swa and it < ITERATIONS // 2):
                    mine[k].copy_(cur[k])
                    continue
                w = 1.0 / (self.n + 1) if swa else 1.0 - self.decay
                mine[k].mul_(1 - w).add_(cur[k], alpha=w)
        if swa and it >= ITERATIONS // 2:
            self.n += 1


def averages(estimators) -> dict:
    return {"ema 0.98": Average(estimators, 0.98), "ema 0.995": Average(estimators, 0.995),
            "swa": Average(estimators, "swa")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path)
    p.add_argument("--object", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--probe", choices=["average", "lr"], default="average")
    p.add_argument("--lrs", default="6e-4,1e-3", help="with --probe lr: comma-separated learning rates")
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args()
    reproducible(a.seed, 1)
    obj, seed = a.object, a.seed
    engine, _, _, labelled, unlabelled, test, base = load_experiment(a.data, obj, seed)
    pair = SelfTrainConfig(method="multistart", certificate={"kind": "depth"})
    rows = {}

    def row(name: str, est) -> None:
        s = evaluate(engine, est, test, config=pair).summary()
        rows[name] = {"auc_ensemble": s["auc_ensemble"], "certified_ensemble": s["certified_ensemble"]}
        print(f"| {name} | {s['auc_ensemble']:.1f} | {s['certified_ensemble']:.1f} |", flush=True)
        if a.out is not None:
            a.out.write_text(json.dumps(rows, indent=1))

    def config(lr: float) -> SelfTrainConfig:
        return SelfTrainConfig(iterations=ITERATIONS, batch_size=20, lr=lr, checkpoint_every=0, seed=seed,
                               method="multistart", certificate={"kind": "depth"})

    print(f"obj_id {obj}, seed {seed}\n\n| condition | ensemble AUC on real-test | certified on real-test (%) |\n|---|---|---|")
    row("sim-only", base)
    if a.probe == "lr":
        for lr in [float(x) for x in a.lrs.split(",")]:
            est = copy.deepcopy(base)
            self_train(engine, est, unlabelled, config(lr), progress=False)
            row(f"self-trained, lr {lr:g}", est)
            sup = copy.deepcopy(base)
            supervise(sup, labelled, steps=ITERATIONS, batch_size=20, lr=lr, seed=seed, progress=False)
            row(f"supervised, lr {lr:g}", sup)
        return
    est = copy.deepcopy(base)
    avg = averages(est)
    done = [0]

    def after_iteration(_row: dict) -> None:
        for v in avg.values():
            v.update(est, done[0])
        done[0] += 1

    self_train(engine, est, unlabelled, config(3e-4), progress=False, callback=after_iteration)
    row("self-trained", est)
    for k, v in avg.items():
        row(f"self-trained, {k}", v.copy)
    # Supervision's averages after each of its steps: every estimator takes one Adam step per
    # batch, so a step of the ensemble is len(sup) optimizer steps.
    sup = copy.deepcopy(base)
    savg = averages(sup)
    adam_step, steps = torch.optim.Adam.step, [0]

    def counted_step(self, *args, **kwargs):
        out = adam_step(self, *args, **kwargs)
        steps[0] += 1
        if steps[0] % len(sup) == 0:
            for v in savg.values():
                v.update(sup, steps[0] // len(sup) - 1)
        return out

    torch.optim.Adam.step = counted_step
    try:
        supervise(sup, labelled, steps=ITERATIONS, batch_size=20, lr=3e-4, seed=seed, progress=False)
    finally:
        torch.optim.Adam.step = adam_step
    row("supervised", sup)
    for k, v in savg.items():
        row(f"supervised, {k}", v.copy)


if __name__ == "__main__":
    main()
