"""PyTorch integration: the ensemble self-training loss of docs/ARCHITECTURE.md §12 as an ``nn.Module``.

Importing this module imports torch (the core package needs numpy alone)::

    import certipose.torch as cpt
    loss_fn = cpt.SelfTrainingLoss(engine, rule="straight_through", weight=1.0)
    loss = loss_fn(points, masks, K, obj_ids, [kp_net(x), (R, t)])
    loss.backward()          # fills the estimators' .grad with the engine's gradients
    loss_fn.last[0]["oc"]    # certificates, corrected poses, ... of the last step

**What is differentiated.** The loss is the sum over estimators of each estimator's share of
the paper's L (eq. loss-train, K-estimator form, plus λ times the correction term), and, with
``reduction="mean"`` (default), the mean over observations (``"sum"``: the sum). The backward
pass hands every estimator the engine's gradient of *its own* share with respect to *its own*
output (times ``grad_output``, divided by B for ``"mean"``): certificates are constants, the
corrector's Δ follows the chosen ``rule`` (``straight_through``: Δ held constant;
``implicit``: the paper's Prop. 1), and in a cross-supervision term ``L_sup(T̂_k, T̂_k')`` only
the estimate being supervised moves — the certified one supervises and is not moved
(docs/ARCHITECTURE.md §12). With a single estimator, ``weight=0``, ``rule="straight_through"`` and a frozen corrector
(corrector params ``{"max_iterations": 0}``) the gradient is exactly the derivative of the
forward value.

Units: keypoints and translations in mm (camera frame); gradients per mm; ``R`` row-major with
``x_cam = R x_model + t``. Inputs may live on any device and be float32 or float64; the engine
computes in float32 on its own device (GPU through wgpu, or the CPU) and gradients come back
on the inputs' device and dtype.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from ._certipose import Engine

__all__ = ["SelfTrainingLoss"]

Output = Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor]]


def _numpy(x: Any) -> Any:
    """Tensors (any device, with or without grad) to numpy; lists element-wise."""
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    if isinstance(x, (list, tuple)):
        return [_numpy(v) for v in x]
    return x


class _TrainingStep(torch.autograd.Function):
    @staticmethod
    def forward(ctx, loss: "SelfTrainingLoss", observations: tuple, kinds: Tuple[str, ...], *tensors):  # type: ignore[override]
        points, masks, K, obj_ids, depth = observations
        estimates: List[Dict[str, np.ndarray]] = []
        it = iter(tensors)
        for kind, count in kinds:
            if kind == "keypoints":
                estimates.append({"keypoints": _numpy(next(it))})
            elif kind == "keypoint_list":
                estimates.append({"keypoints": [_numpy(next(it)) for _ in range(count)]})
            else:
                estimates.append({"R": _numpy(next(it)), "t": _numpy(next(it))})
        steps = loss.engine.training_step(
            points,
            masks,
            K,
            obj_ids,
            estimates,
            rule=loss.rule,
            weight=loss.weight,
            corrector=loss.corrector,
            certificate=loss.certificate,
            method=loss.method,
            depth=depth,
            pseudo_label=loss.pseudo_label,
            pseudo_label_pick=loss.pseudo_label_pick,
            turns=loss.turns,
        )
        loss.last = steps
        b = len(points)
        scale = 1.0 / b if loss.reduction == "mean" else 1.0
        total = scale * float(sum(np.sum(s["loss"], dtype=np.float64) for s in steps))
        grads = []
        it = iter(tensors)
        for (kind, count), s in zip(kinds, steps):
            if kind == "keypoint_list":
                # One (N_i, 3) gradient per observation (an array when every N_i is equal).
                for g_i in list(s["grad_keypoints"])[:count]:
                    ref = next(it)
                    grads.append(torch.as_tensor(np.asarray(g_i), dtype=ref.dtype, device=ref.device) * scale)
                continue
            names = ("grad_keypoints",) if kind == "keypoints" else ("grad_R", "grad_t")
            for name in names:
                ref = next(it)
                g = torch.as_tensor(np.asarray(s[name]), dtype=ref.dtype, device=ref.device)
                grads.append(g * scale)
        ctx.grads = grads
        ref = tensors[0]
        return torch.tensor(total, dtype=ref.dtype, device=ref.device)

    @staticmethod
    def backward(ctx, grad_output):  # type: ignore[override]
        # The engine returns the gradient as numbers, not as a function of the estimates, so
        # there is no second derivative: with create_graph=True (grad mode on here) say so
        # rather than return a gradient that silently does not require grad.
        if torch.is_grad_enabled():
            raise RuntimeError("SelfTrainingLoss: no second-order gradients (the engine's gradient is not "
                               "differentiable); call backward() or torch.autograd.grad without create_graph=True")
        return (None, None, None) + tuple(g * grad_output for g in ctx.grads)


class SelfTrainingLoss(torch.nn.Module):
    """The ensemble self-training loss of K estimators, backed by :meth:`Engine.training_step`.

    Args:
        engine: the :class:`certipose.Engine` to run on.
        rule: ``"straight_through"`` or ``"implicit"`` (docs/ARCHITECTURE.md §12).
        weight: λ, the weight of the correction term ``λ Σ_k ‖Δ_k‖²/(N·D²)`` (0: the paper's
            equation alone).
        pseudo_label: ν, the weight of the pseudo-label term ``ν Σ_k ‖ỹ_k − ŷ*‖²/(N·D²)``, each
            estimate pulled toward ŷ*, the corrected keypoints of the observation's certified
            estimate that ``pseudo_label_pick`` takes; observations where nothing certifies add
            nothing (0, the default: off; :class:`certipose.selftrain.SelfTrainConfig` turns it on).
        pseudo_label_pick: which certified estimate is ŷ*: ``"first"`` (preference order, the
            paper's ensemble) or ``"scored"`` (the one whose certificate agrees best, the largest
            ``frac3d · ratio2d``).
        turns: with ``method="multistart"``, its near-symmetric turns (``MultistartParams``'s
            ``turns``, a fraction of D; 0, the default: off; :class:`certipose.selftrain.SelfTrainConfig`
            turns them on).
        corrector, certificate: parameter dicts for the corrector and the certificates (see
            :meth:`Engine.training_step`); ``certificate={"kind": "depth"}`` certifies against
            the depth images passed to :meth:`forward`.
        method: how each output is corrected: ``"robust"`` (default), ``"multistart"`` (with
            its depth check when :meth:`forward` gets ``depth``), ``"nonrobust"``, ``"naive"``,
            ``"icp"``; for methods that choose without a derivative the gradient is taken at the
            pose they return (docs/ARCHITECTURE.md §12 in ``src/training/step.rs``).
        reduction: ``"mean"`` over observations (default) or ``"sum"``; estimators are summed.

    After each forward, :attr:`last` holds the engine's per-estimator result dicts (losses,
    certificates ``oc``/``frac3d``/``ratio2d``, corrected ``R``, ``t``, ``keypoints``, ``delta``,
    gradients) as numpy arrays, for logging and pseudo-labels.
    """

    def __init__(
        self,
        engine: Engine,
        rule: str = "straight_through",
        weight: float = 1.0,
        corrector: Optional[dict] = None,
        certificate: Optional[dict] = None,
        reduction: str = "mean",
        method: str = "robust",
        pseudo_label: float = 0.0,
        pseudo_label_pick: str = "first",
        turns: float = 0.0,
    ) -> None:
        super().__init__()
        if rule not in ("straight_through", "implicit"):
            raise ValueError(f'rule: unknown rule {rule!r} (expected "straight_through" or "implicit")')
        if reduction not in ("mean", "sum"):
            raise ValueError(f'reduction: unknown reduction {reduction!r} (expected "mean" or "sum")')
        if pseudo_label_pick not in ("first", "scored"):
            raise ValueError(f'pseudo_label_pick: unknown pick {pseudo_label_pick!r} (expected "first" or "scored")')
        weight, pseudo_label = float(weight), float(pseudo_label)
        for name, value in (("weight", weight), ("pseudo_label", pseudo_label)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: {value} is out of range (allowed: finite, >= 0)")
        turns = float(turns)
        if not (np.isfinite(turns) and 0 <= turns < 1):
            raise ValueError(f"turns: {turns} is out of range (allowed: in [0, 1), a fraction of D; 0: off)")
        # Every parameter is checked now, not at the first forward.
        engine.check_params(corrector=corrector, certificate=certificate, method=method)
        self.engine = engine
        self.rule = rule
        self.weight = weight
        self.pseudo_label = pseudo_label
        self.pseudo_label_pick = pseudo_label_pick
        self.turns = turns
        self.corrector = corrector
        self.certificate = certificate
        self.reduction = reduction
        self.method = method
        self.last: Optional[List[Dict[str, Any]]] = None

    def extra_repr(self) -> str:
        return (f"method={self.method!r}, certificate={self.certificate!r}, corrector={self.corrector!r}, "
                f"rule={self.rule!r}, weight={self.weight}, pseudo_label={self.pseudo_label}, pseudo_label_pick={self.pseudo_label_pick!r}, turns={self.turns}, reduction={self.reduction!r}, backend={self.engine.backend!r}")

    def forward(
        self,
        points: Sequence[Any],
        masks: Sequence[Any],
        K: Any,
        obj_ids: Any,
        outputs: Sequence[Output],
        depth: Optional[Sequence[Any]] = None,
    ) -> torch.Tensor:
        """The loss of one batch.

        Args:
            points: B observed point sets, (n_i, 3) each, camera frame, mm (arrays or tensors).
            masks: B (H, W) bool masks.
            K: (3, 3) or (B, 3, 3) camera matrices.
            obj_ids: (B,) object ids.
            outputs: per estimator, a (B, N, 3) keypoint tensor (camera frame, mm), a tuple
                ``(R (B, 3, 3), t (B, 3))``, or, for a batch that mixes objects with different
                keypoint counts, a list of B (N_i, 3) keypoint tensors (observation i's; each gets
                its own gradient).
            depth: B (H, W) depth images, mm (0 = missing), for the depth certificate and
                multistart's depth check (e.g. ``Observations.depth``).

        Returns:
            A scalar tensor (on the outputs' device and dtype) whose backward pass fills the
            outputs' gradients with the engine's.
        """
        if isinstance(outputs, torch.Tensor) or not isinstance(outputs, (list, tuple)):
            raise ValueError("outputs: expected a list over estimators of (B, N, 3) tensors or (R, t) tuples")
        if len(outputs) == 0:
            raise ValueError("outputs: no estimators (empty list)")
        kinds: List[Tuple[str, int]] = []
        tensors: List[torch.Tensor] = []
        b = len(points)
        for k, out in enumerate(outputs):
            is_list = isinstance(out, (tuple, list)) and all(isinstance(x, torch.Tensor) for x in out)
            if isinstance(out, torch.Tensor):
                kinds.append(("keypoints", 1))
                tensors.append(out)
            elif is_list and len(out) == 2 and out[0].dim() == 3 and out[1].dim() == 2:
                kinds.append(("pose", 1))
                tensors.extend(out)
            elif is_list and len(out) == b and all(x.dim() == 2 and x.shape[-1] == 3 for x in out):
                # A mixed-object batch: observation i's (N_i, 3) keypoints.
                kinds.append(("keypoint_list", b))
                tensors.extend(out)
            else:
                raise ValueError(f"outputs[{k}]: expected a (B, N, 3) tensor, an (R, t) tuple of tensors, "
                                 f"or a list of B = {b} (N_i, 3) keypoint tensors")
        observations = (
            _numpy(list(points)),
            _numpy(list(masks)),
            _numpy(K),
            _numpy(obj_ids),
            None if depth is None else _numpy(list(depth)),
        )
        return _TrainingStep.apply(self, observations, tuple(kinds), *tensors)
