"""Whether correction and certificate see a turn about a model axis (docs/SELF_TRAINING.md, "A teacher
refreshed every R iterations"): multistart with its depth check, started from every real-train
observation's true keypoints turned by each angle about one axis of the model frame, then the depth
certificate at its defaults. Per angle: the fraction certified, the median rotation error of the
result, the fraction more than 15° off, and the fraction certified while more than 15° off; per
turned angle also how often its result's objective is above (worse than) the result of the
unturned start by more than 1%, and below it.

    python benches/beyond/turned_starts.py EXPERIMENT_OUT/data --object 3 --axis z --angles 0,90,180

EXPERIMENT_OUT is a ``python -m certipose.selftrain.experiment`` output folder (its ``data/sim/models``
and ``data/real``). A few seconds per angle.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from certipose import Engine, bop
from certipose.selftrain.loop import with_estimated_noise


def angle_deg(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotations, degrees, per row."""
    c = (np.einsum("mij,mij->m", ra, rb) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def turn(axis: str, deg: float) -> np.ndarray:
    """The rotation by ``deg`` about model axis ``axis``."""
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    m = np.eye(3)
    m[i, i], m[j, j], m[i, j], m[j, i] = c, c, -s, s
    return m


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data", type=Path)
    p.add_argument("--object", type=int, default=3)
    p.add_argument("--axis", choices=["x", "y", "z"], default="z")
    p.add_argument("--angles", default="0,90,180", help="degrees, comma-separated; the first is the reference")
    args = p.parse_args()
    angles = [float(a) for a in args.angles.split(",")]
    engine = Engine(args.data / "sim" / "models", backend="cpu")
    obs = bop.load_observations(args.data / "real", "train", masks="mask_detected", max_points=2000, seed=0,
                                obj_ids=[args.object], with_gt=True)
    info = json.loads((args.data / "real" / "models" / f"obj_{args.object:06d}.keypoints.json").read_text())
    b = np.asarray(info["keypoints"], np.float64)
    cert = with_estimated_noise({"kind": "depth"}, obs)
    print(f"obj_id {args.object}: {len(obs.obj_ids)} real-train observations, turns about model {args.axis}\n")
    print("| start turned by | certified | median rotation error of the result | > 15° off | certified and > 15° off |")
    print("|---|---|---|---|---|")
    results = []
    for deg in angles:
        r0 = obs.gt_R.astype(np.float64) @ turn(args.axis, deg)
        kp = (np.einsum("mij,nj->mni", r0, b) + obs.gt_t[:, None, :]).astype(np.float32)
        c = engine.correct(obs.points, kp, obs.obj_ids, method="multistart", masks=obs.masks, K=obs.K, depth=obs.depth,
                           certificate=cert)
        oc = np.asarray(engine.certify(c["R"], c["t"], obs.points, obs.masks, obs.K, obs.obj_ids, params=cert,
                                       depth=obs.depth)["oc"], bool)
        err = angle_deg(c["R"], obs.gt_R)
        off = err > 15
        results.append((np.asarray(c["objective"]), off))
        print(f"| {deg:g}° | {oc.mean():.1%} | {np.median(err):.1f}° | {off.mean():.1%} | {(oc & off).mean():.1%} |")
    f0 = results[0][0]
    print()
    for deg, (f, off) in zip(angles[1:], results[1:]):
        print(f"turned {deg:g}°: of the {off.sum()} results > 15° off, objective above the unturned start's result by > 1%: "
              f"{((f > f0 * 1.01) & off).sum()}, below it by > 1%: {((f < f0 * 0.99) & off).sum()}")


if __name__ == "__main__":
    main()
