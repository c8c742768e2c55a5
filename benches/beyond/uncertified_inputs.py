"""What the observations whose corrected estimate fails the certificate look like (docs/SELF_TRAINING.md,
"Augmented inputs"): the example estimators pre-trained on an experiment's sim set, their outputs on
its real-train set corrected by multistart with the depth check and certified by the depth
certificate, then per group (certified or not): the number of observed points, the fraction of
them on the object at the true pose (the paper certificate's frac3d at ε = 0.03·D), and the raw
estimate's translation and rotation error; and how many of the failing ones a wider search
(starts rotated by up to 180°, 4 alternates) turns into certified estimates, right or wrong.

    python benches/beyond/uncertified_inputs.py EXPERIMENT_OUT/data --object 4 --seed 0

EXPERIMENT_OUT is a ``python -m certipose.selftrain.experiment`` output folder (its ``data/sim``
and ``data/real``); pre-training is the experiment's (40 epochs, same seed), so the estimators are
its sim-only ones.
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from certipose import Engine, bop
from certipose.selftrain import default_estimators, keypoints_of, prepare, pretrain, reproducible
from certipose.selftrain.loop import with_estimated_noise

WIDE = {"angles_deg": [30, 60, 90, 120, 150, 180], "alternates": 4}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path)
    p.add_argument("--object", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", default="train")
    args = p.parse_args()
    reproducible(args.seed, 1)
    engine = Engine(args.data / "sim" / "models", backend="cpu")
    load = lambda d, split, masks, gt: prepare(
        bop.load_observations(d, split, masks=masks, max_points=2000, seed=args.seed, obj_ids=[args.object], with_gt=gt),
        engine, args.object, seed=args.seed)
    sim = load(args.data / "sim", "train", "mask_visib", True)
    torch.manual_seed(args.seed)
    est = default_estimators(sim)
    pretrain(est, sim, epochs=40, seed=args.seed, progress=False)
    real = load(args.data / "real", args.split, "mask_detected", True)
    o, d = real.obs, real.diameter
    cert = with_estimated_noise({"kind": "depth"}, o)
    certify = lambda c: np.asarray(engine.certify(c["R"], c["t"], o.points, o.masks, o.K, o.obj_ids, params=cert, depth=o.depth)["oc"], bool)
    on_object = np.asarray(engine.certify(o.gt_R, o.gt_t, o.points, o.masks, o.K, o.obj_ids, params={"eps_3d": 0.03})["frac3d"])
    n = np.array([len(x) for x in o.points])
    b = torch.from_numpy(real.model_keypoints)
    print(f"{len(real)} observations; true poses certified {100 * certify({'R': o.gt_R, 't': o.gt_t}).mean():.1f}%")
    for e in est:
        e.eval()
        with torch.no_grad():
            kp = keypoints_of(e, e(real, torch.arange(len(real))), b).numpy()
        raw = engine.correct(o.points, kp, o.obj_ids, method="naive")
        dt = np.linalg.norm(raw["t"] - o.gt_t, axis=1) / d
        rel = np.einsum("bij,bkj->bik", raw["R"], o.gt_R)
        angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        runs = {}
        for name, ms in [("default", None), ("wide", WIDE)]:
            c = engine.correct(o.points, kp, o.obj_ids, method="multistart", masks=o.masks, K=o.K, depth=o.depth, certificate=cert, multistart=ms)
            runs[name] = (certify(c), engine.adds(c["R"], c["t"], o.gt_R, o.gt_t, o.obj_ids) < 0.05 * d)
        oc, right = runs["default"]
        print(f"{type(e).__name__}: certified {100 * oc.mean():.1f}% ({(oc & ~right).sum()} of them wrong)")
        for label, sel in [("certified", oc), ("not certified", ~oc)]:
            print(f"  {label:13s} n={sel.sum():3d}  points median {np.median(n[sel]):.0f}  on the object median "
                  f"{np.median(on_object[sel]):.2f}  raw translation error median {np.median(dt[sel]):.2f}·D  raw rotation error "
                  f"median {np.median(angle[sel]):.0f}°")
        woc, wright = runs["wide"]
        print(f"  wider search: of the {(~oc).sum()} not certified, {(~oc & woc & wright).sum()} certified and right, "
              f"{(~oc & woc & ~wright).sum()} certified and wrong")


if __name__ == "__main__":
    main()
