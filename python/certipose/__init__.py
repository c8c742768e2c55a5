"""certipose: correct object pose estimates against depth and certify them (docs/ARCHITECTURE.md §13).

Conventions, everywhere in this package:

* units are millimetres (points, keypoints, translations, diameters); gradients are per mm;
* observed points and estimates are in the **camera frame** (OpenCV: x right, y down,
  z forward); CAD-model keypoints are in the **model frame**;
* a pose maps model to camera, ``x_cam = R @ x_model + t``, with ``R`` a (3, 3) row-major
  matrix (as numpy stores it) and ``t`` a (3,) vector;
* ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; pixel (u, v) = (column, row) has its centre
  at integer coordinates; masks are (H, W) bool arrays of the full image.

Public names: :class:`Engine`, :func:`robust_centroid`, :func:`auc`, :func:`estimate_depth_noise`,
:func:`evaluate`, :mod:`certipose.bop` and, when PyTorch is installed, :mod:`certipose.torch`
(imported on demand: ``import certipose.torch``); with Ray, :mod:`certipose.ray`.
"""

import json as _json
import os as _os
from typing import Any, Dict, Optional, Union

from . import bop
from ._certipose import Engine, __version__, auc, estimate_depth_noise, robust_centroid
from ._certipose import evaluate as _evaluate

_Path = Union[str, "_os.PathLike[str]"]


def evaluate(
    dataset: _Path,
    results: _Path,
    split: str = "test",
    models: Optional[_Path] = None,
    certificates: Optional[_Path] = None,
    bop19: bool = False,
    targets: Optional[_Path] = None,
    backend: str = "cpu",
) -> Dict[str, Any]:
    """``certipose eval`` of a BOP results CSV against ``dataset/split``: a dict with
    ``overall`` and ``per_object`` ADD-S metrics (as ``eval --json``) and, with ``bop19``,
    ``bop19``: bop_toolkit's BOP19 average recalls (``overall`` and ``per_object``, each
    ``ar``, ``ar_vsd``, ``ar_mssd``, ``ar_mspd``, ``targets``), ``estimates``,
    ``targets_source`` and ``errors`` (per evaluated estimate and ground truth of its object:
    ``row``, ``gt_id``, ``vsd`` per τ = 0.05..0.5, ``mssd`` mm (None: ∞), ``mspd`` px).
    ``targets`` defaults to ``dataset/test_targets_bop19.json`` when it exists. ``backend``
    (``"cpu"``, ``"gpu"``, ``"auto"``) runs VSD's depth renders; both give the same z-buffers
    up to float rounding. A missing or malformed file raises ``ValueError`` naming it."""
    f = lambda p: None if p is None else _os.fspath(p)  # noqa: E731
    text = _evaluate(_os.fspath(dataset), _os.fspath(results), split, f(models), f(certificates), bool(bop19), f(targets), backend)
    return _json.loads(text)


__all__ = ["Engine", "robust_centroid", "auc", "estimate_depth_noise", "evaluate", "bop", "__version__"]
