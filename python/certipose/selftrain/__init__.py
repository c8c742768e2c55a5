"""Ensemble self-training through certipose (docs/ARCHITECTURE.md §14).

A reusable loop — :func:`pretrain` on labelled synthetic data, :func:`self_train` on unlabeled
data with the engine's correct-and-certify loss, :func:`evaluate` on a labelled set — for any K
estimators that map an observation batch to keypoints or to a pose, and two example estimators
(:class:`KeypointNet`, :class:`PoseCNN`). The command line::

    python -m certipose.selftrain --models DATASET/models --sim SIM --real REAL --out OUT

runs it on BOP datasets (data-parallel under ``torchrun --nproc_per_node=N -m
certipose.selftrain …``: :mod:`certipose.selftrain.distributed`); ``python -m
certipose.selftrain.experiment`` regenerates ``docs/SELF_TRAINING.md``. Requires PyTorch.
"""

from .augment import Augment, augment_batch
from .data import Prepared, gt_keypoints, prepare
from .estimators import KeypointNet, PoseCNN, default_estimators, keypoints_of
from .loop import Evaluation, SelfTrainConfig, evaluate, place, pretrain, reproducible, self_train, self_train_batches, supervise

__all__ = [
    "Prepared",
    "prepare",
    "Augment",
    "augment_batch",
    "gt_keypoints",
    "KeypointNet",
    "PoseCNN",
    "default_estimators",
    "keypoints_of",
    "SelfTrainConfig",
    "pretrain",
    "supervise",
    "reproducible",
    "place",
    "self_train",
    "self_train_batches",
    "evaluate",
    "Evaluation",
]
