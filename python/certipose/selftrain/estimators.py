"""Two complementary example estimators for the self-training loop (docs/ARCHITECTURE.md §14), small enough
to train on two CPU cores in minutes. Both implement the loop's estimator interface: a
``torch.nn.Module`` with ``kind`` (``"keypoints"`` or ``"pose"``) whose ``forward(data, index)``
maps the observations ``index`` of a :class:`~certipose.selftrain.data.Prepared` set to
keypoints (B, N, 3) or to a pose ``(R (B, 3, 3), t (B, 3))`` — camera frame, mm.

- :class:`KeypointNet` (the paper's RKN role): the observed point cloud, centred on the
  engine's GNC-TLS robust centroid (§8), through a trainable robust pooling layer (a per-point
  score MLP keeps the n′ best-scored points and weighs them by their score) and a PointNet.
- :class:`PoseCNN` (the CosyPose role): a different input — a small CNN on the depth/mask crop —
  regressing a rotation (6D representation, Gram–Schmidt) and a translation offset from the
  robust centroid.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np
import torch
from torch import nn

from .data import Prepared

__all__ = ["KeypointNet", "PoseCNN", "rotation_from_6d"]


def _mlp(*sizes: int, last_relu: bool = True) -> nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class RobustPooling(nn.Module):
    """Keeps the ``keep`` best-scored points (score MLP with one hidden ReLU layer, §8) and
    returns them with their sigmoid weights, so the scores are trained through the features."""

    def __init__(self, keep: int, hidden: int = 32) -> None:
        super().__init__()
        self.keep = keep
        self.score = _mlp(3, hidden, 1, last_relu=False)

    def forward(self, points: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        s = self.score(points).squeeze(-1)
        keep = min(self.keep, points.shape[1])
        top = s.topk(keep, dim=1).indices
        kept = torch.gather(points, 1, top[..., None].expand(-1, -1, 3))
        return kept, torch.sigmoid(torch.gather(s, 1, top))


class KeypointNet(nn.Module):
    """Point cloud → N keypoints (camera frame, mm)."""

    kind = "keypoints"

    def __init__(self, num_keypoints: int, diameter: float, keep: int = 256, width: int = 128) -> None:
        super().__init__()
        self.num_keypoints = num_keypoints
        self.diameter = float(diameter)
        self.pool = RobustPooling(keep)
        self.point = _mlp(3, 64, width, 2 * width)
        self.head = _mlp(2 * width, 2 * width, 3 * num_keypoints, last_relu=False)

    def forward(self, data: Prepared, index: torch.Tensor) -> torch.Tensor:
        kept, w = self.pool(data.clouds[index])
        f = self.point(kept) * w[..., None]
        g = f.max(dim=1).values
        offsets = self.head(g).view(-1, self.num_keypoints, 3)
        return data.centroids[index][:, None, :] + self.diameter * offsets


def rotation_from_6d(x: torch.Tensor) -> torch.Tensor:
    """(B, 6) → (B, 3, 3) rotations: Gram–Schmidt on two 3-vectors (the columns of R)."""
    a, b = x[:, :3], x[:, 3:]
    c1 = nn.functional.normalize(a, dim=1)
    c2 = nn.functional.normalize(b - (c1 * b).sum(1, keepdim=True) * c1, dim=1)
    c3 = torch.cross(c1, c2, dim=1)
    return torch.stack([c1, c2, c3], dim=2)


class PoseCNN(nn.Module):
    """Depth/mask crop → pose (R row-major (B, 3, 3), t (B, 3) mm, model → camera)."""

    kind = "pose"

    def __init__(self, diameter: float, crop: int = 48, width: int = 32) -> None:
        super().__init__()
        self.diameter = float(diameter)
        self.conv = nn.Sequential(
            nn.Conv2d(2, width, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(width, 2 * width, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(2 * width, 4 * width, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(3),
        )
        self.head = _mlp(4 * width * 9, 256, 9, last_relu=False)
        with torch.no_grad():
            # Start at the identity rotation and the centroid.
            self.head[-1].bias.copy_(torch.tensor([1.0, 0, 0, 0, 1.0, 0, 0, 0, 0]))

    def forward(self, data: Prepared, index: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        out = self.head(self.conv(data.crops[index]).flatten(1))
        r = rotation_from_6d(out[:, :6])
        t = data.centroids[index] + self.diameter * out[:, 6:]
        return r, t


def keypoints_of(estimator: nn.Module, output, model_keypoints: torch.Tensor) -> torch.Tensor:
    """An estimator's output as keypoints (B, N, 3): itself, or R b + t for a pose."""
    if estimator.kind == "keypoints":
        return output
    r, t = output
    return torch.einsum("bij,nj->bni", r, model_keypoints) + t[:, None, :]


def default_estimators(data: Prepared) -> list:
    """The two example estimators for ``data``'s object, in preference order: PoseCNN first
    (the more accurate of the two after pre-training on sim in our runs), so the ensemble falls
    back on its corrected estimate when neither is certified."""
    n = len(data.model_keypoints)
    return [PoseCNN(data.diameter, crop=data.crops.shape[-1]), KeypointNet(n, data.diameter)]
