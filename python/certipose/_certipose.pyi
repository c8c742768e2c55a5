"""Type stubs of the compiled module ``certipose._certipose`` (docs/ARCHITECTURE.md §13).

Units: mm. Frames: observed points and estimates in the camera frame, CAD keypoints in the
model frame; poses ``x_cam = R @ x_model + t`` with R (3, 3) row-major. Every input error
(shape, dtype, NaN/inf, unknown obj_id, batch length, mask size, parameter key) raises
``ValueError`` with a one-line message naming the argument; GPU failures raise ``RuntimeError``.
Inputs may be float64 (converted to float32); the GIL is released while the engine works.
"""

import os
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
#: A (B, N, 3) array, or a list of B (N_i, 3) arrays when the objects' keypoint counts differ.
Keypoints = Union[npt.ArrayLike, Sequence[npt.ArrayLike]]
#: Either one dict for every model, or a dict keyed by integer obj_id (per-object overrides).
Params = Optional[Mapping[Any, Any]]

class Engine:
    """The correct-and-certify engine over one BOP ``models/`` folder on one backend."""

    def __init__(self, models: Union[str, os.PathLike[str]], backend: str = "auto") -> None:
        """Loads ``obj_XXXXXX.ply|obj`` (+ ``models_info.json`` diameters and
        ``obj_XXXXXX.keypoints.json`` keypoints) and opens ``backend``: ``"gpu"`` (RuntimeError
        when no adapter exists), ``"cpu"`` or ``"auto"`` (a hardware GPU when one exists, else the
        CPU twin, also over a software adapter such as lavapipe, which is slower than the CPU;
        :attr:`backend_reason` says why)."""
    @property
    def obj_ids(self) -> List[int]:
        """BOP object ids of the models, sorted."""
    @property
    def backend(self) -> str:
        """``"gpu"`` or ``"cpu"``: the backend in use."""
    @property
    def backend_reason(self) -> str:
        """Why this backend: ``"asked for"``, or what ``backend="auto"`` found."""
    @property
    def device(self) -> str:
        """Human-readable device name (GPU adapter or CPU model)."""
    def diameter(self, obj_id: int) -> float:
        """Diameter D of the object, mm."""
    def keypoints(self, obj_id: int) -> np.ndarray:
        """Semantic keypoints b: (N, 3) float32, model frame, mm."""
    def check_params(self, corrector: Params = None, certificate: Params = None, method: str = "robust") -> None:
        """Checks parameter dicts as ``correct``/``training_step`` would, without running:
        ``ValueError`` naming the key and its allowed range on a bad one."""
    def __reduce__(self) -> Any:
        """Pickles as ``Engine(models, backend)``: unpickling re-opens the models folder."""
    def correct(
        self,
        points: Sequence[ArrayLike],
        keypoints: Keypoints,
        obj_ids: ArrayLike,
        method: str = "robust",
        params: Params = None,
        masks: Optional[Sequence[ArrayLike]] = None,
        K: Optional[ArrayLike] = None,
        depth: Optional[Sequence[ArrayLike]] = None,
        certificate: Params = None,
        multistart: Optional[Dict[str, Any]] = None,
    ) -> Dict[str, Any]:
        """Corrects detected keypoints against the observed points (docs/ARCHITECTURE.md §5), through the same
        correction path as ``certipose correct`` (same inputs, same poses).

        Args:
            points: B arrays (n_i, 3), observed points, camera frame, mm.
            keypoints: detected keypoints ỹ, camera frame, mm: (B, N, 3) (or a list of (N_i, 3)).
            obj_ids: (B,) integer object ids.
            method: ``"robust"`` (TLS corrector), ``"nonrobust"`` (ρ = z²), ``"naive"``
                (Kabsch of ỹ), ``"icp"`` (naive + ICP, point-to-point unless params say otherwise) or ``"multistart"`` (beyond the
                paper: 13 starts, the best converged, point-to-plane TLS refinement; given ``masks``,
                ``K`` and ``depth``, the depth check of ``certipose correct``: only the
                instances whose first result the depth image contradicts search all starts, and a
                contradicted winner is replaced by the next hypotheses that agree). For naive/icp the
                returned keypoints are the model's keypoints at the pose (R b + t), objective is
                NaN and iterations 0.
            params: corrector parameters (robust/nonrobust), keys of ``CorrectorParams``:
                kappa, theta, c_bar, lr, momentum, max_iterations, tolerance, stop
                ("absolute" | "relative"); ``robust`` is set by ``method``. For ``"icp"``
                its settings instead: max_correspondence (fraction of D, default 0.05),
                iterations (30), estimation ("point_to_point" | "point_to_plane"), as the
                ``icp`` section of ``--config``.
            masks, K, depth: multistart's depth check (all three or none): B (H, W) bool masks,
                (3, 3) or (B, 3, 3) camera matrices, B (H, W) depth arrays in mm (as ``certify``).
            certificate: the depth check's depth-certificate parameters (as ``certify``'s
                ``params``); its noise is ``auto`` (estimated from ``depth``) unless set.
            multistart: the stages of multistart (the ``"multistart"`` keys of ``--config``).

        Returns:
            ``R`` (B, 3, 3), ``t`` (B, 3) mm: T̂ = Kabsch(b → ŷ); ``keypoints`` (B, N, 3) the
            corrected ŷ = ỹ + Δ; ``delta`` (B, N, 3) Δ mm; ``objective`` (B,) F at Δ;
            ``iterations`` (B,) uint32; ``diverged`` (B,) bool: the corrector diverged (a NaN or ∞
            iterate, or a final objective above 10× its value at Δ = 0: lr too large?), and the
            instance's ``R``, ``t``, ``keypoints`` are its input (Δ = 0). Keypoint outputs are lists when N differs. With the
            depth check and ``auto`` noise, ``depth_noise``: the estimate it used (as
            :func:`estimate_depth_noise`).
        """
    def adds(
        self, R: ArrayLike, t: ArrayLike, gt_R: ArrayLike, gt_t: ArrayLike, obj_ids: ArrayLike
    ) -> np.ndarray:
        """ADD-S (docs/ARCHITECTURE.md §9, bop_toolkit ``adi`` over the model's vertices) of estimated poses
        (R (B, 3, 3), t (B, 3) mm) against ground truth (gt_R, gt_t): (B,) float32, mm."""
    def certify(
        self,
        R: ArrayLike,
        t: ArrayLike,
        points: Sequence[ArrayLike],
        masks: Sequence[ArrayLike],
        K: ArrayLike,
        obj_ids: ArrayLike,
        params: Params = None,
        depth: Optional[Sequence[ArrayLike]] = None,
    ) -> Dict[str, np.ndarray]:
        """Certificates of observable correctness of poses (docs/ARCHITECTURE.md §6).

        Args:
            R, t: (B, 3, 3) rotations (orthonormal, det +1) and (B, 3) translations, mm.
            points: B arrays (n_i, 3), camera frame, mm.
            masks: B (H, W) bool masks of the full image, all of one size.
            K: (3, 3) shared or (B, 3, 3) camera matrices; the principal point must lie in the image.
            obj_ids: (B,) object ids.
            params: certificate thresholds: eps_3d, p_3d, tau_2d; ``kind`` = ``"depth"`` (beyond
                the paper: rendered vs observed depth, robust to mask errors) with depth_eps,
                depth_noise_a, depth_noise_b, depth_noise_c (the sensor's σ_z(z) = c + b·z + a·z² mm;
                none set: ``auto``, estimated from ``depth`` as :func:`estimate_depth_noise` does),
                depth_k (tolerance ε·D + k·σ_z), depth_bias, p_depth, tau_mask, mask_band_px,
                mask_skip_occluded, mask_occluder_gap, mask_floor (the mask test's boundary
                band, occluded pixels set aside, and its floor; docs/ARCHITECTURE.md §18).
            depth: with the depth certificate, B (H, W) arrays of observed depth, mm (0 = missing),
                e.g. ``Observations.depth``; observations of one image may share one array.

        Returns:
            ``frac3d`` (B,) fraction of points within ε3D·D; ``oc3d`` (B,) bool;
            ``ratio2d`` (B,) |M ∩ M̂|/|M|; ``oc2d`` (B,) bool; ``oc`` (B,) bool = oc3d ∧ oc2d;
            ``points`` (B,) n; ``mask_pixels`` (B,) |M|. With the depth certificate and ``auto``
            noise, ``depth_noise``: ``{"c", "b", "a", "source", "images", "reason"}``, the model
            used (``source`` "fallback" with a ``reason`` when the images allow no estimate: the
            tolerance is then ε·D alone).
        """
    def training_step(
        self,
        points: Sequence[ArrayLike],
        masks: Sequence[ArrayLike],
        K: ArrayLike,
        obj_ids: ArrayLike,
        estimates: List[Dict[str, ArrayLike]],
        rule: str = "straight_through",
        weight: float = 1.0,
        corrector: Params = None,
        certificate: Params = None,
        method: str = "robust",
        depth: Optional[Sequence[ArrayLike]] = None,
        pseudo_label: float = 0.0,
        pseudo_label_pick: str = "first",
        turns: float = 0.0,
    ) -> List[Dict[str, Any]]:
        """One training step of ensemble self-training (docs/ARCHITECTURE.md §12): correct, certify, loss,
        gradients, for K estimators over B observations.

        Args:
            points, masks, K, obj_ids: the observations, as for :meth:`certify`.
            estimates: per estimator, ``{"keypoints": (B, N, 3)}`` (camera frame, mm) or
                ``{"R": (B, 3, 3), "t": (B, 3)}`` (pose-only; keypoints R b + t, R need not be
                orthonormal).
            rule: ``"straight_through"`` (Δ held constant) or ``"implicit"`` (Prop. 1).
            weight: λ ≥ 0, weight of the correction term λ‖Δ‖²/(N·D²).
            pseudo_label: ν ≥ 0, weight of the pseudo-label term ν‖ỹ − ŷ*‖²/(N·D²): every
                estimate of an observation pulled toward ŷ*, the corrected keypoints of its first
                certified estimate (in estimator order); none where nothing certifies. 0: off.
            pseudo_label_pick: which certified estimate is ŷ*: ``"first"`` (in estimator order,
                the paper's ensemble) or ``"scored"`` (the largest ``frac3d · ratio2d``, ties to
                estimator order; the rule of ``auc_ensemble_scored``).
            corrector, certificate: parameter dicts, as for :meth:`correct` / :meth:`certify`.
            method: how each estimate is corrected, as for :meth:`correct` (``"multistart"``
                runs its depth check where ``depth`` is given). Naive, ICP and multistart take
                the gradient at the pose they return, Δ held there.
            depth: B (H, W) depth arrays, mm: needed by ``certificate={"kind": "depth"}`` (its
                noise ``auto`` from these images unless set) and multistart's depth check.
            turns: multistart's near-symmetric turns (the ``multistart`` key ``turns`` of
                :meth:`correct`; 0, the default: off).

        Returns:
            Per estimator a dict: ``loss`` (B,) its share of L = ``loss_self`` + ``loss_sup`` +
            ``loss_correction`` + ``loss_pseudo`` (D-normalised, unitless); ``oc``, ``oc3d``, ``oc2d``, ``frac3d``,
            ``ratio2d``; corrected ``R`` (B, 3, 3), ``t`` (B, 3), ``keypoints`` (B, N, 3),
            ``delta`` (B, N, 3), ``objective``, ``iterations``; and the gradient of the share
            with respect to the estimator's own output: ``grad_keypoints`` (B, N, 3) (1/mm)
            for keypoint estimators, or ``grad_R`` (B, 3, 3) (∂L/∂R_ij) and ``grad_t`` (B, 3)
            (1/mm) for pose estimators.
        """

def robust_centroid(points: ArrayLike, diameter: float) -> np.ndarray:
    """GNC-TLS robust centre (docs/ARCHITECTURE.md §8) of (n, 3) points (mm, any frame) for an object of
    diameter ``diameter`` mm: (3,) float32."""

def estimate_depth_noise(
    depth: Sequence[ArrayLike], K: ArrayLike, depth_unit: Optional[float] = None
) -> Dict[str, Any]:
    """The depth sensor's noise σ_z(z) = c + b·z + a·z² (mm) from depth images alone (no labels,
    no models): residuals of local quadratic-surface fits on smooth 7×7 patches, a robust
    (median, χ²-unbiased) σ per depth bin, a non-negative fit on relative error. What the depth
    certificate's ``auto`` noise uses.

    Args:
        depth: (H, W) float arrays, mm (0 = missing), e.g. ``Observations.depth``. An image given
            more than once (``Observations.depth`` holds one per observation) counts once: equal
            depth with equal K is one image.
        K: (3, 3) or (len(depth), 3, 3) camera matrices.
        depth_unit: the quantisation step of the stored depth, mm (None: inferred from the values).

    Returns:
        ``c``, ``b``, ``a``; ``source`` ("auto", or "fallback" with a one-line ``reason`` when the
        images allow no estimate, the model then zero); ``images`` (the distinct ones); ``depth_unit``; with an
        estimate ``patches``, ``z_range`` and ``bins`` (``z_mm``, ``patches``, ``sigma_mm`` each).
    """

def evaluate(
    dataset: str,
    results: str,
    split: str = "test",
    models: Optional[str] = None,
    certificates: Optional[str] = None,
    bop19: bool = False,
    targets: Optional[str] = None,
    backend: str = "cpu",
) -> str:
    """The raw function behind :func:`certipose.evaluate`: the report as JSON text."""

def auc(errors: ArrayLike, threshold: float) -> float:
    """VOCap AUC (docs/ARCHITECTURE.md §9, YCB-Video toolbox) of (B,) pose errors in mm up to ``threshold`` mm
    (e.g. 0.1·D): in [0, 1]. NaN and ∞ errors count as misses."""

def load_observations(
    dataset: str,
    split: str = "test",
    masks: str = "mask_visib",
    max_points: Optional[int] = None,
    seed: int = 0,
    obj_ids: Optional[List[int]] = None,
    scenes: Optional[List[int]] = None,
    with_gt: bool = False,
    detections: Optional[str] = None,
    det_score_min: float = 0.0,
) -> Dict[str, Any]:
    """The raw loader behind :func:`certipose.bop.load_observations` (a dict of its fields)."""
