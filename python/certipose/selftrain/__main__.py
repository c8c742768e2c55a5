"""``python -m certipose.selftrain``: pre-train the example estimators on a labelled BOP
dataset (sim), self-train them on an unlabeled one (real) through the engine, evaluate.

Per object, ``OUT/obj_XXXXXX/`` receives ``pretrained.pt``, ``checkpoint.pt`` (every
``--checkpoint-every`` iterations), ``log.jsonl`` (loss and certified fractions per iteration),
``final.pt`` and, when ``--eval`` names a labelled set, ``eval.json`` (AUC@0.1·D and certified
fractions before and after self-training; ``estimators`` names them, and a key ending in
``_k`` is ``estimators[k]``'s). Without ``--resume`` an earlier run's files there are removed
first; ``--resume`` refuses settings that differ from the checkpoint's. Only obj_id and the
observations of ``--real`` are read during self-training.

Under ``torchrun --nproc_per_node=N -m certipose.selftrain …`` (``WORLD_SIZE`` > 1) each
global batch of ``--batch-size`` is split across the N ranks and the gradients are summed
over them (gloo on the CPU, nccl with ``--device cuda``, which becomes ``cuda:LOCAL_RANK``);
rank 0 pre-trains, evaluates and writes every file, and a checkpoint resumes on any N
(:mod:`certipose.selftrain.distributed`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from .. import Engine, bop
from . import SelfTrainConfig, default_estimators, evaluate, place, pretrain, prepare, reproducible, self_train
from . import distributed
from . import augment
from .loop import add_label_args, weight_arg


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m certipose.selftrain",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--models", required=True, type=Path, help="BOP models folder (obj_XXXXXX.ply, models_info.json)")
    p.add_argument("--sim", required=True, type=Path, help="labelled BOP dataset to pre-train on")
    p.add_argument("--real", required=True, type=Path, help="unlabeled BOP dataset to self-train on (its poses are never read)")
    p.add_argument("--eval", type=Path, default=None, help="labelled BOP dataset to evaluate on (e.g. a test split of the real data)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--split", default="test", help="split folder of --sim and --real")
    p.add_argument("--eval-split", default="test", help="split folder of --eval")
    p.add_argument("--sim-masks", default="mask_visib", help="mask folder of --sim")
    p.add_argument("--real-masks", default="mask_detected", help="mask folder of --real and --eval")
    p.add_argument("--real-detections", type=Path, default=None,
                   help="a detector's COCO-RLE JSON for --real instead of --real-masks (then --real needs no scene_gt.json)")
    p.add_argument("--objects", type=lambda s: [int(x) for x in s.split(",")], default=None, help="obj_ids, comma separated (default: every model)")
    p.add_argument("--max-points", type=int, default=2000, help="observed points kept per observation (seeded subsample)")
    p.add_argument("--pretrain-epochs", type=int, default=30)
    p.add_argument("--iterations", type=int, default=800,
                   help="self-training SGD iterations (default 800: it keeps gaining after 300, docs/SELF_TRAINING.md)")
    p.add_argument("--batch-size", type=int, default=20, help="observations per self-training iteration")
    p.add_argument("--lr", type=float, default=1e-4, help="self-training learning rate (Adam)")
    p.add_argument("--rule", choices=["straight_through", "implicit"], default="straight_through")
    p.add_argument("--weight", type=weight_arg, default=0.0,
                   help="λ of the authors' correction term, each estimate pulled toward its own correction (default 0: off)")
    p.add_argument("--pseudo-label", type=weight_arg, default=1.0,
                   help="ν of the pseudo-label term, every estimate pulled toward the ensemble's certified output (default 1; 0: off)")
    add_label_args(p)
    p.add_argument("--no-corrector", action="store_true", help="self-train on uncorrected estimates (Δ = 0: the robust corrector frozen, whatever --method)")
    p.add_argument("--checkpoint-every", type=int, default=50)
    p.add_argument("--eval-every", type=int, default=0, help="evaluate on --eval every N iterations (0: only at the end)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/obj_XXXXXX/checkpoint.pt (and reuse pretrained.pt)")
    p.add_argument("--method", choices=["robust", "multistart", "nonrobust", "naive", "icp"], default="multistart",
                   help="how each estimate is corrected inside the loss and in evaluation (default: the pair docs/SELF_TRAINING.md measures best, with --certificate depth)")
    p.add_argument("--certificate", choices=["paper", "depth"], default="depth",
                   help="paper: the 3D and 2D certificates; depth: rendered vs observed depth (noise estimated from the depth images)")
    p.add_argument("--p-3d", type=float, default=None, help="3D certificate threshold p (default: the engine's 0.9)")
    p.add_argument("--tau-2d", type=float, default=None, help="2D certificate threshold τ2D (default: the engine's 0.9)")
    p.add_argument("--augment", type=augment.parse_arg, default=None, metavar="JSON|none",
                   help="the augmented-input term (SelfTrainConfig.augment; default off): the estimators also learn the "
                        "ensemble's certified estimates from copies of the observations cut away and bled onto others' points; "
                        "a JSON object of certipose.selftrain.augment.Augment's fields over its defaults ('{}': the defaults), or none")
    p.add_argument("--backend", choices=["auto", "gpu", "cpu"], default="auto")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu",
                   help="torch device of the estimators (e.g. cuda, cuda:1); the engine's arrays cross on the host")
    p.add_argument("--threads", type=int, default=2,
                   help="torch CPU threads, fixed so that a run repeats (results depend on the thread count)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--dist-timeout", type=float, default=7200.0,
                   help="under torchrun: seconds any collective may wait (the other ranks wait while rank 0 pre-trains or evaluates)")
    return p


def run(args: argparse.Namespace) -> None:
    dist = distributed.init(args.device, timeout_s=args.dist_timeout)
    try:
        _run(args, dist)
    finally:
        dist.shutdown()


def _run(args: argparse.Namespace, dist: distributed.Distributed) -> None:
    main = dist.is_main
    device = distributed.local_device(args.device, dist)
    reproducible(args.seed, args.threads)
    place([], device, "--device")  # refused before any data is read
    engine = Engine(args.models, backend=args.backend)
    print(f"{dist.log_prefix()}backend: {engine.backend} on {engine.device} ({engine.backend_reason})", file=sys.stderr)
    objects = args.objects or engine.obj_ids
    unknown = [o for o in objects if o not in engine.obj_ids]
    if unknown:
        raise ValueError(f"--objects: obj_id {unknown[0]} has no model in {args.models}")
    load = lambda d, split, masks, gt: bop.load_observations(d, split, masks=masks, max_points=args.max_points, seed=args.seed, obj_ids=objects, with_gt=gt)
    sim = load(args.sim, args.split, args.sim_masks, True)
    if args.real_detections is not None:
        real = bop.load_observations(args.real, args.split, max_points=args.max_points, seed=args.seed, obj_ids=objects,
                                     detections=args.real_detections)
    else:
        real = load(args.real, args.split, args.real_masks, False)
    test = load(args.eval, args.eval_split, args.real_masks, True) if args.eval else None
    config = SelfTrainConfig(
        iterations=args.iterations,
        batch_size=args.batch_size,
        lr=args.lr,
        rule=args.rule,
        weight=args.weight,
        pseudo_label=args.pseudo_label,
        refresh_every=args.refresh_every,
        pseudo_label_pick=args.pseudo_label_pick,
        turns=args.turns,
        corrector={"max_iterations": 0} if args.no_corrector else None,
        certificate={
            k: v for k, v in [("kind", "depth" if args.certificate == "depth" else None), ("p_3d", args.p_3d), ("tau_2d", args.tau_2d)] if v is not None
        } or None,
        method="robust" if args.no_corrector else args.method,
        checkpoint_every=args.checkpoint_every,
        eval_every=args.eval_every if test is not None else 0,
        seed=args.seed,
        augment=args.augment,
    )
    for obj in objects:
        out = args.out / f"obj_{obj:06d}"
        if main:
            out.mkdir(parents=True, exist_ok=True)
            if not args.resume:
                # An earlier run's outputs would be mistaken for this one's.
                for stale in ("pretrained.pt", "checkpoint.pt", "final.pt", "log.jsonl", "eval.json"):
                    (out / stale).unlink(missing_ok=True)
        pick = lambda o: o.subset(np.flatnonzero(o.obj_ids == obj))
        s, r = pick(sim), pick(real)
        if len(s) == 0 or len(r) == 0:
            if main:
                print(f"obj_id {obj}: skipped ({len(s)} sim and {len(r)} real observations)", file=sys.stderr)
            continue
        sim_data = prepare(s, engine, obj, seed=args.seed)
        real_data = prepare(r, engine, obj, seed=args.seed)
        test_data = prepare(pick(test), engine, obj, seed=args.seed) if test is not None and len(pick(test)) else None
        estimators = default_estimators(sim_data)
        pre = out / "pretrained.pt"
        if main:  # the other ranks wait for rank 0's weights (broadcast by self_train)
            if args.resume and pre.exists():
                for e, sd in zip(estimators, torch.load(pre, weights_only=False, map_location="cpu")):
                    e.load_state_dict(sd)
            else:
                pretrain(estimators, sim_data, epochs=args.pretrain_epochs, seed=args.seed, progress=not args.quiet, device=device)
                torch.save([e.state_dict() for e in estimators], pre)
        # Keys ending in _k refer to estimators[k] (in preference order).
        report = {"estimators": [type(e).__name__ for e in estimators]}
        evaluator = None
        if test_data is not None and main:  # evaluation: rank 0 alone
            report["sim_only"] = evaluate(engine, estimators, test_data, config=config, device=device).summary()
            evaluator = lambda: evaluate(engine, estimators, test_data, config=config, device=device).summary()
        resume = dist.broadcast_object(args.resume and (out / "checkpoint.pt").exists())  # rank 0's files decide
        log = self_train(engine, estimators, real_data, config, out=out, resume=resume, evaluator=evaluator, progress=not args.quiet and main,
                         device=device, distributed=dist)
        if not main:
            continue
        torch.save([e.state_dict() for e in estimators], out / "final.pt")
        if test_data is not None:
            report["self_trained"] = evaluate(engine, estimators, test_data, config=config, device=device).summary()
        report["certified_first"] = log[0]["certified_ensemble"] if log else None
        report["certified_last"] = log[-1]["certified_ensemble"] if log else None
        (out / "eval.json").write_text(json.dumps(report, indent=2))
        line = f"obj_id {obj}: certified (ensemble, training batches) {report['certified_first']:.0%} → {report['certified_last']:.0%}"
        if test_data is not None:
            line += f"; AUC@0.1D ensemble {report['sim_only']['auc_ensemble']:.1f} → {report['self_trained']['auc_ensemble']:.1f}"
        print(line)
    dist.barrier()  # every rank leaves together, after rank 0's last files


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        run(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
