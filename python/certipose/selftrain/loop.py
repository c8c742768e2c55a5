"""The self-training loop (docs/ARCHITECTURE.md §14): supervised pre-training on labelled (synthetic) data,
then self-training on unlabeled data with the engine's ensemble loss (§12) by SGD, with a log
per iteration, checkpoints and resuming, and the evaluation of estimators and their ensemble.

Estimators are any ``torch.nn.Module`` with ``kind`` = ``"keypoints"`` or ``"pose"`` and
``forward(data, index)`` → (B, N, 3) keypoints or ``(R (B, 3, 3), t (B, 3))`` (camera frame,
mm), in preference order (the ensemble's output is the first certified estimate, docs/ARCHITECTURE.md §7).
Self-training reads only the observations (points, masks, K, obj_ids) of the unlabeled set;
its poses are read by :func:`evaluate` alone.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Dict, Iterable, List, Optional, Sequence

import numpy as np
import torch

from .. import Engine, auc, estimate_depth_noise
from ..bop import Observations
from ..torch import SelfTrainingLoss
from .augment import Augment, augment_batch
from .data import Prepared, gt_keypoints
from .distributed import Distributed
from .estimators import keypoints_of

__all__ = ["SelfTrainConfig", "pretrain", "supervise", "self_train", "self_train_batches", "evaluate", "Progress", "reproducible", "place"]


def reproducible(seed: int = 0, threads: int = 2) -> None:
    """Make the training runs of this process repeatable where torch allows it.

    Seeds torch's global generator (the estimators' initial weights), fixes torch's intra-op
    thread count (its CPU reductions split the work by thread, so 1 and 2 threads give results
    that differ in the last bits and, after a few hundred SGD steps, by about a point of AUC) and
    asks for deterministic algorithms (``warn_only``: an operation without one warns instead of
    failing). The loop's own randomness (batch order, subsamples) is seeded by its ``seed``
    arguments. What still differs, measured: torch chooses its CPU kernels by instruction set
    (``ATEN_CPU_CAPABILITY`` = ``default``, ``avx2``, ``avx512``), so two CPUs with different
    instruction sets give different weights from the same seed and thread count; ``avx2`` and
    ``avx512`` agreed to the printed digit in the runs measured, ``default`` did not.
    """
    if threads < 1:
        raise ValueError(f"threads: must be at least 1, got {threads}")
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True, warn_only=True)


class Progress:
    """A one-line progress bar on stderr (a no-op when ``enabled`` is false)."""

    def __init__(self, total: int, label: str, enabled: bool = True) -> None:
        self.total, self.label, self.enabled = total, label, enabled
        self.start = time.monotonic()

    def update(self, done: int, info: str = "") -> None:
        if not self.enabled:
            return
        width = 24
        filled = int(width * done / max(self.total, 1))
        elapsed = time.monotonic() - self.start
        eta = elapsed / max(done, 1) * (self.total - done)
        sys.stderr.write(
            f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} "
            f"{elapsed:5.0f}s (eta {eta:4.0f}s) {info}   "
        )
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _batches(m: int, batch_size: int, rng: np.random.Generator):
    order = rng.permutation(m)
    for s in range(0, m, batch_size):
        yield torch.from_numpy(order[s : s + batch_size])


NOISE_KEYS = ("depth_noise_a", "depth_noise_b", "depth_noise_c")


def with_estimated_noise(certificate: Optional[dict], obs: Observations, images: int = 8) -> Optional[dict]:
    """``certificate`` with the depth certificate's ``auto`` noise fixed once from ``obs``: the
    noise estimated from up to ``images`` of its distinct depth images, evenly spread, as
    ``depth_noise_a|b|c``. Without it every training step would estimate the noise again from
    its own batch (work repeated per step, and a tolerance that moves from batch to batch).
    Unchanged when the certificate is not the depth kind, sets its noise already, is keyed by
    obj_id, when ``obs`` has no depth, or when the images allow no estimate (the engine then
    falls back to ε·D alone at every call, as it would have)."""
    if (not certificate or certificate.get("kind") != "depth" or any(k in certificate for k in NOISE_KEYS)
            or not obs.depth):
        return certificate
    distinct = list({id(d): (d, k) for d, k in zip(obs.depth, obs.K)}.values())
    n = len(distinct)
    pick = [distinct[i * (n - 1) // (images - 1)] for i in range(images)] if n > images else distinct
    est = estimate_depth_noise([d for d, _ in pick], np.stack([k for _, k in pick]))
    if est["source"] != "auto":
        return certificate
    return {**certificate, "depth_noise_a": est["a"], "depth_noise_b": est["b"], "depth_noise_c": est["c"]}


def check_estimators(estimators: Sequence[torch.nn.Module], where: str) -> None:
    """The estimator contract, checked up front by :func:`supervise`, :func:`pretrain`,
    :func:`self_train` and :func:`evaluate` alike: a non-empty sequence of ``torch.nn.Module``,
    each with ``kind = "keypoints"`` (``forward(data, index)`` returns (B, N, 3) keypoints,
    camera frame, mm) or ``kind = "pose"`` (it returns ``(R (B, 3, 3), t (B, 3))``);
    :func:`self_train_batches` calls the batch form ``forward(batch)`` instead. One
    ``ValueError`` naming the estimator otherwise."""
    if isinstance(estimators, torch.nn.Module) or not hasattr(estimators, "__len__") or len(estimators) == 0:
        raise ValueError(f"{where}: estimators: expected a non-empty list of torch.nn.Module")
    for k, e in enumerate(estimators):
        if not isinstance(e, torch.nn.Module):
            raise ValueError(f"{where}: estimators[{k}]: expected a torch.nn.Module, got {type(e).__name__}")
        kind = getattr(e, "kind", None)
        if kind not in ("keypoints", "pose"):
            raise ValueError(
                f"{where}: estimators[{k}] ({type(e).__name__}): needs an attribute kind = \"keypoints\" or \"pose\" "
                f"(got {kind!r}); forward(data, index) then returns (B, N, 3) keypoints or (R, t)"
            )


def place(estimators: Sequence[torch.nn.Module], device=None, where: str = "device") -> torch.device:
    """The torch device the estimators run on. With ``device`` (``"cuda"``, ``"cuda:1"``,
    ``torch.device``, …) they are moved there; without it, the device their parameters are on
    (the CPU for estimators without parameters), which must be one. :func:`supervise`,
    :func:`pretrain`, :func:`self_train`, :func:`self_train_batches` and :func:`evaluate` put
    the estimators' inputs on it and read their outputs back from it; the engine's arrays cross
    on the host whatever the device (``SelfTrainingLoss`` returns its gradients on the outputs'
    device). ``ValueError`` naming the device when torch cannot use it here."""
    if device is None:
        found = sorted({str(p.device) for e in estimators for p in e.parameters()})
        if len(found) > 1:
            raise ValueError(f"{where}: the estimators are on several devices ({', '.join(found)}); pass device= to put them on one")
        return torch.device(found[0]) if found else torch.device("cpu")
    try:
        d = torch.device(device)
        for e in estimators:
            e.to(d)
        torch.zeros(1, device=d)
    except (RuntimeError, AssertionError, TypeError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{where}: device {str(device)!r} is not usable here ({reason})") from None
    return d


def _supervised_loss(estimator, data: Prepared, index: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    b = torch.from_numpy(data.model_keypoints).to(data.centroids.device)
    kp = keypoints_of(estimator, estimator(data, index), b)
    return ((kp - gt[index]) ** 2).sum(-1).mean() / data.diameter**2


def supervise(
    estimators: Sequence[torch.nn.Module],
    data: Prepared,
    steps: int,
    batch_size: int = 32,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = True,
    label: str = "supervised",
    device=None,
    augment: Optional[dict] = None,
    evaluator: Optional[Callable[[], Dict[str, float]]] = None,
    eval_every: int = 0,
    callback: Optional[Callable[[dict], None]] = None,
) -> List[float]:
    """Trains every estimator on ``data``'s labels for ``steps`` SGD steps (Adam): the mean
    squared keypoint error over D² (a pose estimator's keypoints are R b + t). Returns the mean
    loss per pass over the data. ``device``: see :func:`place`. ``augment``: as
    :class:`SelfTrainConfig`'s, with the labels in place of the pseudo-labels (the same term
    added on changed copies of the batch, seeded by (seed, step)), to compare self-training with
    supervision on equal inputs. Every ``eval_every`` steps (0: never) ``callback`` receives
    ``{"iteration": step, "eval": evaluator()}``, as :func:`self_train`'s rows carry it, so the
    two can be plotted on one axis; the evaluation changes no training state (the estimators
    go back to train mode, the batch order is drawn from its own generator)."""
    check_estimators(estimators, label)
    gt = gt_keypoints(data)
    if gt is None:
        raise ValueError("supervised training needs ground-truth poses (load with with_gt=True)")
    a = None if augment is None else Augment.from_dict(augment)  # refused before any work
    dev = place(estimators, device, "supervise")
    data, gt = data.to(dev), gt.to(dev)
    opts = [torch.optim.Adam(e.parameters(), lr=lr) for e in estimators]
    rng = np.random.default_rng(seed)
    bar = Progress(steps, label, progress)
    history, step = [], 0
    for e in estimators:
        e.train()
    while step < steps:
        losses = []
        for index in _batches(len(data), batch_size, rng):
            index = index.to(dev)
            total = 0.0
            batch = None
            if a is not None:
                batch = augment_batch(data, index.cpu().numpy(), (seed, step, 1), a)
                batch_gt = gt[index]
            for e, opt in zip(estimators, opts):
                loss = _supervised_loss(e, data, index, gt)
                if batch is not None:
                    loss = loss + a.weight * _supervised_loss(e, batch, torch.arange(len(index), device=dev), batch_gt)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach())
            losses.append(total)
            step += 1
            bar.update(step, f"loss {total:.4f}")
            if evaluator is not None and eval_every and step % eval_every == 0:
                row = {"iteration": step, "eval": evaluator()}
                for e in estimators:
                    e.train()
                if callback is not None:
                    callback(row)
            if step >= steps:
                break
        history.append(float(np.mean(losses)))
    return history


def pretrain(estimators, data: Prepared, epochs: int = 30, batch_size: int = 32, lr: float = 1e-3, seed: int = 0, progress: bool = True,
             device=None) -> List[float]:
    """Supervised pre-training on a labelled (synthetic) set: ``epochs`` passes of :func:`supervise`."""
    check_estimators(estimators, "pretrain")
    dev = place(estimators, device, "pretrain")
    steps = epochs * -(-len(data) // batch_size)
    return supervise(estimators, data, steps, batch_size, lr, seed, progress, label="pre-train", device=dev)


@dataclass
class SelfTrainConfig:
    """Settings of :func:`self_train`.

    ``method`` and ``certificate`` are the pair that corrects and certifies every estimate in
    the loss (and in :func:`evaluate` given this config). The default, the multi-start
    corrector with its depth check and the depth certificate (noise estimated from the depth
    images), is the pair docs/SELF_TRAINING.md measures best (ensemble AUC 79.0 against 58.7
    for the paper's robust corrector + certificate, mean over the four bundled objects); it
    needs the observations' depth (``Observations.depth``). ``method="robust",
    certificate={"p_3d": 0.8, "tau_2d": 0.8}`` is the paper's pair. ``method="naive"`` (or,
    with the robust corrector, ``corrector={"max_iterations": 0}``) leaves the estimates
    uncorrected (Δ = 0): the paper's bootstrapping ablation.

    ``pseudo_label`` (ν, default 1) and ``weight`` (λ, default 0) weigh two terms of the loss
    besides the paper's L_self and L_sup (:class:`certipose.torch.SelfTrainingLoss`). ν: every
    estimator pulled toward the ensemble's certified output of each observation (the corrected
    keypoints of its first certified estimate), ν‖ỹ_k − ŷ*‖²/(N·D²); nothing where no estimate
    certifies. λ: the authors' correction term, each estimate pulled toward its *own*
    correction, certified or not, λ‖Δ_k‖²/(N·D²). On the L bracket the pseudo-label term without
    the correction term closes most of the gap to supervision, and supervision on the certified
    pseudo-labels reaches supervision on the true labels of the same observations
    (docs/SELF_TRAINING.md, "The pseudo-label term"); ``pseudo_label=0, weight=1`` is the
    authors' loss.

    ``augment`` (default ``None``: off; ``{}``: on, with the defaults of
    :class:`certipose.selftrain.augment.Augment`): a further term, the estimators' outputs on
    changed copies of the batch (cut away, bled onto another observation's points) pulled
    toward the same pseudo-labels (``_distill``). With the correction term it raised the L
    bracket's AUC (docs/SELF_TRAINING.md, "Augmented inputs"); beside the pseudo-label term it
    adds 0.3 points on seed 0's L bracket, within a run's noise, at 1.5× the time. :func:`self_train` only: :func:`self_train_batches` does not use it
    (the batches are the user's; augment them in the data pipeline).

    ``pseudo_label_pick`` (default ``"scored"``): which certified estimate of an observation is
    its pseudo-label: the one whose certificate agrees best (``frac3d · ratio2d``, the rule of
    ``auc_ensemble_scored``), or ``"first"``, the first in preference order (the paper's
    ensemble). On the box the first is often PoseCNN's wrong pose, which the certificate passes;
    over the four objects the scored pick raised the self-trained AUC by 0.4 and 0.5 points
    (docs/SELF_TRAINING.md, "A teacher refreshed every R iterations, and the scored
    pseudo-label").

    ``refresh_every`` (default 0: the paper's online loop, each batch corrected and certified as
    the estimators are at that step): with R > 0, the pseudo-labels come from a *teacher*, the
    estimators as they were at the last refresh. Every R iterations (from the first) every
    estimator runs on the whole unlabeled set, is corrected and certified as the loss would,
    and each observation with a certified estimate gets the corrected keypoints of the one
    ``pseudo_label_pick`` takes as its label; the next R iterations draw their
    batches from those observations and train every estimator on the labels alone,
    ν‖ỹ_k − ŷ*‖²/(N·D²) (ν = ``pseudo_label``, which must be > 0; ``weight`` and ``augment``
    must be off). The online loop trains each estimator toward labels that move with it; where
    the certificate cannot see an error (the mug turned about its axis) the estimators drift
    with their own labels, which a fixed teacher prevents (docs/SELF_TRAINING.md, "A teacher
    refreshed every R iterations"). :func:`self_train` only, in one process.

    ``turns`` (default 0.03; 0: off): with ``method="multistart"``, its near-symmetric turns
    (``MultistartParams.turns``, a fraction of D), in the loss's corrections, the teacher's and
    :func:`evaluate`'s: a result whose model a turn about its own axes moves by at most this
    much (ADD-S; the mug about its axis) is corrected again from each such turn and the one the
    depth certificate agrees with best is kept. Sim-trained estimators confuse such turns and
    the online loop trains them on their own; with the turns the mug's self-trained AUC rose
    from 78.3 to 83.7 on seed 0 (its gap to supervision −5.1 → −1.4; docs/SELF_TRAINING.md,
    "Near-symmetric turns"). The engine's
    own multistart leaves them off (they cost several corrections per result).

    ``sim_replay`` (μ, default 0: off): every iteration also trains each estimator on a batch
    of the *labelled* set passed to :func:`self_train` as ``labelled`` (the synthetic set it was
    pre-trained on), μ times :func:`supervise`'s loss (the mean squared keypoint error over D²,
    the scale of the pseudo-label term), so that self-training on the real set keeps what the
    synthetic labels taught. The batch is seeded by (seed, iteration, 2), so a resumed run
    draws the same. :func:`self_train`'s online loop only, in one process. On the L bracket
    (μ = 1, three seeds, two settings) it lowered the self-trained AUC on five of six runs
    (docs/SELF_TRAINING.md, "Replaying the synthetic set"), hence off.

    ``iterations`` (default 800): self-training keeps gaining after supervision has levelled
    off, as observations certify only once the estimators have improved. On a set certipose did
    not make (docs/SELF_TRAINING.md, "On a set certipose did not make"), at this learning rate,
    300 iterations left the ensemble 0.2, 1.7 and 11.6 points of AUC below supervision with
    the same steps; 800 put it 1.5 and 8.2 above and level.
    """

    iterations: int = 800
    batch_size: int = 20
    lr: float = 1e-4
    rule: str = "straight_through"
    weight: float = 0.0
    corrector: Optional[dict] = None
    certificate: Optional[dict] = field(default_factory=lambda: {"kind": "depth"})
    method: str = "multistart"
    checkpoint_every: int = 50
    eval_every: int = 0
    seed: int = 0
    augment: Optional[dict] = None
    pseudo_label: float = 1.0
    refresh_every: int = 0
    pseudo_label_pick: str = "scored"
    turns: float = 0.03
    sim_replay: float = 0.0


def _number_arg(text: str, ok: Callable[[float], bool], allowed: str) -> float:
    """``text`` as a float that ``ok`` accepts, else an ``argparse`` usage error naming ``allowed``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"{text} is out of range (allowed: {allowed})")
    return value


def weight_arg(text: str) -> float:
    """A command line's ``--weight`` or ``--pseudo-label``: a finite number ≥ 0 (an ``argparse``
    type, so a bad value is a usage error before any work)."""
    return _number_arg(text, lambda v: v >= 0, "finite, >= 0")


def fraction_arg(text: str) -> float:
    """A command line's ``--turns``: a number in [0, 1) (an ``argparse`` type)."""
    return _number_arg(text, lambda v: 0 <= v < 1, "in [0, 1), a fraction of D; 0: off")


def count_arg(text: str) -> int:
    """A command line's ``--refresh-every``: an integer ≥ 0 (an ``argparse`` type)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} is out of range (allowed: an integer >= 0)")
    return value


def add_label_args(p: argparse.ArgumentParser) -> None:
    """The command lines' ``--refresh-every``, ``--pseudo-label-pick`` and ``--turns``
    (:class:`SelfTrainConfig`'s ``refresh_every``, ``pseudo_label_pick`` and ``turns``; one
    definition for both CLIs)."""
    p.add_argument("--refresh-every", type=count_arg, default=0, metavar="R",
                   help="pseudo-labels from a teacher refreshed every R iterations: the whole unlabeled set corrected and certified "
                        "by the estimators as they are, the certified outputs trained toward (SelfTrainConfig.refresh_every; "
                        "default 0: the online loop)")
    p.add_argument("--pseudo-label-pick", choices=["first", "scored"], default="scored",
                   help="which certified estimate labels an observation: the one whose certificate agrees best (frac3d·ratio2d; "
                        "default) or the first in preference order (the paper's ensemble)")
    p.add_argument("--turns", type=fraction_arg, default=0.03, metavar="F",
                   help="multistart's near-symmetric turns: results corrected again from each turn about the model's axes whose "
                        "ADD-S is at most F·D, the best-agreeing kept (SelfTrainConfig.turns; default 0.03; 0: off)")


def _save(path: Path, state: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def self_train(
    engine: Engine,
    estimators: Sequence[torch.nn.Module],
    data: Prepared,
    config: SelfTrainConfig,
    out: Optional[Path] = None,
    resume: bool = False,
    evaluator: Optional[Callable[[], Dict[str, float]]] = None,
    progress: bool = True,
    callback: Optional[Callable[[dict], None]] = None,
    device=None,
    distributed: Optional[Distributed] = None,
    labelled: Optional[Prepared] = None,
) -> List[dict]:
    """Self-trains ``estimators`` on the unlabeled ``data`` with the engine's loss.

    Per iteration: a batch of ``config.batch_size`` observations (seeded by (seed, iteration),
    so a resumed run draws the same batches), every estimator's output, the engine's training
    step through :class:`certipose.torch.SelfTrainingLoss` (plus, with ``config.augment``, the
    augmented-input term toward the certified estimates), one Adam step per estimator. The log
    (returned, and appended to ``out/log.jsonl``) has per iteration the loss, the certified
    fraction of each estimator and of the ensemble (any certified), and, every
    ``config.eval_every`` iterations, ``evaluator()``'s metrics. Every
    ``config.checkpoint_every`` iterations ``out/checkpoint.pt`` holds the estimators, the
    optimizers, the iteration, the log and the config; ``resume=True`` continues from it and
    refuses (``ValueError`` naming them) settings that differ from the checkpoint's, other than
    ``iterations``, ``checkpoint_every`` and ``eval_every``; without ``resume`` a checkpoint
    left in ``out`` by an earlier run is removed first. ``callback(row)``, when given, gets each
    iteration's log row (for logging to TensorBoard, wandb, …). ``device``: see :func:`place`
    (a checkpoint written on one device resumes on another).

    ``distributed`` (:func:`certipose.selftrain.distributed.init` under torchrun; without it,
    or with one process, the loop is the single-process one): every rank draws the same global
    batch and handles its share of it; the gradients and the logged statistics are summed over
    the ranks and divided by the global batch size, so the log and the weights are those of one
    process with the same batch (within float rounding: the float64 loss is not rounded to the
    outputs' dtype). Rank 0 alone writes ``out`` (checkpoint, log), reads the checkpoint to
    resume (then broadcasts it), calls ``evaluator`` and shows progress; every rank returns the
    log and calls ``callback``. Every rank starts from rank 0's weights.

    ``labelled``: the labelled (synthetic) set that ``config.sim_replay`` > 0 trains on beside
    the unlabeled one (required then, and it must carry its poses).
    """
    dist = distributed if distributed is not None and distributed.enabled else None
    _check_teacher(config, "self_train")
    if config.sim_replay and (config.refresh_every or dist is not None):
        raise ValueError("self_train: sim_replay > 0 runs in the online loop in one process (not with refresh_every or distributed)")
    replay = _replay_setup(config, labelled, estimators, device)
    if config.refresh_every:
        if dist is not None:
            raise ValueError("self_train: refresh_every > 0 runs in one process (its teacher pass is not sharded)")
        return _self_train_teacher(engine, estimators, data, config, out, resume, evaluator, progress, callback, device)
    if dist is not None:
        return _self_train_distributed(engine, estimators, data, config, out, resume, evaluator, progress, callback, device, dist)
    dev, data, loss_fn = _self_train_setup(engine, estimators, data, config, device)
    opts, ckpt, start, log, _, logf = _open_run(out, resume, config, estimators, dev)
    obs = data.obs
    bar = Progress(config.iterations, "self-train", progress)
    try:
        for it in range(start, config.iterations):
            rng = np.random.default_rng([config.seed, it])
            index = rng.choice(len(data), min(config.batch_size, len(data)), replace=False)
            idx = torch.from_numpy(index).to(dev)
            for e in estimators:
                e.train()
            outputs = [e(data, idx) for e in estimators]
            loss = loss_fn(
                [obs.points[i] for i in index],
                [obs.masks[i] for i in index],
                obs.K[index],
                obs.obj_ids[index],
                outputs,
                depth=[obs.depth[i] for i in index] if obs.depth else None,
            )
            if config.augment is not None:
                loss = loss + _distill(estimators, data, index, loss_fn.last, dev, config, it) / len(index)
            if replay is not None:
                loss = loss + _replay(estimators, replay, config, it)
            row = _step(loss, opts, loss_fn, it)
            _record(row, it, config, evaluator, log, callback, logf, ckpt, estimators, opts)
            cert = "/".join(f"{c:.0%}" for c in row["certified"])
            bar.update(it + 1, f"loss {row['loss']:.4f} certified {cert}")
    finally:
        if logf:
            logf.close()
    return log


def _open_run(out: Optional[Path], resume: bool, config: SelfTrainConfig, estimators, dev) -> tuple:
    """A one-process run's optimisers, output folder and checkpoint: with ``resume`` the
    checkpoint's weights and optimiser states loaded (refused when missing or written with other
    settings), else an earlier run's checkpoint removed. Returns the Adam optimisers, the
    checkpoint path (None without ``out``), the iteration to start from, the log so far, the
    loaded state (None without ``resume``) and ``out/log.jsonl`` open with the log so far in it
    (None without ``out``)."""
    opts = [torch.optim.Adam(e.parameters(), lr=config.lr) for e in estimators]
    ckpt = None if out is None else Path(out) / "checkpoint.pt"
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    start, log, state = 0, [], None
    if resume:
        if ckpt is None or not ckpt.exists():
            raise ValueError(f"resume: no checkpoint at {ckpt}")
        state = torch.load(ckpt, weights_only=False, map_location=dev)
        start, log = _restore(state, ckpt, config, estimators, opts)
    elif ckpt is not None and ckpt.exists():
        ckpt.unlink()  # an earlier run's: a later resume must not continue it
    logf = None if out is None else open(Path(out) / "log.jsonl", "w")
    if logf:
        logf.writelines(json.dumps(row) + "\n" for row in log)
    return opts, ckpt, start, log, state, logf


def _record(row: dict, it: int, config: SelfTrainConfig, evaluator, log: List[dict], callback, logf, ckpt: Optional[Path],
            estimators, opts, extra: Optional[dict] = None) -> None:
    """Iteration ``it``'s bookkeeping in one process: the evaluation every ``eval_every``, the
    row appended to ``log``, given to ``callback`` and written to ``logf``, and the checkpoint
    every ``checkpoint_every`` (with ``extra``'s entries)."""
    if evaluator is not None and config.eval_every and (it + 1) % config.eval_every == 0:
        row["eval"] = evaluator()
    log.append(row)
    if callback is not None:
        callback(row)
    if logf:
        logf.write(json.dumps(row) + "\n")
        logf.flush()
    if ckpt is not None and config.checkpoint_every and (it + 1) % config.checkpoint_every == 0:
        state = {
            "iteration": it + 1,
            "estimators": [e.state_dict() for e in estimators],
            "optimizers": [o.state_dict() for o in opts],
            "log": log,
            "config": asdict(config),
        }
        _save(ckpt, {**state, **(extra or {})})


def _check_teacher(config: SelfTrainConfig, where: str) -> None:
    """``refresh_every``'s range and the settings it excludes, refused before any work."""
    r = config.refresh_every
    if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
        raise ValueError(f"{where}: refresh_every: {r!r} is out of range (allowed: an integer >= 0)")
    if r and not config.pseudo_label > 0:
        raise ValueError(f"{where}: refresh_every > 0 trains on the teacher's pseudo-labels alone: pseudo_label must be > 0")
    if r and (config.weight or config.augment is not None):
        raise ValueError(f"{where}: refresh_every > 0 trains on the teacher's pseudo-labels alone: weight must be 0 and augment None")


def _teacher_pass(engine, estimators, data: Prepared, loss_fn: SelfTrainingLoss, dev, pick: str) -> tuple:
    """The teacher's labels: every estimator as it is now on every observation of ``data``,
    corrected and certified with ``loss_fn``'s method, corrector and certificate. Returns per
    observation the corrected keypoints of the certified estimate ``pick`` takes (the first
    estimator's where none is certified; (M, N, 3) float32) and the certificates (K, M) bool."""
    runs = _correct_and_certify(engine, estimators, data, loss_fn.method, loss_fn.corrector, loss_fn.certificate, dev,
                                turns=loss_fn.turns)
    oc = np.stack([np.asarray(cert["oc"], bool) for _, _, _, cert in runs])
    corrected = np.stack([np.asarray(corr["keypoints"], np.float32) for _, _, corr, _ in runs])
    score = _scores([c for _, _, _, c in runs], pick)
    return corrected[certified_pick(oc, score), np.arange(len(data))], oc


def _scores(certificates: Sequence[dict], pick: str) -> Optional[np.ndarray]:
    """The scores ``certified_pick`` ranks by under ``pick``: none for ``"first"``, the
    certificates' agreement ``frac3d · ratio2d`` (float64, as the engine's step) for ``"scored"``."""
    if pick != "scored":
        return None
    return np.stack([np.asarray(c["frac3d"], np.float64) * np.asarray(c["ratio2d"], np.float64) for c in certificates])


def _self_train_teacher(engine, estimators, data, config, out, resume, evaluator, progress, callback, device) -> List[dict]:
    """:func:`self_train` with ``config.refresh_every`` > 0 (see :class:`SelfTrainConfig`). The
    checkpoint also holds the teacher's labels, so a resumed run trains on the labels it had.
    A run that trained adds to its last row ``certified_after`` and ``certified_ensemble_after``:
    the fractions of the set the trained estimators certify (one more teacher pass); the rows'
    ``certified`` are those of the pass that labelled their batch."""
    dev, data, loss_fn = _self_train_setup(engine, estimators, data, config, device)
    opts, ckpt, start, log, state, logf = _open_run(out, resume, config, estimators, dev)
    labels, oc = (None, None) if state is None else (state["teacher"]["labels"], state["teacher"]["oc"])
    b = torch.from_numpy(data.model_keypoints).to(dev)
    bar = Progress(config.iterations, "self-train", progress)
    try:
        for it in range(start, config.iterations):
            refreshed = it % config.refresh_every == 0
            if refreshed:
                labels, oc = _teacher_pass(engine, estimators, data, loss_fn, dev, config.pseudo_label_pick)
            pool = np.flatnonzero(oc.any(axis=0))
            rng = np.random.default_rng([config.seed, it])
            index = pool[rng.choice(len(pool), min(config.batch_size, len(pool)), replace=False)]
            loss = torch.zeros((), device=dev)
            if len(index):
                idx = torch.from_numpy(index).to(dev)
                target = torch.from_numpy(labels[index]).to(dev)
                for e in estimators:
                    e.train()
                    kp = keypoints_of(e, e(data, idx), b)
                    loss = loss + ((kp - target) ** 2).sum(-1).mean() / data.diameter**2
                loss = config.pseudo_label * loss
                for o in opts:
                    o.zero_grad()
                loss.backward()
                for o in opts:
                    o.step()
            row = {
                "iteration": it + 1,
                "loss": float(loss.detach()),
                "certified": [float(c) for c in oc.mean(axis=1)],
                "certified_ensemble": float(oc.any(axis=0).mean()),
                "pseudo_labels": int(len(pool)),
                "refreshed": bool(refreshed),
            }
            _record(row, it, config, evaluator, log, callback, logf, ckpt, estimators, opts, {"teacher": {"labels": labels, "oc": oc}})
            bar.update(it + 1, f"loss {row['loss']:.4f} labels {len(pool)}")
        if log and start < config.iterations:
            # The trained estimators' own certified fractions on the set, for the last row.
            _, after = _teacher_pass(engine, estimators, data, loss_fn, dev, config.pseudo_label_pick)
            log[-1]["certified_after"] = [float(c) for c in after.mean(axis=1)]
            log[-1]["certified_ensemble_after"] = float(after.any(axis=0).mean())
            if logf:
                logf.seek(0)
                logf.truncate()
                logf.writelines(json.dumps(r) + "\n" for r in log)
    finally:
        if logf:
            logf.close()
    return log


def _replay_setup(config: SelfTrainConfig, labelled: Optional[Prepared], estimators, device) -> Optional[tuple]:
    """``config.sim_replay``'s labelled set and its labels on the estimators' device (None when
    off); refused without a labelled set with poses."""
    if not config.sim_replay:
        return None
    if labelled is None:
        raise ValueError("self_train: sim_replay > 0 needs the labelled set (labelled=)")
    gt = gt_keypoints(labelled)
    if gt is None:
        raise ValueError("self_train: sim_replay > 0 needs labelled observations with poses (load with with_gt=True)")
    dev = place(estimators, device, "self_train")
    return labelled.to(dev), gt.to(dev)


def _replay(estimators, replay: tuple, config: SelfTrainConfig, it: int) -> torch.Tensor:
    """``config.sim_replay`` times the supervised loss of every estimator on a labelled batch
    seeded by (seed, iteration, 2)."""
    data, gt = replay
    rng = np.random.default_rng([config.seed, it, 2])
    index = rng.choice(len(data), min(config.batch_size, len(data)), replace=False)
    idx = torch.from_numpy(index).to(gt.device)
    return config.sim_replay * sum(_supervised_loss(e, data, idx, gt) for e in estimators)


def _step(loss: torch.Tensor, opts: List[torch.optim.Optimizer], loss_fn: SelfTrainingLoss, it: int) -> dict:
    """One optimiser step on ``loss`` and the iteration's log row: the loss, the certified
    fraction of each estimator and of the ensemble (any certified)."""
    for o in opts:
        o.zero_grad()
    loss.backward()
    for o in opts:
        o.step()
    oc = np.stack([np.asarray(s["oc"], bool) for s in loss_fn.last])
    return {
        "iteration": it + 1,
        "loss": float(loss.detach()),
        "certified": [float(x) for x in oc.mean(axis=1)],
        "certified_ensemble": float(oc.any(axis=0).mean()),
    }


def _distill(estimators, data: Prepared, index: np.ndarray, steps: List[dict], dev, config: SelfTrainConfig, it: int) -> torch.Tensor:
    """The augmented-input term of ``config.augment``, summed over the observations ``index``:
    each estimator's output on changed copies of them (seeded by (seed, iteration, observation),
    so a resumed or distributed run draws the same) against the batch's pseudo-label, the first
    certified corrected estimate in preference order (the ensemble's output, from the loss's
    ``steps``), as ‖y − ŷ‖²/(N·D²) averaged over the keypoints; observations without a certified
    estimate add nothing."""
    a = Augment.from_dict(config.augment)
    oc = np.stack([np.asarray(st["oc"], bool) for st in steps])
    rows, first = np.flatnonzero(oc.any(axis=0)), certified_pick(oc, _scores(steps, config.pseudo_label_pick))
    if len(rows) == 0:
        return torch.zeros((), device=dev)
    pseudo = np.stack([np.asarray(steps[first[r]]["keypoints"])[r] for r in rows]).astype(np.float32)
    target = torch.from_numpy(pseudo).to(dev)
    batch = augment_batch(data, np.asarray(index)[rows], (config.seed, it, 1), a)
    b = torch.from_numpy(data.model_keypoints).to(dev)
    idx = torch.arange(len(rows), device=dev)
    total = torch.zeros((), device=dev)
    for e in estimators:
        kp = keypoints_of(e, e(batch, idx), b)
        total = total + ((kp - target) ** 2).sum(-1).mean(-1).sum() / data.diameter**2
    return a.weight * total


def _self_train_setup(engine, estimators, data, config, device, reduction: Optional[str] = None):
    """The estimators checked and placed, the data without its labels on their device, and the
    loss (``reduction="sum"``: each rank sums its share). Self-training must not see labels:
    only the observations go on (the poses are not read)."""
    check_estimators(estimators, "self_train")
    if config.augment is not None:
        Augment.from_dict(config.augment)  # refused before any work
    dev = place(estimators, device, "self_train")
    o = data.obs
    unlabeled = Observations(points=o.points, masks=o.masks, K=o.K, obj_ids=o.obj_ids, keys=o.keys, skipped=o.skipped, depth=o.depth)
    data = Prepared(**{**data.__dict__, "obs": unlabeled}).to(dev)
    extra = {} if reduction is None else {"reduction": reduction}
    loss_fn = SelfTrainingLoss(
        engine,
        rule=config.rule,
        weight=config.weight,
        pseudo_label=config.pseudo_label,
        pseudo_label_pick=config.pseudo_label_pick,
        turns=config.turns,
        corrector=config.corrector,
        certificate=with_estimated_noise(config.certificate, unlabeled),
        method=config.method,
        **extra,
    )
    return dev, data, loss_fn


def _restore(state, ckpt, config, estimators, opts):
    """Loads a checkpoint's weights and optimiser states after checking that it was written
    with these settings and estimators; returns its iteration and log."""
    changed = _changed_settings(state.get("config"), asdict(config))
    if changed:
        raise ValueError(f"resume: {ckpt} was written with other settings ({changed}); "
                         "resume with the same settings, or start again without resume")
    if len(state["estimators"]) != len(estimators):
        raise ValueError(f"{ckpt}: estimators: checkpoint has {len(state['estimators'])}, {len(estimators)} given")
    for e, sd in zip(estimators, state["estimators"]):
        e.load_state_dict(sd)
    for opt, sd in zip(opts, state["optimizers"]):
        opt.load_state_dict(sd)
    return state["iteration"], state["log"]

def _self_train_distributed(engine, estimators, data, config, out, resume, evaluator, progress, callback, device,
                            dist: Distributed) -> List[dict]:
    """:func:`self_train` on ``dist.world_size`` > 1 ranks (see its ``distributed``)."""
    # Each rank sums its share; the sum is divided by the global batch size below.
    dev, data, loss_fn = _self_train_setup(engine, estimators, data, config, device, reduction="sum")
    opts = [torch.optim.Adam(e.parameters(), lr=config.lr) for e in estimators]
    log: List[dict] = []
    start = 0
    main = dist.is_main
    ckpt = None if out is None else Path(out) / "checkpoint.pt"
    if out is not None and main:
        Path(out).mkdir(parents=True, exist_ok=True)
    if resume:
        state = None
        if main and ckpt is not None and ckpt.exists():
            state = torch.load(ckpt, weights_only=False, map_location="cpu")
        state = dist.broadcast_object(state)  # every rank raises alike below
        if state is None:
            raise ValueError(f"resume: no checkpoint at {ckpt}")
        start, log = _restore(state, ckpt, config, estimators, opts)
    elif main and ckpt is not None and ckpt.exists():
        ckpt.unlink()  # an earlier run's: a later resume must not continue it
    dist.broadcast_modules(estimators)  # every rank starts from rank 0's weights
    dist.barrier()
    obs = data.obs
    k = len(estimators)
    bar = Progress(config.iterations, "self-train", progress and main)
    logf = open(Path(out) / "log.jsonl", "w") if out is not None and main else None
    try:
        for row in log:
            if logf:
                logf.write(json.dumps(row) + "\n")
        for it in range(start, config.iterations):
            # The global batch, drawn as in one process; this rank's share of it.
            rng = np.random.default_rng([config.seed, it])
            index = rng.choice(len(data), min(config.batch_size, len(data)), replace=False)
            local = dist.shard(index)
            for e in estimators:
                e.train()
            for opt in opts:
                opt.zero_grad()
            stats = np.zeros(2 + k)  # loss sum, ensemble certified count, per-estimator certified counts
            if len(local):
                idx = torch.from_numpy(local).to(dev)
                outputs = [e(data, idx) for e in estimators]
                loss = loss_fn(
                    [obs.points[i] for i in local],
                    [obs.masks[i] for i in local],
                    obs.K[local],
                    obs.obj_ids[local],
                    outputs,
                    depth=[obs.depth[i] for i in local] if obs.depth else None,
                )
                extra = torch.zeros(())
                if config.augment is not None:
                    extra = _distill(estimators, data, local, loss_fn.last, dev, config, it)
                    loss = loss + extra
                (loss * (1.0 / len(index))).backward()
                oc = np.stack([np.asarray(s["oc"], bool) for s in loss_fn.last])
                stats[0] = sum(float(np.sum(s["loss"], dtype=np.float64)) for s in loss_fn.last) + float(extra.detach())
                stats[1] = oc.any(axis=0).sum()
                stats[2:] = oc.sum(axis=1)
            dist.all_reduce_gradients(estimators)
            for opt in opts:
                opt.step()
            total = dist.all_reduce_sum(stats)
            b = len(index)
            row = {
                "iteration": it + 1,
                "loss": float(total[0] / b),
                "certified": [float(c / b) for c in total[2:]],
                "certified_ensemble": float(total[1] / b),
            }
            # Rank 0 alone evaluates, writes the log and saves; every rank logs and calls back.
            _record(row, it, config, evaluator if main else None, log, callback, logf, ckpt if main else None, estimators, opts)
            if ckpt is not None and config.checkpoint_every and (it + 1) % config.checkpoint_every == 0:
                dist.barrier()
            cert = "/".join(f"{c:.0%}" for c in row["certified"])
            bar.update(it + 1, f"loss {row['loss']:.4f} certified {cert}")
    finally:
        if logf:
            logf.close()
    dist.barrier()
    return log


BATCH_KEYS = ("points", "masks", "K", "obj_ids")


def self_train_batches(
    engine: Engine,
    estimators: Sequence[torch.nn.Module],
    batches: Iterable[dict],
    config: SelfTrainConfig,
    callback: Optional[Callable[[dict], None]] = None,
    progress: bool = True,
    device=None,
) -> List[dict]:
    """Self-trains ``estimators`` on the user's own data pipeline: any iterable of batches
    (e.g. a ``torch.utils.data.DataLoader`` with a collate function that keeps lists), up to
    ``config.iterations`` of them. A batch is a dict with ``points`` (B arrays (n_i, 3), mm),
    ``masks`` (B (H, W) bool), ``K`` ((3, 3) or (B, 3, 3)), ``obj_ids`` (B,), optionally
    ``depth`` (B (H, W), mm; needed by the depth certificate and multistart's check), plus
    whatever the estimators read: each is called as ``estimator(batch)`` (the batch form of
    the contract) and returns (B, N, 3) keypoints, a list of B (N_i, 3) keypoint tensors for a
    batch mixing objects, or ``(R, t)``. Corrector, certificate, rule, the loss's weights
    (``weight``, ``pseudo_label``) and lr come from ``config``; the log rows (and ``callback``) are those of :func:`self_train`. There is no
    checkpoint or resume here: an arbitrary iterable cannot be replayed; checkpoint the
    estimators from ``callback`` if needed. With the depth certificate and ``auto`` noise the
    noise is fixed from the first batch's depth images. ``device``: see :func:`place`; the
    batch's tensors (and lists of tensors) are moved there before the estimators see them.
    ``config.augment`` is not used: it changes :class:`Prepared` observations, and these
    batches are the user's (augment them in the data pipeline).
    """
    check_estimators(estimators, "self_train_batches")
    _check_teacher(config, "self_train_batches")
    if config.refresh_every:
        raise ValueError("self_train_batches: refresh_every > 0 needs the whole unlabeled set for its teacher pass (self_train); "
                         "an iterable of batches is the online loop")
    dev = place(estimators, device, "self_train_batches")
    opts = [torch.optim.Adam(e.parameters(), lr=config.lr) for e in estimators]
    loss_fn: Optional[SelfTrainingLoss] = None
    log: List[dict] = []
    bar = Progress(config.iterations, "self-train", progress)
    for it, batch in enumerate(batches):
        if it == config.iterations:
            break
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batches[{it}]: missing {', '.join(missing)} (a batch needs {', '.join(BATCH_KEYS)}, optionally depth)")
        depth = batch.get("depth")
        if loss_fn is None:
            certificate = config.certificate
            if depth is not None:
                obs = Observations(points=list(batch["points"]), masks=list(batch["masks"]), K=np.asarray(batch["K"]),
                                   obj_ids=np.asarray(batch["obj_ids"]), keys=[], skipped=[], depth=list(depth))
                if obs.K.ndim == 2:
                    obs.K = np.repeat(obs.K[None], len(obs.points), axis=0)
                certificate = with_estimated_noise(certificate, obs)
            loss_fn = SelfTrainingLoss(engine, rule=config.rule, weight=config.weight, pseudo_label=config.pseudo_label,
                                       pseudo_label_pick=config.pseudo_label_pick, corrector=config.corrector,
                                       certificate=certificate, method=config.method)
        for e in estimators:
            e.train()
        on_device = {k: _to_device(v, dev) for k, v in batch.items()}
        outputs = [e(on_device) for e in estimators]
        loss = loss_fn(batch["points"], batch["masks"], batch["K"], batch["obj_ids"], outputs, depth=depth)
        row = _step(loss, opts, loss_fn, it)
        log.append(row)
        if callback is not None:
            callback(row)
        bar.update(it + 1, f"loss {row['loss']:.4f}")
    return log


def _to_device(x, dev: torch.device):
    """A batch value with its tensors on ``dev`` (lists and tuples element-wise; others as they are)."""
    if isinstance(x, torch.Tensor):
        return x.to(dev)
    if isinstance(x, (list, tuple)) and any(isinstance(v, torch.Tensor) for v in x):
        return type(x)(_to_device(v, dev) for v in x)
    return x


# Settings a resumed run may change: how long it runs and how often it saves or evaluates.
_RESUMABLE = ("iterations", "checkpoint_every", "eval_every")


# Settings added after checkpoints were written, and what a checkpoint without one ran with.
_ADDED = {"pseudo_label": 0.0, "refresh_every": 0, "pseudo_label_pick": "first", "turns": 0.0, "sim_replay": 0.0}


def _changed_settings(saved: Optional[dict], now: dict) -> str:
    """The settings that differ between a checkpoint's config and this run's, as
    ``"lr 0.001 -> 0.0003, method 'robust' -> 'multistart'"`` ("" when none). A setting the
    checkpoint predates counts as what it ran with (``_ADDED``)."""
    if saved is None:
        return ""
    keys = sorted((set(saved) | set(now)) - set(_RESUMABLE))
    was = lambda k: saved.get(k, _ADDED.get(k))
    return ", ".join(f"{k} {was(k)!r} -> {now.get(k)!r}" for k in keys if was(k) != now.get(k))


def certified_pick(oc: np.ndarray, score: Optional[np.ndarray] = None) -> np.ndarray:
    """Per observation (columns of the K × M ``oc``), the certified estimator with the highest
    ``score``, the first in preference order among equal ones (without scores: the first
    certified, the paper's ensemble), else estimator 0."""
    key = np.where(oc, 1.0 if score is None else score, -np.inf)
    return np.where(oc.any(axis=0), key.argmax(axis=0), 0)


@dataclass
class Evaluation:
    """Per-observation results on a labelled set (M observations, K estimators).

    ``adds_raw[k]``, ``adds[k]`` (mm): ADD-S of estimator k's raw and corrected pose; ``oc[k]``
    its certificate; ``adds_ensemble``, ``oc_ensemble``: the ensemble's output (first certified
    estimate in preference order, else the first estimator's corrected one) and whether it is
    certified; ``diameter`` D. ``score[k]`` (optional): the certificate's agreement,
    ``frac3d · ratio2d``, of estimator k's corrected pose; with it the summary also reports the
    ensemble that takes, among the certified estimates, the one with the highest score
    (``*_ensemble_scored``; ties to preference order) — a rule beyond the paper, which names
    none for several certified outputs.
    """

    adds_raw: np.ndarray
    adds: np.ndarray
    oc: np.ndarray
    adds_ensemble: np.ndarray
    oc_ensemble: np.ndarray
    diameter: float
    score: Optional[np.ndarray] = None

    def scored_pick(self) -> np.ndarray:
        """Per observation, the certified estimator with the highest ``score`` (the first in
        preference order among equal scores), else estimator 0."""
        if self.score is None:
            raise ValueError("this evaluation has no certificate scores")
        return certified_pick(self.oc, self.score)

    def summary(self) -> Dict[str, float]:
        """AUC@0.1·D (VOCap) in %, certified fractions in %, accuracy@0.05·D in %."""
        thr = 0.1 * self.diameter
        s: Dict[str, float] = {}
        for k in range(len(self.adds)):
            s[f"auc_raw_{k}"] = 100 * auc(self.adds_raw[k], thr)
            s[f"auc_{k}"] = 100 * auc(self.adds[k], thr)
            s[f"certified_{k}"] = 100 * float(self.oc[k].mean())
            s[f"auc_certified_{k}"] = 100 * auc(self.adds[k][self.oc[k]], thr) if self.oc[k].any() else float("nan")
        s["auc_ensemble"] = 100 * auc(self.adds_ensemble, thr)
        s["certified_ensemble"] = 100 * float(self.oc_ensemble.mean())
        s["auc_certified_ensemble"] = 100 * auc(self.adds_ensemble[self.oc_ensemble], thr) if self.oc_ensemble.any() else float("nan")
        s["acc_ensemble"] = 100 * float((self.adds_ensemble < 0.05 * self.diameter).mean())
        if self.score is not None:
            scored = self.adds[self.scored_pick(), np.arange(self.adds.shape[1])]
            s["auc_ensemble_scored"] = 100 * auc(scored, thr)
            s["acc_ensemble_scored"] = 100 * float((scored < 0.05 * self.diameter).mean())
        return s


def evaluate(
    engine: Engine,
    estimators: Sequence[torch.nn.Module],
    data: Prepared,
    corrector: Optional[dict] = None,
    certificate: Optional[dict] = None,
    chunk: int = 256,
    config: Optional[SelfTrainConfig] = None,
    device=None,
) -> Evaluation:
    """Raw and corrected ADD-S and certificates of every estimator and of the ensemble, corrected
    and certified as the self-training run ``config`` does (its method, corrector and certificate;
    without it: ``corrector``, ``certificate`` and the robust corrector). ``device``: see
    :func:`place`."""
    check_estimators(estimators, "evaluate")
    dev = place(estimators, device, "evaluate")
    data = data.to(dev)
    method, turns = "robust", 0.0
    if config is not None:
        corrector, certificate, method, turns = config.corrector, config.certificate, config.method, config.turns
    obs = data.obs
    if obs.gt_R is None:
        raise ValueError("evaluation needs ground-truth poses (load with with_gt=True)")
    certificate = with_estimated_noise(certificate, obs)
    adds_raw, adds, certs = [], [], []
    for kp, raw, corr, cert in _correct_and_certify(engine, estimators, data, method, corrector, certificate, dev, chunk, turns):
        if raw is None:
            naive = engine.correct(obs.points, kp, obs.obj_ids, method="naive")
            raw = naive["R"], naive["t"]
        adds_raw.append(engine.adds(raw[0], raw[1], obs.gt_R, obs.gt_t, obs.obj_ids))
        adds.append(engine.adds(corr["R"], corr["t"], obs.gt_R, obs.gt_t, obs.obj_ids))
        certs.append(cert)
    adds_raw, adds = np.stack(adds_raw), np.stack(adds)
    oc = np.stack([np.asarray(c["oc"], bool) for c in certs])
    pick, cols = certified_pick(oc), np.arange(len(data))
    return Evaluation(adds_raw, adds, oc, adds[pick, cols], oc[pick, cols], data.diameter, _scores(certs, "scored"))


def _correct_and_certify(engine, estimators, data: Prepared, method: str, corrector, certificate, dev, chunk: int = 256,
                         turns: float = 0.0) -> list:
    """Every estimator (eval mode, no gradient) on every observation of ``data`` (on ``dev``),
    corrected with ``method`` (multistart with its depth check where the observations have
    depth, and its near-symmetric ``turns``) and certified with ``certificate`` (already with its noise). Per estimator: its
    keypoints (M, N, 3), its raw pose ``(R, t)`` for a pose estimator (else None), and the
    engine's ``correct`` and ``certify`` results."""
    obs = data.obs
    m = len(data)
    b = torch.from_numpy(data.model_keypoints).to(dev)
    depth = obs.depth if obs.depth else None
    uses_depth = bool(certificate) and certificate.get("kind") == "depth"
    runs = []
    for e in estimators:
        e.eval()
        kps, rs, ts = [], [], []
        with torch.no_grad():
            for s in range(0, m, chunk):
                idx = torch.arange(s, min(m, s + chunk), device=dev)
                out = e(data, idx)
                kps.append(keypoints_of(e, out, b).cpu().numpy())
                if e.kind == "pose":
                    rs.append(out[0].cpu().numpy())
                    ts.append(out[1].cpu().numpy())
        kp = np.concatenate(kps)
        raw = (np.concatenate(rs), np.concatenate(ts)) if e.kind == "pose" else None
        if method == "multistart" and depth is not None:
            corr = engine.correct(obs.points, kp, obs.obj_ids, method=method, params=corrector, masks=obs.masks, K=obs.K, depth=depth,
                                  certificate=certificate, multistart={"turns": turns})
        elif method in ("naive", "icp"):
            corr = engine.correct(obs.points, kp, obs.obj_ids, method=method)
        else:
            corr = engine.correct(obs.points, kp, obs.obj_ids, method=method, params=corrector)
        cert = engine.certify(
            corr["R"], corr["t"], obs.points, obs.masks, obs.K, obs.obj_ids, params=certificate, depth=depth if uses_depth else None
        )
        runs.append((kp, raw, corr, cert))
    return runs
