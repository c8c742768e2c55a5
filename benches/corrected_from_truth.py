"""What the multi-start corrector does to poses that are already right, per object: every
observation of a labelled BOP set with depth started from its ground-truth keypoints (and from
them turned by ANGLE° about a random axis through the model origin), corrected with
`method="multistart"` and its depth check as the self-training loop runs it, then certified
with the depth certificate at its defaults (noise estimated from the set's depth images).
Prints the certified fraction, the median ADD-S / D and the AUC@0.1·D per object, start and
variant. The variants are multistart settings (JSON, as the `multistart` section of
`--config`); the default pair compares the TLS refinement with and without its back-facing
gate (`tls_back_facing` 0 and 1).

    python benches/corrected_from_truth.py DATASET [--angles 0,25] [--variants JSON]
"""

import argparse
import json
import time

import numpy as np

import certipose as cp
from certipose.selftrain.loop import with_estimated_noise
from certificate_vs_adds import rotation  # benches/ is on sys.path when run as a script

VARIANTS = {"back faces unpaired (default)": {}, "back faces paired": {"tls_back_facing": 1.0}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset", help="a labelled BOP dataset with depth (models/ and SPLIT/)")
    p.add_argument("--split", default="test")
    p.add_argument("--masks", default="mask_detected")
    p.add_argument("--angles", default="0,25", help="start rotations, degrees")
    p.add_argument("--variants", default=None, help='JSON {"name": {multistart settings}, ...}')
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    variants = json.loads(args.variants) if args.variants else VARIANTS
    engine = cp.Engine(f"{args.dataset}/models", backend="cpu")
    test = cp.bop.load_observations(args.dataset, args.split, masks=args.masks, max_points=2000, with_gt=True)
    cert = with_estimated_noise({"kind": "depth"}, test)
    rng = np.random.default_rng(args.seed)
    print("| object | true poses certified | start | multistart | certified | median ADD-S / D | AUC@0.1·D | seconds |")
    print("|---|---|---|---|---|---|---|---|")
    for obj in sorted(set(test.obj_ids.tolist())):
        o = test.subset(np.flatnonzero(test.obj_ids == obj))
        d = float(engine.diameter(obj))
        b = np.asarray(engine.keypoints(obj))
        gt = engine.certify(o.gt_R, o.gt_t, o.points, o.masks, o.K, o.obj_ids, params=cert, depth=o.depth)
        for deg in [float(a) for a in args.angles.split(",")]:
            rs = [r @ rotation(rng.normal(size=3), np.radians(deg)) for r in o.gt_R]
            kp = np.stack([(b @ r.T + t).astype(np.float32) for r, t in zip(rs, o.gt_t)])
            for name, ms in variants.items():
                t0 = time.monotonic()
                c = engine.correct(o.points, kp, o.obj_ids, method="multistart", masks=o.masks, K=o.K, depth=o.depth,
                                   certificate=cert, multistart=ms)
                dt = time.monotonic() - t0
                oc = engine.certify(c["R"], c["t"], o.points, o.masks, o.K, o.obj_ids, params=cert, depth=o.depth)["oc"]
                adds = engine.adds(c["R"], c["t"], o.gt_R, o.gt_t, o.obj_ids)
                print(f"| {obj} | {100 * np.mean(gt['oc']):.1f}% of {len(o)} | {deg:g}° | {name} | {100 * np.mean(oc):.1f}% | "
                      f"{np.median(adds) / d:.4f} | {100 * cp.auc(adds, 0.1 * d):.1f} | {dt:.1f} |", flush=True)


if __name__ == "__main__":
    main()
