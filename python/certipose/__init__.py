"""certipose: correct object pose estimates against depth and certify them (docs/ARCHITECTURE.md §13).

Conventions, everywhere in this package:

* units are millimetres (points, keypoints, translations, diameters); gradients are per mm;
* observed points and estimates are in the **camera frame** (OpenCV: x right, y down,
  z forward); CAD-model keypoints are in the **model frame**;
* a pose maps model to camera, ``x_cam = R @ x_model + t``, with ``R`` a (3, 3) row-major
  matrix (as numpy stores it) and ``t`` a (3,) vector;
* ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; pixel (u, v) = (column, row) has its centre
  at integer coordinates; masks are (H, W) bool arrays of the full image.

Public names: :class:`Engine`, :func:`robust_centroid`, :func:`auc`, :func:`estimate_depth_noise`, :mod:`certipose.bop` and, when PyTorch
is installed, :mod:`certipose.torch` (imported on demand: ``import certipose.torch``).
"""

from . import bop
from ._certipose import Engine, __version__, auc, estimate_depth_noise, robust_centroid

__all__ = ["Engine", "robust_centroid", "auc", "estimate_depth_noise", "bop", "__version__"]
