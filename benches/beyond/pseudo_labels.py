"""Where self-training loses to supervision (docs/SELF_TRAINING.md, "The pseudo-label term"): from
the experiment's sim-only estimators of one object, (a) self-training on real-train with three
losses, and (b) supervision on real-train with the true labels of every observation, with the
true labels of only the observations the self-trained ensemble certifies, with its certified
pseudo-labels (corrected poses) of the same observations, and with those pseudo-labels less the
wrong ones (ADD-S above 0.05·D). Every condition is evaluated on real-test as the experiment
does (ensemble AUC@0.1·D and certified fraction, multistart + depth certificate).

    python benches/beyond/pseudo_labels.py EXPERIMENT_OUT/data --object 4 --seed 0

EXPERIMENT_OUT is a ``python -m certipose.selftrain.experiment`` output folder (its ``data/sim``
and ``data/real``); pre-training, iterations, batch size and learning rate are the experiment's
(40 epochs; 400 iterations of 20 observations at 3e-4), so the sim-only and supervised rows are
its rows. About 12 minutes on one core.
"""

import argparse
import copy
from pathlib import Path

import numpy as np
import torch

from certipose.selftrain import SelfTrainConfig, evaluate, keypoints_of, prepare, reproducible, self_train, supervise
from certipose.selftrain.loop import certified_pick, with_estimated_noise
from experiment_data import load_experiment

LOSSES = [
    ("authors' loss (λ = 1, ν = 0)", dict(weight=1.0, pseudo_label=0.0, augment=None)),
    ("authors' loss + augmented inputs", dict(weight=1.0, pseudo_label=0.0, augment={})),
    ("the paper's loss + augmented inputs (λ = 0, ν = 0)", dict(weight=0.0, pseudo_label=0.0, augment={})),
    ("both terms (λ = 1, ν = 1)", dict(weight=1.0, pseudo_label=1.0, augment=None, pseudo_label_pick="first")),
    ("pseudo-label term + augmented inputs (λ = 0, ν = 1)", dict(weight=0.0, pseudo_label=1.0, augment={}, pseudo_label_pick="first")),
    ("pseudo-label term, teacher refreshed every 100 iterations", dict(weight=0.0, pseudo_label=1.0, augment=None, refresh_every=100,
                                                                       pseudo_label_pick="first")),
    ("pseudo-label term, first certified estimate as the label", dict(weight=0.0, pseudo_label=1.0, augment=None, pseudo_label_pick="first")),
    ("pseudo-label term (λ = 0, ν = 1, best-agreeing certified estimate; the default)", dict(weight=0.0, pseudo_label=1.0, augment=None)),
]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path)
    p.add_argument("--object", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=400)
    p.add_argument("--default-only", action="store_true", help="self-train with the default loss alone (the last row of (a))")
    p.add_argument("--pick", choices=["first", "scored"], default="scored",
                   help="with --default-only: the pseudo-label's pick (first: the previous default)")
    args = p.parse_args()
    reproducible(args.seed, 1)
    obj, seed = args.object, args.seed
    engine, _, real_obs, labelled, unlabelled, test, base = load_experiment(args.data, obj, seed)
    pair = SelfTrainConfig(method="multistart", certificate={"kind": "depth"})

    def row(name: str, est) -> None:
        s = evaluate(engine, est, test, config=pair).summary()
        print(f"| {name} | {s['auc_ensemble']:.1f} | {s['certified_ensemble']:.1f} |", flush=True)

    print(f"obj_id {obj}, seed {seed}: {len(labelled)} real-train and {len(test)} real-test observations\n")
    print("| condition | ensemble AUC on real-test | certified on real-test (%) |\n|---|---|---|")
    row("sim-only", base)
    trained = None
    losses = [(f"pseudo-label term (λ = 0, ν = 1, pick {args.pick})", {**LOSSES[-1][1], "pseudo_label_pick": args.pick})] \
        if args.default_only else LOSSES
    for name, loss in losses:
        est = copy.deepcopy(base)
        config = SelfTrainConfig(iterations=args.iterations, batch_size=20, lr=3e-4, checkpoint_every=0, seed=seed,
                                 method="multistart", certificate={"kind": "depth"}, **loss)
        self_train(engine, est, unlabelled, config, progress=False)
        row(f"self-trained, {name}", est)
        trained = est  # the last loss is the default (or --pick's)

    # The default self-trained ensemble's certified outputs on real-train: its pseudo-labels.
    obs = labelled.obs
    cert = with_estimated_noise(pair.certificate, obs)
    b = torch.from_numpy(labelled.model_keypoints)
    Rs, ts, ocs = [], [], []
    for e in trained:
        e.eval()
        with torch.no_grad():
            kp = keypoints_of(e, e(labelled, torch.arange(len(labelled))), b).numpy()
        c = engine.correct(obs.points, kp, obs.obj_ids, method="multistart", masks=obs.masks, K=obs.K, depth=obs.depth,
                           certificate=cert)
        oc = engine.certify(c["R"], c["t"], obs.points, obs.masks, obs.K, obs.obj_ids, params=cert, depth=obs.depth)["oc"]
        Rs.append(c["R"]), ts.append(c["t"]), ocs.append(np.asarray(oc, bool))
    oc = np.stack(ocs)
    pick, cols = certified_pick(oc), np.arange(len(labelled))
    R, t, ok = np.stack(Rs)[pick, cols], np.stack(ts)[pick, cols], oc[pick, cols]
    wrong = engine.adds(R, t, obs.gt_R, obs.gt_t, obs.obj_ids) > 0.05 * labelled.diameter
    cos = (np.einsum("mij,mij->m", R, obs.gt_R) - 1) / 2
    turned = np.degrees(np.arccos(np.clip(cos, -1, 1))) > 15
    print(f"\n{int(ok.sum())} certified pseudo-labels: {int((ok & wrong).sum())} wrong by ADD-S (> 0.05·D), "
          f"{int((ok & turned).sum())} more than 15° off in rotation\n")

    def supervised(name: str, index: np.ndarray, rot: np.ndarray, trans: np.ndarray) -> None:
        sub = real_obs.subset(index)
        sub.gt_R, sub.gt_t = rot[index].astype(np.float32), trans[index].astype(np.float32)
        est = copy.deepcopy(base)
        supervise(est, prepare(sub, engine, obj, seed=seed), steps=args.iterations, batch_size=20, lr=3e-4, seed=seed,
                  progress=False)
        row(f"supervised, {name} ({len(index)} observations)", est)

    everything = np.arange(len(labelled))
    supervised("true labels of every observation", everything, obs.gt_R, obs.gt_t)
    supervised("true labels of the certified ones", np.flatnonzero(ok), obs.gt_R, obs.gt_t)
    supervised("pseudo-labels of the certified ones", np.flatnonzero(ok), R, t)
    supervised(f"pseudo-labels less the {int((ok & wrong).sum())} wrong", np.flatnonzero(ok & ~wrong), R, t)


if __name__ == "__main__":
    main()
