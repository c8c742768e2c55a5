"""How strict the depth certificate is at a given ADD-S, per object: ground-truth poses of a
real-test set (the experiment's, `python -m certipose.selftrain.experiment --out OUT` leaves it
in OUT/data/real) perturbed by a random rotation (angle uniform in [0, 12]°, random axis through
the model origin) and a random translation (size uniform in [0, 0.06]·D, random direction), six
draws per observation, certified with the depth certificate at its defaults (noise estimated
from the set's depth images, as the self-training loop fixes it). Prints the certified fraction
per bin of the perturbed pose's ADD-S / D, and the mean perturbation in two bins: an object
whose surface hides errors from ADD-S (a body of revolution) shows larger perturbations at the
same ADD-S and a lower certified fraction there. A second table turns the ground-truth poses
about the model's z axis (the mug's axis of revolution: its handle moves, its body does not)
and prints the certified fraction and the median ADD-S / D.

    python benches/certificate_vs_adds.py OUT/data/real [--certificate JSON]

`--certificate` sets depth-certificate parameters over the defaults, e.g. the first version's
mask test: '{"mask_band_px": 0, "mask_skip_occluded": false, "mask_floor": 0}'.
"""

import argparse
import json

import numpy as np

import certipose as cp
from certipose.selftrain.loop import with_estimated_noise

BINS = [0, 0.01, 0.02, 0.03, 0.05, 0.1, np.inf]


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset", help="a labelled BOP dataset with depth (models/ and SPLIT/)")
    p.add_argument("--split", default="test")
    p.add_argument("--masks", default="mask_detected")
    p.add_argument("--draws", type=int, default=6, help="perturbations per observation")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--certificate", default="{}", help="JSON: depth-certificate parameters over the defaults")
    args = p.parse_args()
    engine = cp.Engine(f"{args.dataset}/models", backend="cpu")
    test = cp.bop.load_observations(args.dataset, args.split, masks=args.masks, max_points=2000, with_gt=True)
    cert = with_estimated_noise({"kind": "depth", **json.loads(args.certificate)}, test)
    rng = np.random.default_rng(args.seed)
    print("| object | D (mm) | " + " | ".join(f"ADD-S/D in [{lo}, {hi})" for lo, hi in zip(BINS[:-2], BINS[1:-1])) +
          " | mean perturbation at ADD-S/D in [0.02, 0.03) |")
    print("|---" * (len(BINS) - 1 + 2) + "|")
    for obj in sorted(set(test.obj_ids.tolist())):
        o = test.subset(np.flatnonzero(test.obj_ids == obj))
        d = float(engine.diameter(obj))
        rs, ts, rows, sizes = [], [], [], []
        for _ in range(args.draws):
            for i in range(len(o)):
                angle = np.radians(rng.uniform(0, 12))
                shift = rng.uniform(0, 0.06) * d
                direction = rng.normal(size=3)
                rs.append(o.gt_R[i] @ rotation(rng.normal(size=3), angle))
                ts.append(o.gt_t[i] + shift * direction / np.linalg.norm(direction))
                rows.append(i)
                sizes.append((np.degrees(angle), shift / d))
        rows, sizes = np.array(rows), np.array(sizes)
        r, t = np.stack(rs), np.stack(ts)
        adds = engine.adds(r, t, o.gt_R[rows], o.gt_t[rows], o.obj_ids[rows]) / d
        oc = np.asarray(engine.certify(r, t, [o.points[i] for i in rows], [o.masks[i] for i in rows], o.K[rows],
                                       o.obj_ids[rows], params=cert, depth=[o.depth[i] for i in rows])["oc"], bool)
        cells = []
        for lo, hi in zip(BINS[:-2], BINS[1:-1]):
            m = (adds >= lo) & (adds < hi)
            cells.append(f"{100 * oc[m].mean():.1f}% of {m.sum()}" if m.any() else "–")
        m = (adds >= 0.02) & (adds < 0.03)
        moved = f"{sizes[m, 0].mean():.1f}°, {sizes[m, 1].mean():.3f}·D" if m.any() else "–"
        print(f"| {obj} | {d:.1f} | " + " | ".join(cells) + f" | {moved} |")
    turns = [10, 30, 90, 180]
    print()
    print("| object | " + " | ".join(f"turned {a}° about model z: certified, median ADD-S/D" for a in turns) + " |")
    print("|---" * (len(turns) + 1) + "|")
    for obj in sorted(set(test.obj_ids.tolist())):
        o = test.subset(np.flatnonzero(test.obj_ids == obj))
        d = float(engine.diameter(obj))
        cells = []
        for a in turns:
            r = np.einsum("bij,jk->bik", o.gt_R, rotation(np.array([0.0, 0.0, 1.0]), np.radians(a)))
            adds = engine.adds(r, o.gt_t, o.gt_R, o.gt_t, o.obj_ids) / d
            oc = np.asarray(engine.certify(r, o.gt_t, o.points, o.masks, o.K, o.obj_ids, params=cert, depth=o.depth)["oc"], bool)
            cells.append(f"{100 * oc.mean():.1f}%, {np.median(adds):.3f}")
        print(f"| {obj} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
