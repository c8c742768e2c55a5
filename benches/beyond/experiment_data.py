"""The sets and sim-only estimators of one object of a ``python -m certipose.selftrain.experiment``
output folder, as the experiment makes them, for the scripts beside this one."""

from pathlib import Path
from typing import NamedTuple

import torch

from certipose import Engine, bop
from certipose.selftrain import Prepared, default_estimators, prepare, pretrain


class ExperimentData(NamedTuple):
    engine: Engine
    sim: Prepared
    real_obs: bop.Observations  # real-train with its labels, as loaded
    labelled: Prepared
    unlabelled: Prepared
    test: Prepared
    base: list  # the sim-only estimators (40 epochs of pre-training)


def load_experiment(data: Path, obj: int, seed: int) -> ExperimentData:
    """``data`` is the experiment's ``OUT/data`` (its ``sim`` and ``real``): the engine on its
    models, sim (perfect masks, labelled), real-train with and without labels and real-test
    (detected masks), at the experiment's 2000 points per observation, and the estimators
    pre-trained on sim as the experiment does (same seed)."""
    engine = Engine(data / "sim" / "models", backend="cpu")

    def load(d: Path, split: str, masks: str, gt: bool):
        return bop.load_observations(d, split, masks=masks, max_points=2000, seed=seed, obj_ids=[obj], with_gt=gt)

    sim = prepare(load(data / "sim", "train", "mask_visib", True), engine, obj, seed=seed)
    real_obs = load(data / "real", "train", "mask_detected", True)
    labelled = prepare(real_obs, engine, obj, seed=seed)
    unlabelled = prepare(load(data / "real", "train", "mask_detected", False), engine, obj, seed=seed)
    test = prepare(load(data / "real", "test", "mask_detected", True), engine, obj, seed=seed)
    torch.manual_seed(seed)
    base = default_estimators(sim)
    pretrain(base, sim, epochs=40, seed=seed, progress=False)
    return ExperimentData(engine, sim, real_obs, labelled, unlabelled, test, base)
