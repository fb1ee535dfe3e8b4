"""Masks of the robot and of the operator's hand and arm in a camera image.

The robot mask is exact for the collision geometry: every pixel whose ray passes through one of
the robot's capsules (ray cast, not an approximation of the projection). The hand/arm mask comes
from a pluggable :class:`Segmenter`; the default one uses the tracked hand joints plus depth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from learning.processing.camera import View, capsule_pixel_box, pixel_rays, ray_capsule_depth
from learning.processing.geometry import Segment

FloatArray = NDArray[np.float64]
Mask = NDArray[np.bool_]


def capsule_depth(view: View, capsules: Sequence[Segment], scale: float = 1.0) -> FloatArray:
    """Nearest depth [m] at which each pixel's ray meets any capsule (radius x scale); inf: none."""
    rays = pixel_rays(view.K, view.hw)
    depth = np.full(view.hw, np.inf)
    for p0, p1, r in capsules:
        a, b = view.to_cam(p0), view.to_cam(p1)
        box = capsule_pixel_box(view.K, view.hw, a, b, r * scale)
        if box is None:
            continue
        v0, v1, u0, u1 = box
        hit = ray_capsule_depth(rays[v0:v1, u0:u1], a, b, r * scale)
        depth[v0:v1, u0:u1] = np.minimum(depth[v0:v1, u0:u1], hit)
    return depth


def robot_mask(view: View, capsules: Sequence[Segment]) -> Mask:
    """Pixels covered by the robot's capsules (world frame) in ``view``."""
    return np.isfinite(capsule_depth(view, capsules))


class Segmenter(Protocol):
    """Finds the operator's hand and arm. ``capsules``: the tracked hand/arm geometry in world
    (a prior; a learned model may refine or ignore it); depth_m (H, W) [m], 0 = no reading."""

    def hand_mask(
        self,
        image: NDArray[np.uint8],
        depth_m: FloatArray | None,
        view: View,
        capsules: Sequence[Segment],
    ) -> Mask: ...


@dataclass(frozen=True)
class GeometricSegmenter:
    """Hand mask from the tracked joints: pixels inside the capsules, plus pixels inside capsules
    inflated by ``margin`` whose measured depth agrees with the capsule's within ``depth_tol`` [m]
    (what tracking error left outside the tight capsules, without grabbing the background)."""

    margin: float = 1.6
    depth_tol: float = 0.05

    def hand_mask(
        self,
        image: NDArray[np.uint8],
        depth_m: FloatArray | None,
        view: View,
        capsules: Sequence[Segment],
    ) -> Mask:
        if not capsules:
            return np.zeros(view.hw, dtype=bool)
        tight = np.isfinite(capsule_depth(view, capsules))
        if depth_m is None:
            return tight
        loose = capsule_depth(view, capsules, self.margin)
        agree = (depth_m > 0) & np.isfinite(loose) & (np.abs(depth_m - loose) < self.depth_tol)
        return tight | agree


def dilate(mask: Mask, px: int) -> Mask:
    """``mask`` grown by ``px`` pixels in every direction (a disc of that radius); px 0: as is."""
    if px < 0:
        raise ValueError(f"px must be >= 0, got {px}")
    if px == 0:
        return mask.copy()
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return np.asarray(cv2.dilate(mask.astype(np.uint8), disc) > 0)
