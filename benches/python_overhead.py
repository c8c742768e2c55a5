"""The cost of calling the training step from Python (docs/ARCHITECTURE.md §13, issue 8): `Engine.training_step`
(numpy in, conversions and checks, the engine, numpy out) against the same step timed inside
Rust on inputs converted once (`Engine._time_training_step`). Reports numbers; asserts nothing.

    python benches/python_overhead.py [--batches 20,1024] [--backends cpu,gpu] [--repeats 3]

Data: a `certipose synth` dataset of the bundled models (n ≤ 1000 points per observation), two
estimators per observation: keypoints (ground truth + 5% of D noise) and a pose-only estimate
(ground truth rotated by ~3°).
"""

import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import certipose as cp

REPO = Path(__file__).resolve().parents[1]


def rotation(rng, angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", default="20,1024")
    p.add_argument("--backends", default="cpu,gpu")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--certipose", default=os.environ.get("CERTIPOSE_BIN", str(REPO / "target/release/certipose")))
    args = p.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        scenes = max(4, -(-max(batches) // 36))
        subprocess.run([args.certipose, "synth", "--out", str(data), "--scenes", str(scenes), "--images", "8",
                        "--seed", "5"], check=True, stdout=subprocess.DEVNULL)
        obs = cp.bop.load_observations(data, masks="mask_visib", max_points=1000, with_gt=True)
        rng = np.random.default_rng(0)
        print(f"{len(obs)} observations, mean {np.mean([len(x) for x in obs.points]):.0f} points")
        print(f"{'backend':<8} {'device':<40} {'batch':>6} {'python s/step':>14} {'rust s/step':>12} {'overhead':>9}")
        for backend in args.backends.split(","):
            try:
                eng = cp.Engine(data / "models", backend=backend)
            except (RuntimeError, ValueError) as e:
                print(f"{backend:<8} skipped: {e}")
                continue
            for b in batches:
                if b > len(obs):
                    print(f"{backend:<8} batch {b}: only {len(obs)} observations")
                    continue
                idx = np.arange(b)
                kp, rs = [], []
                for i in idx:
                    obj = int(obs.obj_ids[i])
                    d = eng.diameter(obj)
                    y = eng.keypoints(obj) @ obs.gt_R[i].T + obs.gt_t[i]
                    kp.append((y + rng.normal(scale=0.05 * d, size=y.shape)).astype(np.float32))
                    rs.append(rotation(rng, np.radians(3)) @ obs.gt_R[i])
                inputs = ([obs.points[i] for i in idx], [obs.masks[i] for i in idx], obs.K[idx], obs.obj_ids[idx],
                          [{"keypoints": kp}, {"R": np.asarray(rs, np.float32), "t": obs.gt_t[idx]}])
                eng.training_step(*inputs)  # warm-up
                start = time.perf_counter()
                for _ in range(args.repeats):
                    eng.training_step(*inputs)
                py = (time.perf_counter() - start) / args.repeats
                rust = eng._time_training_step(*inputs, repeats=args.repeats)
                print(f"{backend:<8} {eng.device[:40]:<40} {b:>6} {py:>14.4f} {rust:>12.4f} {100 * (py - rust) / rust:>8.1f}%")


if __name__ == "__main__":
    main()
