"""Observations from a BOP dataset folder, ready for :class:`certipose.Engine`.

The engine's BOP readers do the work (``scene_camera.json``, ``scene_gt.json``, uint16 depth
PNGs, mask PNGs; back-projection with pixel centres at integer coordinates); this module only
wraps the result.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

from . import _certipose

__all__ = ["Observations", "load_observations"]


@dataclass
class Observations:
    """B observations (one per annotated object instance), in dataset order
    ``(scene_id, im_id, gt_index)``.

    Attributes:
        points: list of B (n_i, 3) float32 arrays, observed points in the camera frame, mm
            (every mask pixel with depth > 0, back-projected, row-major order).
        masks: list of B (H, W) bool arrays, the instance's mask over the full image.
        K: (B, 3, 3) float32 camera matrices.
        obj_ids: (B,) int64 BOP object ids.
        keys: list of B ``(scene_id, im_id, gt_index)``; gt_index is the instance's position
            in ``scene_gt.json[im_id]`` (the ``<im:06>_<gt:06>.png`` of its mask).
        skipped: instances left out, as dicts ``{"key", "obj_id", "reason"}`` (empty mask, or
            no depth under the mask).
        gt_R, gt_t: (B, 3, 3) and (B, 3) ground-truth poses (model → camera, mm) when loaded
            with ``with_gt=True``, else None. Self-training does not need them.
        depth: list of B (H, W) float32 arrays, the observed depth of each observation's image
            in mm (0 = missing), one array shared by the observations of an image; what the
            depth certificate (``Engine.certify(..., params={"kind": "depth"}, depth=...)``)
            reads.
    """

    points: List[np.ndarray]
    masks: List[np.ndarray]
    K: np.ndarray
    obj_ids: np.ndarray
    keys: List[Tuple[int, int, int]]
    skipped: List[dict] = field(default_factory=list)
    gt_R: Optional[np.ndarray] = None
    gt_t: Optional[np.ndarray] = None
    depth: List[np.ndarray] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, index: Sequence[int], labels: bool = True) -> "Observations":
        """The observations at ``index`` (e.g. those of one object: ``np.flatnonzero(obs.obj_ids == 3)``);
        ``labels=False`` leaves their poses out (and never reads them)."""
        idx = [int(i) for i in index]
        return Observations(
            points=[self.points[i] for i in idx],
            masks=[self.masks[i] for i in idx],
            K=self.K[idx],
            obj_ids=self.obj_ids[idx],
            keys=[self.keys[i] for i in idx],
            skipped=list(self.skipped),
            gt_R=None if not labels or self.gt_R is None else self.gt_R[idx],
            gt_t=None if not labels or self.gt_t is None else self.gt_t[idx],
            depth=[self.depth[i] for i in idx] if self.depth else [],
        )


def load_observations(
    dataset: "str | os.PathLike[str]",
    split: str = "test",
    masks: str = "mask_visib",
    max_points: Optional[int] = None,
    seed: int = 0,
    obj_ids: Optional[Sequence[int]] = None,
    scenes: Optional[Sequence[int]] = None,
    with_gt: bool = False,
    detections: "Optional[str | os.PathLike[str]]" = None,
    det_score_min: float = 0.0,
) -> Observations:
    """Loads one observation per annotated instance (or detection) of ``dataset/split``.

    Every instance listed in ``<split>/<scene:06>/scene_gt.json`` whose obj_id is wanted
    becomes an observation, with its mask ``<split>/<scene:06>/<masks>/<im:06>_<gt:06>.png``
    and the back-projected depth under it (camera frame, mm). Only ``obj_id`` is read from
    ``scene_gt.json`` unless ``with_gt`` is set.

    Args:
        dataset: the BOP dataset folder (holding ``models/`` and the split folder).
        split: split folder name.
        masks: mask folder inside each scene (``mask_visib``, ``mask``, a detector's folder).
        max_points: keep at most this many points per observation (a seeded subsample in
            row-major order, the same one ``certipose correct --max-points`` takes); None: all.
        seed: seed of that subsample.
        obj_ids: object ids to load; None: those with a mesh in ``dataset/models`` (every
            instance when there is no models folder).
        scenes: scene ids to load; None: every scene folder of the split.
        with_gt: also read the ground-truth poses (``gt_R``, ``gt_t``); not with ``detections``.
        detections: instead of ``masks``, a detector's COCO-style JSON list (``scene_id``,
            ``image_id``, ``category_id`` = obj_id, ``score``, ``bbox``, ``segmentation``
            ``{size: [h, w], counts}`` with compressed-string or list counts). Every detection
            is an observation and ``scene_gt.json`` is not read; the third element of a key is
            the detection's position among its image's detections in the file.
        det_score_min: with ``detections``, leave out detections scoring below this.

    Instances whose mask is empty or has no depth are not returned; they are listed in
    ``skipped`` with the reason. A missing or malformed file raises ``ValueError`` naming it.
    Memory: each mask is a full (H, W) bool array.
    """
    d = _certipose.load_observations(
        os.fspath(dataset),
        split,
        masks,
        max_points,
        seed,
        None if obj_ids is None else [int(i) for i in obj_ids],
        None if scenes is None else [int(s) for s in scenes],
        with_gt,
        None if detections is None else os.fspath(detections),
        float(det_score_min),
    )
    return Observations(
        points=d["points"],
        masks=d["masks"],
        K=d["K"],
        obj_ids=d["obj_ids"],
        keys=[tuple(k) for k in d["keys"]],
        skipped=d["skipped"],
        gt_R=d.get("gt_R"),
        gt_t=d.get("gt_t"),
        depth=d["depth"],
    )
