"""Supervision on the foreign set's labels beside a `python -m certipose.selftrain` run on it:
the bar self-training is measured against (docs/SELF_TRAINING.md, "On a set certipose did not
make").

    python benches/foreign/supervised.py --run RUN --models F/models --real F --eval F \
        [--iterations 300 --lr 1e-4]

RUN is the self-training CLI's ``--out`` (its ``obj_XXXXXX/pretrained.pt`` are the start, its
``eval.json`` the sim-only and self-trained rows); F holds ``train`` and ``test`` splits with
``mask_detected`` (``benches/foreign/make_set.py --split``). The supervised estimators start from
the same pre-trained weights, take as many steps at the same rate, on the same observations
with their true poses, and are evaluated with the same corrector and certificate (the CLI's
defaults). Prints one row per object and writes ``RUN/supervised.json``.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from certipose import Engine, bop
from certipose.selftrain import SelfTrainConfig, default_estimators, evaluate, prepare, reproducible, supervise


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--models", type=Path, required=True)
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--eval", type=Path, required=True)
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--batch-size", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    reproducible(args.seed, args.threads)
    engine = Engine(args.models, backend="cpu")
    config = SelfTrainConfig()
    load = lambda d, split: bop.load_observations(d, split, masks="mask_detected", max_points=2000, seed=args.seed, with_gt=True)
    train, test = load(args.real, "train"), load(args.eval, "test")
    rows = {}
    for run in sorted(args.run.glob("obj_*")):
        obj = int(run.name.split("_")[1])
        pick = lambda o: o.subset(np.flatnonzero(o.obj_ids == obj))
        rl, td = prepare(pick(train), engine, obj, seed=args.seed), prepare(pick(test), engine, obj, seed=args.seed)
        est = default_estimators(rl)
        for e, sd in zip(est, torch.load(run / "pretrained.pt", weights_only=False, map_location="cpu")):
            e.load_state_dict(sd)
        supervise(est, rl, steps=args.iterations, batch_size=args.batch_size, lr=args.lr, seed=args.seed, progress=False)
        sup = evaluate(engine, est, td, config=config).summary()
        report = json.loads((run / "eval.json").read_text())
        rows[obj] = {"sim_only": report["sim_only"], "self_trained": report["self_trained"], "supervised": sup,
                     "certified_first": report["certified_first"], "certified_last": report["certified_last"]}
        r = rows[obj]
        print(f"obj {obj}: ensemble AUC sim-only {r['sim_only']['auc_ensemble']:.1f} → self-trained {r['self_trained']['auc_ensemble']:.1f} "
              f"(supervised {sup['auc_ensemble']:.1f}); estimators without the corrector "
              + ", ".join(f"{r['sim_only'][f'auc_raw_{k}']:.1f} → {r['self_trained'][f'auc_raw_{k}']:.1f} ({sup[f'auc_raw_{k}']:.1f})" for k in range(len(est)))
              + f"; certified batches {100 * r['certified_first']:.0f}% → {100 * r['certified_last']:.0f}%", flush=True)
    (args.run / "supervised.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
