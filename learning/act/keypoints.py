"""Spatial soft-argmax keypoints (Levine et al. 2016, "End-to-end training of deep visuomotor
policies"): each of K feature maps becomes the expected image position of its activation.

A transformer over a coarse feature map has to read an object's place off which cell fired and
the sine encoding of that cell; with the small mock views (a 4.5 cm block is 4 px wide at 128 px,
a stride-16 cell is ~18 cm of table) and a backbone trained from scratch on a few hundred demos,
the absolute grasp point followed the block with a slope of only 0.3. A soft-argmax turns "where
is the red blob" into two numbers directly, at sub-cell precision (the expectation interpolates
between cells), from a finer map (stride 8) than the transformer's tokens.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def spatial_soft_argmax(maps: Tensor, log_temperature: Tensor | None = None) -> Tensor:
    """(B, K, H, W) -> (B, K, 2) expected (x, y) in [-1, 1] (pixel-centre coordinates: -1 is
    the centre of the first column/row, +1 of the last) under softmax(maps / temperature) over
    each map; ``log_temperature`` (K,) or None (temperature 1)."""
    b, k, h, w = maps.shape
    x = maps.flatten(2)
    if log_temperature is not None:
        x = x / log_temperature.exp()[None, :, None]
    p = torch.softmax(x, dim=-1).view(b, k, h, w)
    xs = torch.linspace(-1.0, 1.0, w, device=maps.device, dtype=maps.dtype)
    ys = torch.linspace(-1.0, 1.0, h, device=maps.device, dtype=maps.dtype)
    ex = (p.sum(2) * xs).sum(-1)
    ey = (p.sum(3) * ys).sum(-1)
    return torch.stack([ex, ey], dim=-1)


class KeypointHead(nn.Module):
    """Feature map (B, C, H, W) -> one token (B, d) of its K soft-argmax keypoints: a 3x3
    convolution to K maps, a learned temperature per map, soft-argmax, a linear projection."""

    def __init__(self, channels: int, keypoints: int, d: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, keypoints, 3, padding=1)
        self.log_temperature = nn.Parameter(torch.zeros(keypoints))
        self.proj = nn.Linear(2 * keypoints, d)

    def keypoints(self, features: Tensor) -> Tensor:
        """(B, K, 2) keypoint positions in [-1, 1]."""
        return spatial_soft_argmax(self.conv(features), self.log_temperature)

    def forward(self, features: Tensor) -> Tensor:
        return self.proj(self.keypoints(features).flatten(1))
