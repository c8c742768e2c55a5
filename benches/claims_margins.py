"""The margins of python/tests/test_selftrain.py's claims test: its body (pre-train 20 epochs,
self-train 150 iterations with the robust corrector and the paper's certificate at 0.8/0.8, and
the loss the test pins: the authors', λ = 1, ν = 0; `--loss default` for the default's)
over seeds and torch CPU-kernel levels, printing the ensemble AUC and certified fractions
before and after, one JSON line per run.

    python benches/claims_margins.py --objects 1,4 --seeds 0,1,2 --capabilities default,avx2,avx512

Each run is a subprocess with ATEN_CPU_CAPABILITY set (torch reads it at import); a level the
CPU lacks falls back to the best it has. The data are the test's (`certipose synth`, seeds 1–3).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

RUN = r"""
import json, sys
from pathlib import Path
import numpy as np
import certipose as cp
from certipose.selftrain import SelfTrainConfig, default_estimators, evaluate, prepare, pretrain, reproducible, self_train
root, obj, seed, threads = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
loss = json.loads(sys.argv[5])
cert = {"p_3d": 0.8, "tau_2d": 0.8}
reproducible(seed, threads)
engine = cp.Engine(root / "sim" / "models", backend="cpu")
load = lambda d, split, masks, gt: prepare(cp.bop.load_observations(root / d, split, masks=masks, max_points=2000, obj_ids=[obj], with_gt=gt), engine, obj)
sim, real, test = load("sim", "train", "mask_visib", True), load("real", "train", "mask_detected", False), load("real", "test", "mask_detected", True)
est = default_estimators(sim)
pretrain(est, sim, epochs=20, progress=False, seed=seed)
before = evaluate(engine, est, test, certificate=cert).summary()
log = self_train(engine, est, real, SelfTrainConfig(iterations=150, lr=3e-4, certificate=cert, checkpoint_every=0, method="robust", seed=seed, **loss), progress=False)
after = evaluate(engine, est, test, certificate=cert).summary()
first = float(np.mean([r["certified_ensemble"] for r in log[:30]]))
last = float(np.mean([r["certified_ensemble"] for r in log[-30:]]))
print(json.dumps(dict(obj=obj, seed=seed, threads=threads, train_certified=[round(first, 3), round(last, 3)],
                      auc=[round(before["auc_ensemble"], 2), round(after["auc_ensemble"], 2)],
                      test_certified=[round(before["certified_ensemble"], 1), round(after["certified_ensemble"], 1)])))
"""


# The losses `--loss` chooses between (SelfTrainConfig fields).
LOSSES = {
    "authors": {"weight": 1.0, "pseudo_label": 0.0, "augment": None},
    "default": {"weight": 0.0, "pseudo_label": 1.0, "augment": None, "pseudo_label_pick": "scored"},
    "first": {"weight": 0.0, "pseudo_label": 1.0, "augment": None, "pseudo_label_pick": "first"},
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--certipose", default=str(Path(__file__).resolve().parents[1] / "target" / "release" / "certipose"))
    p.add_argument("--objects", default="1,4")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--capabilities", default="default,avx2,avx512")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--data", type=Path, default=None, help="reuse this data folder (default: a new temporary one)")
    p.add_argument("--loss", choices=sorted(LOSSES), default="authors",
                   help="the self-training loss: the authors' (λ = 1, ν = 0), the default (λ = 0, ν = 1, best-agreeing certified "
                        "estimate as the label) or first (the default with the first certified estimate, before 2026-12-24)")
    args = p.parse_args()
    root = args.data or Path(tempfile.mkdtemp(prefix="claims-"))
    if not (root / "sim").exists():
        for name, seed, split, scenes, sensor, detector in [
            ("sim", 1, "train", 50, "ideal", "perfect"),
            ("real", 2, "train", 24, "structured-light", "leaky"),
            ("real", 3, "test", 12, "structured-light", "leaky"),
        ]:
            subprocess.run([args.certipose, "synth", "--out", str(root / name), "--seed", str(seed), "--scenes", str(scenes),
                            "--images", "8", "--split", split, "--sensor", sensor, "--detector", detector, "--upright"],
                           check=True, capture_output=True)
    for obj in args.objects.split(","):
        for cap in args.capabilities.split(","):
            for seed in args.seeds.split(","):
                env = {**os.environ, "ATEN_CPU_CAPABILITY": cap}
                out = subprocess.run([sys.executable, "-c", RUN, str(root), obj, seed, str(args.threads), json.dumps(LOSSES[args.loss])],
                                     env=env, capture_output=True, text=True)
                if out.returncode != 0:
                    print(out.stderr, file=sys.stderr)
                    return 1
                row = json.loads(out.stdout.strip().splitlines()[-1])
                print(json.dumps({"capability": cap, **row}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
