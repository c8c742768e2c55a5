"""Self-training under ``torch.distributed``: ``torchrun --nproc_per_node=N -m certipose.selftrain …``.

Data parallel over one global batch. Every rank draws the same global batch of
``batch_size`` observations (the same RNG, seeded by (seed, iteration), as a single process),
takes its contiguous share of it (:meth:`Distributed.shard`: ``np.array_split``, so the first
``batch_size % N`` ranks get one observation more; a rank may get none when ``batch_size < N``),
runs the estimators and the engine's correction and certification on that share, and
back-propagates its *sum* of losses divided by the *global* batch size. The gradients are then
summed over the ranks (:meth:`Distributed.all_reduce_gradients`, one all-reduce per parameter
dtype, by SUM), so every rank holds the gradient of the global-batch mean — the one a single
process computes — and takes the same Adam step. The logged loss and certified fractions are
reduced the same way (sums over the ranks divided by the global batch size).

What stays on rank 0: pre-training (others wait and then receive its weights,
:meth:`Distributed.broadcast_modules`), evaluation (``--eval``), the progress bars, and every
file (``pretrained.pt``, ``checkpoint.pt``, ``log.jsonl``, ``final.pt``, ``eval.json``). A
checkpoint holds no world-size-specific state (the weights, Adam's state, the iteration, the
log, the config; the batch RNG is rebuilt from (seed, iteration)), so a run resumes on any N:
rank 0 reads it and broadcasts it.

Not launched by torchrun (``WORLD_SIZE`` unset or 1) nothing here does anything and the loop
runs exactly as it does in one process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

__all__ = ["Distributed", "init", "launched"]


def launched() -> bool:
    """Whether this process was started by torchrun (or Slurm + torchrun) with more than one
    process in all: ``WORLD_SIZE`` > 1."""
    return int(os.environ.get("WORLD_SIZE", "1") or "1") > 1


@dataclass(frozen=True)
class Distributed:
    """This process's place in the job (rank 0 of 1 outside torchrun), and the few collectives
    the self-training loop needs; every method is a no-op (or the identity) in one process."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: Optional[str] = None

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def _device(self) -> torch.device:
        """Where the tensors of a collective live: the current CUDA device for nccl, else the CPU."""
        if self.backend == "nccl":
            return torch.device("cuda", torch.cuda.current_device())
        return torch.device("cpu")

    def shard(self, index: np.ndarray) -> np.ndarray:
        """This rank's contiguous share of a global batch ``index`` (every rank has the same one)."""
        if not self.enabled:
            return index
        return np.array_split(np.asarray(index), self.world_size)[self.rank]

    def barrier(self) -> None:
        if self.enabled:
            torch.distributed.barrier()

    def broadcast_object(self, obj: Any, src: int = 0) -> Any:
        """``obj`` as rank ``src`` has it (pickled; for small objects and checkpoints)."""
        if not self.enabled:
            return obj
        box = [obj]
        torch.distributed.broadcast_object_list(box, src=src, device=self._device() if self.backend == "nccl" else None)
        return box[0]

    def broadcast_modules(self, modules: Sequence[torch.nn.Module], src: int = 0) -> None:
        """Overwrites every rank's parameters and buffers with rank ``src``'s."""
        if not self.enabled:
            return
        with torch.no_grad():
            for m in modules:
                for t in list(m.parameters()) + list(m.buffers()):
                    torch.distributed.broadcast(t.data, src=src)

    def all_reduce_sum(self, values) -> np.ndarray:
        """The element-wise sum over the ranks of a float vector (in float64)."""
        v = np.asarray(values, np.float64)
        if not self.enabled:
            return v
        t = torch.from_numpy(v.copy()).to(self._device())
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.SUM)
        return t.cpu().numpy()

    def all_reduce_gradients(self, modules: Sequence[torch.nn.Module]) -> None:
        """Sums every parameter's ``.grad`` over the ranks, in place (one flat buffer per dtype
        and device). A parameter without a gradient on a rank counts as zero there; it stays
        without one only if no rank has one (so Adam skips it as a single process would)."""
        if not self.enabled:
            return
        groups: Dict[Tuple[torch.dtype, torch.device], List[torch.nn.Parameter]] = {}
        for m in modules:
            for p in m.parameters():
                if p.requires_grad:
                    groups.setdefault((p.dtype, p.device), []).append(p)
        for (dtype, device), ps in groups.items():  # the same order on every rank
            flags = torch.tensor([p.grad is not None for p in ps], dtype=dtype, device=device)
            flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in ps] + [flags])
            torch.distributed.all_reduce(flat, op=torch.distributed.ReduceOp.SUM)
            offset = 0
            for p in ps:
                n = p.numel()
                g = flat[offset : offset + n].view_as(p)
                offset += n
                if p.grad is None:
                    p.grad = g.clone()
                else:
                    p.grad.copy_(g)
            for p, has in zip(ps, flat[offset:].tolist()):
                if not has:
                    p.grad = None

    def log_prefix(self) -> str:
        return f"[rank {self.rank}/{self.world_size}] " if self.enabled else ""

    def shutdown(self) -> None:
        if self.enabled and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def local_device(device, dist: Distributed):
    """``device`` with a bare ``"cuda"`` turned into this rank's GPU, ``cuda:LOCAL_RANK`` (one
    GPU per process, torchrun's convention); any other device as given."""
    if device is None or not dist.enabled:
        return device
    try:
        d = torch.device(device)
    except (RuntimeError, TypeError):
        return device  # place() refuses it, naming it
    if d.type == "cuda" and d.index is None:
        return f"cuda:{dist.local_rank}"
    return device


def init(device=None, timeout_s: float = 7200.0) -> Distributed:
    """Joins the torchrun job described by the environment (``WORLD_SIZE``, ``RANK``,
    ``LOCAL_RANK``, ``MASTER_ADDR``/``MASTER_PORT``): ``torch.distributed`` with nccl when the
    estimators run on CUDA, gloo otherwise. ``timeout_s`` bounds every collective, among them
    the wait of the other ranks while rank 0 pre-trains or evaluates. Outside torchrun (or with
    ``WORLD_SIZE`` = 1): ``Distributed()``, rank 0 of 1, and nothing is initialised."""
    if not launched():
        return Distributed()
    if not torch.distributed.is_available():
        raise ValueError("WORLD_SIZE > 1 but this torch has no torch.distributed")
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = False
    if device is not None:
        try:
            cuda = torch.device(device).type == "cuda"
        except (RuntimeError, TypeError):
            cuda = False
    backend = "nccl" if cuda else "gloo"
    if backend == "gloo" and not torch.distributed.is_gloo_available():
        raise ValueError("torch.distributed: the gloo backend is not available in this torch")
    if cuda:
        if not torch.cuda.is_available():
            raise ValueError(f"device {str(device)!r} is not usable here (torch sees no CUDA device; nccl needs one)")
        d = torch.device(local_device(device, Distributed(rank, 2, local_rank)))
        torch.cuda.set_device(d)
    if not torch.distributed.is_initialized():
        torch.distributed.init_process_group(backend=backend, timeout=timedelta(seconds=timeout_s))
    else:
        backend = torch.distributed.get_backend()
    return Distributed(rank=torch.distributed.get_rank(), world_size=torch.distributed.get_world_size(),
                       local_rank=local_rank, backend=backend)
