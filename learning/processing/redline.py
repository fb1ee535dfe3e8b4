"""Drawing the red line (the arm's common stand-in for human and robot) into an image."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import View, project

FloatArray = NDArray[np.float64]

RED = (255, 0, 0)
NEAR = 0.02


def line_pixels(
    view: View, p0_world: FloatArray, p1_world: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """Endpoints [px] of the segment's image, clipped to z >= NEAR [m]; None when behind."""
    a, b = view.to_cam(p0_world), view.to_cam(p1_world)
    if a[2] < NEAR and b[2] < NEAR:
        return None
    if a[2] < NEAR or b[2] < NEAR:
        s = (NEAR - a[2]) / (b[2] - a[2])
        cut = a + s * (b - a)
        a, b = (cut, b) if a[2] < NEAR else (a, cut)
    uv, _ = project(view.K, np.stack([a, b]))
    return uv[0], uv[1]


def line_thickness(hw: tuple[int, int]) -> int:
    """Line width [px]: ~1/64 of the image width, at least 2."""
    return max(2, round(hw[1] / 64))


def draw_red_line(
    image: NDArray[np.uint8], view: View, p0_world: FloatArray, p1_world: FloatArray
) -> NDArray[np.uint8]:
    """Draw the segment p0-p1 (world) in red into a copy of ``image`` (H, W, 3 RGB)."""
    out = image.copy()
    ends = line_pixels(view, p0_world, p1_world)
    if ends is None:
        return out
    (u0, v0), (u1, v1) = ends
    lim = 4 * max(view.hw)
    pts = [int(np.clip(round(x), -lim, lim)) for x in (u0, v0, u1, v1)]
    cv2.line(out, (pts[0], pts[1]), (pts[2], pts[3]), RED, line_thickness(view.hw), cv2.LINE_AA)
    return out
