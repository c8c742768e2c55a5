"""Input augmentation for self-training: the estimators see a harder copy of an observation,
the corrector and the certificate the observation itself.

Self-training learns only from the estimates that certify, and those are the easy
observations: on the bundled L bracket's real-train set, the observations whose corrected
estimate fails have a median of 265 points against 937 and, at the true pose, 56–61% of their
points on the object against 85% (the mask bled onto a neighbour; measured in
docs/SELF_TRAINING.md, "Augmented inputs"). An estimator pre-trained on perfect synthetic masks
never learns those from certified examples alone. :func:`augment_batch` makes certified-looking
observations look like the failing ones, without labels: a part of the object is cut away
(an occluder's edge, a half-plane in the image) and points of another observation are added
beside it (a mask that bled onto a neighbour). The estimators' inputs (robust centroid,
cloud, crop) are rebuilt from the changed points and mask; the loss still corrects and certifies
against the unchanged observation, so a certified corrected estimate is a pseudo-label of the
true observation that the estimator must reach from the harder input.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, fields, replace
from typing import Optional

import numpy as np
import torch

from .. import robust_centroid
from .data import Prepared, _crop

__all__ = ["Augment", "augment_batch"]


@dataclass(frozen=True)
class Augment:
    """How often and how much :func:`augment_batch` changes an observation.

    ``p``: the probability that an observation of a batch is changed at all; a changed one is
    cut (probability ``p_cut``), bled (``p_bleed``) or both (at least one). A cut keeps a
    fraction in [``keep_min``, ``keep_max``] of the points, on one side of a random line
    through the mask. A bleed adds points of another observation of the set, centred
    [``offset_min``, ``offset_max``]·D beside this one across the line of sight and up to
    ``depth_offset``·D in front or behind, the ones nearest this observation, so they make up a
    fraction in [``bleed_min``, ``bleed_max``] of the result. ``weight``: μ, the weight of the
    augmented-input term in the self-training loss (``SelfTrainConfig.augment``).
    """

    p: float = 1.0
    p_cut: float = 0.5
    p_bleed: float = 0.5
    keep_min: float = 0.4
    keep_max: float = 0.9
    bleed_min: float = 0.1
    bleed_max: float = 0.5
    offset_min: float = 0.4
    offset_max: float = 0.8
    depth_offset: float = 0.3
    min_points: int = 30
    weight: float = 1.0

    @classmethod
    def from_dict(cls, d: dict) -> "Augment":
        """The settings ``d`` over the defaults; an unknown key is a ``ValueError`` naming the
        fields."""
        if not isinstance(d, dict):
            raise ValueError(f"augment: expected a dict of fields, got {type(d).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = [k for k in d if k not in names]
        if unknown:
            raise ValueError(f"augment: unknown field {unknown[0]!r} (fields: {', '.join(names)})")
        return cls(**d)

    def __post_init__(self) -> None:
        for f in fields(self):
            if isinstance(getattr(self, f.name), bool) or not isinstance(getattr(self, f.name), (int, float)):
                raise ValueError(f"augment.{f.name}: {getattr(self, f.name)!r} is not a number")
        for name in ("p", "p_cut", "p_bleed", "keep_min", "keep_max", "bleed_min", "bleed_max"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"augment.{name}: {v} is out of range (allowed: [0, 1])")
        for name in ("offset_min", "offset_max", "depth_offset"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"augment.{name}: {v} is out of range (allowed: finite, >= 0, fraction of D)")
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise ValueError(f"augment.min_points: {self.min_points} is out of range (allowed: an integer >= 3)")
        if self.keep_min > self.keep_max or self.bleed_min > self.bleed_max or self.offset_min > self.offset_max:
            raise ValueError("augment: each *_min must be <= its *_max")
        if not (np.isfinite(self.weight) and self.weight >= 0.0):
            raise ValueError(f"augment.weight: {self.weight} is out of range (allowed: finite, >= 0)")
        if self.p_cut + self.p_bleed <= 0.0:
            raise ValueError("augment: p_cut and p_bleed are both 0")


def parse_arg(text: str) -> Optional[dict]:
    """A command line's ``--augment``: ``none`` (off), or a JSON object of :class:`Augment`
    fields over its defaults, checked here (an ``argparse`` type: a bad value is a usage error
    naming the field)."""
    if text == "none":
        return None
    try:
        value = json.loads(text)
        Augment.from_dict(value)
    except (ValueError, TypeError) as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return value


def _project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    z = points[:, 2]
    return np.stack([K[0, 0] * points[:, 0] / z + K[0, 2], K[1, 1] * points[:, 1] / z + K[1, 2]], axis=1)


def _cut(points: np.ndarray, mask: np.ndarray, K: np.ndarray, keep: float, rng: np.random.Generator):
    """Points and mask pixels on one side of a random image line, ``keep`` of the points kept."""
    theta = rng.uniform(0.0, 2.0 * np.pi)
    d = np.array([np.cos(theta), np.sin(theta)])
    s = _project(points, K) @ d
    limit = np.quantile(s, keep)
    vs, us = np.nonzero(mask)
    m = np.zeros_like(mask)
    inside = np.stack([us, vs], axis=1) @ d <= limit
    m[vs[inside], us[inside]] = True
    return points[s <= limit], m


def _bleed(points: np.ndarray, mask: np.ndarray, K: np.ndarray, other: np.ndarray, diameter: float, a: Augment,
           rng: np.random.Generator):
    """``points`` with the nearest of ``other``'s points placed beside them, and their pixels
    added to the mask."""
    c = points.mean(axis=0)
    ray = c / max(float(np.linalg.norm(c)), 1e-9)
    side = rng.normal(size=3)
    side -= (side @ ray) * ray
    side /= max(float(np.linalg.norm(side)), 1e-9)
    shift = c + diameter * (rng.uniform(a.offset_min, a.offset_max) * side + rng.uniform(-a.depth_offset, a.depth_offset) * ray)
    placed = other - other.mean(axis=0) + shift
    placed = placed[placed[:, 2] > 1.0]
    f = rng.uniform(a.bleed_min, a.bleed_max)
    count = min(len(placed), int(round(f / (1.0 - f) * len(points)))) if f < 1.0 else len(placed)
    if count == 0:
        return points, mask
    nearest = np.argsort(((placed - c) ** 2).sum(axis=1))[:count]
    placed = placed[nearest].astype(points.dtype)
    m = mask.copy()
    h, w = m.shape
    uv = np.floor(_project(placed, K)).astype(int)
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            u, v = uv[:, 0] + du, uv[:, 1] + dv
            ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
            m[v[ok], u[ok]] = True
    return np.concatenate([points, placed]), m


def augment_batch(data: Prepared, index: np.ndarray, seed: tuple, a: Augment) -> Prepared:
    """The observations ``index`` of ``data`` as a :class:`Prepared` of len(index) rows whose
    inputs (centroids, clouds, crops) come from changed copies (see :class:`Augment`) of a
    fraction ``a.p`` of them; ``obs`` is the subset itself, unchanged and without its labels
    (augmenting never reads a pose). Observation ``i`` draws
    from ``numpy.random.default_rng([*seed, i])``, so its copy does not depend on the rest of
    the batch (a rank's share of a batch gets the rows the whole batch would)."""
    obs = data.obs
    d = data.diameter
    n_points = data.clouds.shape[1]
    size = data.crops.shape[-1]
    dev = data.clouds.device
    rows = torch.as_tensor(index, device=dev)
    centroids, clouds, crops = data.centroids[rows].clone(), data.clouds[rows].clone(), data.crops[rows].clone()
    for row, i in enumerate(index):
        rng = np.random.default_rng([*seed, int(i)])
        if rng.random() >= a.p:
            continue
        p = np.asarray(obs.points[i], np.float32)
        m = np.asarray(obs.masks[i], bool)
        K = np.asarray(obs.K[i], np.float64)
        cut, bleed = rng.random() < a.p_cut, rng.random() < a.p_bleed
        if not (cut or bleed):
            cut = rng.random() < a.p_cut / (a.p_cut + a.p_bleed)
            bleed = not cut
        if cut and len(p) > a.min_points:
            q, mq = _cut(p, m, K, rng.uniform(a.keep_min, a.keep_max), rng)
            if len(q) >= a.min_points:
                p, m = q, mq
        if bleed and len(obs) > 1:
            j = int(rng.integers(len(obs) - 1))
            j += j >= i
            p, m = _bleed(p, m, K, np.asarray(obs.points[j], np.float32), d, a, rng)
        c = np.asarray(robust_centroid(p, d), np.float32)
        pick = rng.choice(len(p), n_points, replace=len(p) < n_points)
        centroids[row] = torch.from_numpy(c).to(dev)
        clouds[row] = torch.from_numpy((p[pick] - c) / d).to(dev)
        crops[row] = torch.from_numpy(_crop(p, m, K, c, d, size)).to(dev)
    return replace(data, obs=obs.subset(index, labels=False), centroids=centroids, clouds=clouds, crops=crops)
