"""Observations of one object turned into the tensors the example estimators read.

:func:`prepare` computes, once per observation, the robust centroid of its points (the
engine's GNC-TLS, docs/ARCHITECTURE.md §8), a fixed seeded subsample of the points centred on it and divided
by the diameter, and a square depth/mask crop around its mask. Everything pose-related stays in
the camera frame and in mm; the tensors are D-normalized.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np
import torch

from .. import Engine, robust_centroid
from ..bop import Observations

__all__ = ["Prepared", "prepare", "gt_keypoints"]


@dataclass
class Prepared:
    """Tensors of M observations of one object.

    Attributes:
        obs: the observations (points, masks, K, obj_ids, keys; ground truth only if loaded).
        obj_id, diameter: the object and its diameter D (mm).
        model_keypoints: (N, 3) float32 model keypoints b (model frame, mm).
        centroids: (M, 3) float32 robust centroids of the points (camera frame, mm).
        clouds: (M, P, 3) float32 points minus their centroid, divided by D (a seeded
            subsample of P points, drawn with replacement when fewer).
        crops: (M, 2, S, S) float32: the mask and (z − z_centroid)/D of the points, on a square
            window around the mask's bounding box (S × S cells).
    """

    obs: Observations
    obj_id: int
    diameter: float
    model_keypoints: np.ndarray
    centroids: torch.Tensor
    clouds: torch.Tensor
    crops: torch.Tensor

    def __len__(self) -> int:
        return len(self.obs)

    def to(self, device) -> "Prepared":
        """The same set with its tensors (centroids, clouds, crops) on ``device``; the
        observations stay numpy arrays on the host, where the engine reads them."""
        d = torch.device(device)
        if all(x.device == d for x in (self.centroids, self.clouds, self.crops)):
            return self
        return replace(self, centroids=self.centroids.to(d), clouds=self.clouds.to(d), crops=self.crops.to(d))


def _crop(points: np.ndarray, mask: np.ndarray, K: np.ndarray, centroid: np.ndarray, d: float, s: int) -> np.ndarray:
    vs, us = np.nonzero(mask)
    out = np.zeros((2, s, s), np.float32)
    if len(us) == 0:
        return out
    uc, vc = 0.5 * (us.min() + us.max()), 0.5 * (vs.min() + vs.max())
    side = max(8.0, 1.2 * max(us.max() - us.min() + 1, vs.max() - vs.min() + 1))
    cell = side / s
    grid = (np.arange(s) + 0.5) * cell - 0.5 * side
    h, w = mask.shape
    iu = np.round(uc + grid).astype(int)
    iv = np.round(vc + grid).astype(int)
    ok_u = (iu >= 0) & (iu < w)
    ok_v = (iv >= 0) & (iv < h)
    sampled = mask[np.ix_(np.clip(iv, 0, h - 1), np.clip(iu, 0, w - 1))]
    out[0] = sampled & ok_v[:, None] & ok_u[None, :]
    z = points[:, 2]
    u = K[0, 0] * points[:, 0] / z + K[0, 2]
    v = K[1, 1] * points[:, 1] / z + K[1, 2]
    iu = np.floor((u - (uc - 0.5 * side)) / cell).astype(int)
    iv = np.floor((v - (vc - 0.5 * side)) / cell).astype(int)
    ok = (iu >= 0) & (iu < s) & (iv >= 0) & (iv < s)
    out[1, iv[ok], iu[ok]] = (z[ok] - centroid[2]) / d
    return out


def prepare(obs: Observations, engine: Engine, obj_id: int, n_points: int = 512, crop: int = 48, seed: int = 0) -> Prepared:
    """The tensors of the observations of ``obj_id`` in ``obs`` (all of ``obs`` must be of it)."""
    if len(obs) == 0:
        raise ValueError(f"obj_id {obj_id}: no observations")
    if np.any(obs.obj_ids != obj_id):
        raise ValueError(f"obj_id {obj_id}: observations of other objects given")
    d = float(engine.diameter(obj_id))
    rng = np.random.default_rng(seed)
    centroids = np.zeros((len(obs), 3), np.float32)
    clouds = np.zeros((len(obs), n_points, 3), np.float32)
    crops = np.zeros((len(obs), 2, crop, crop), np.float32)
    for i, (p, m) in enumerate(zip(obs.points, obs.masks)):
        c = np.asarray(robust_centroid(p, d), np.float32)
        centroids[i] = c
        idx = rng.choice(len(p), n_points, replace=len(p) < n_points)
        clouds[i] = (p[idx] - c) / d
        crops[i] = _crop(p, m, obs.K[i], c, d, crop)
    return Prepared(
        obs=obs,
        obj_id=int(obj_id),
        diameter=d,
        model_keypoints=np.asarray(engine.keypoints(obj_id), np.float32),
        centroids=torch.from_numpy(centroids),
        clouds=torch.from_numpy(clouds),
        crops=torch.from_numpy(crops),
    )


def gt_keypoints(data: Prepared) -> Optional[torch.Tensor]:
    """(M, N, 3) ground-truth keypoints R b + t (camera frame, mm), or None without labels."""
    if data.obs.gt_R is None:
        return None
    b = data.model_keypoints
    kp = np.einsum("mij,nj->mni", data.obs.gt_R, b) + data.obs.gt_t[:, None, :]
    return torch.from_numpy(kp.astype(np.float32))
