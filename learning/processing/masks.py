"""Masks of the robot and of the operator's hand and arm in a camera image.

The robot mask is exact for the collision geometry: every pixel whose ray passes through one of
the robot's capsules (``core.camera.robot_mask``: a ray cast, not an approximation of the
projection). The hand/arm mask comes from a pluggable :class:`Segmenter`; the default one uses
the tracked hand joints plus depth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from core.camera import View, capsule_depth
from learning.processing.geometry import Segment

FloatArray = NDArray[np.float64]
Mask = NDArray[np.bool_]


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
