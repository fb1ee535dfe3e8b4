"""Pinhole camera geometry: rays through pixels, projection, capsule ray casts and images.

Used by processing (robot and hand masks) and by the safety gate's environment (what the camera
sees of the robot, ``sessions.robot_environment``).

Camera frame: the OpenCV optical frame (x right, y down, z forward). Pixel (u, v) has its centre at
integer coordinates, as OpenCV's projection.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Mask = NDArray[np.bool_]
#: A capsule (p0 (3,), p1 (3,), radius) [m]: the points within radius of segment p0-p1.
Capsule = tuple[FloatArray, FloatArray, float]


@dataclass(frozen=True)
class View:
    """One camera at one instant: K (3,3) [px] for an image of hw = (H, W), T_world_cam 4x4."""

    K: FloatArray
    hw: tuple[int, int]
    T_world_cam: FloatArray

    def resized(self, hw: tuple[int, int]) -> View:
        """The same camera for an image resized to ``hw`` (intrinsics scaled)."""
        sy, sx = hw[0] / self.hw[0], hw[1] / self.hw[1]
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return View(K, hw, self.T_world_cam)

    @cached_property
    def T_cam_world(self) -> FloatArray:
        return np.asarray(np.linalg.inv(self.T_world_cam))

    def to_cam(self, p_world: FloatArray) -> FloatArray:
        """Points (..., 3) in world -> camera frame."""
        T = self.T_cam_world
        return np.asarray(p_world) @ T[:3, :3].T + T[:3, 3]


def pixel_rays(K: FloatArray, hw: tuple[int, int]) -> FloatArray:
    """Unit ray directions (H, W, 3) through each pixel centre, camera frame (read-only)."""
    return _pixel_rays(tuple(np.asarray(K, np.float64).ravel().tolist()), tuple(hw))


@lru_cache(maxsize=16)
def _pixel_rays(k: tuple[float, ...], hw: tuple[int, int]) -> FloatArray:
    K = np.asarray(k).reshape(3, 3)
    h, w = hw
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d.setflags(write=False)
    return d


def project(K: FloatArray, p_cam: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Pixel coordinates (N, 2) of points (N, 3) in the camera frame, and which are in front."""
    p = np.atleast_2d(np.asarray(p_cam, np.float64))
    z = p[:, 2]
    front = z > 1e-6
    zs = np.where(front, z, 1.0)
    uv = np.stack([K[0, 0] * p[:, 0] / zs + K[0, 2], K[1, 1] * p[:, 1] / zs + K[1, 2]], axis=1)
    return uv, front


def ray_capsule_depth(
    rays: FloatArray, p0: FloatArray, p1: FloatArray, radius: float
) -> FloatArray:
    """Depth z [m] where each ray (H, W, 3, unit, from the camera centre) passes a capsule.

    The capsule is the set of points within ``radius`` [m] of segment p0-p1 (camera frame). The
    depth is that of the ray's point closest to the segment (within ``radius`` of the surface);
    rays that miss, or pass it behind the camera, get +inf.
    """
    a = np.asarray(p0, np.float64)
    u = np.asarray(p1, np.float64) - a
    c = float(u @ u)
    b = rays @ u
    e = rays @ a
    f = float(u @ a)
    if c < 1e-12:
        s = np.zeros_like(b)
    else:
        denom = np.maximum(c - b * b, 1e-12)
        s = np.clip((e * b - f) / denom, 0.0, 1.0)
    t = np.maximum(e + s * b, 0.0)
    if c >= 1e-12:
        s = np.clip((t * b - f) / c, 0.0, 1.0)
        t = np.maximum(e + s * b, 0.0)
    closest = a + s[..., None] * u
    dist = np.linalg.norm(t[..., None] * rays - closest, axis=-1)
    hit = (dist <= radius) & (t > 0.0)
    return np.where(hit, t * rays[..., 2], np.inf)


_CUBE = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T.astype(np.float64)


def capsule_pixel_box(
    K: FloatArray, hw: tuple[int, int], p0: FloatArray, p1: FloatArray, radius: float
) -> tuple[int, int, int, int] | None:
    """Pixel rows/cols (v0, v1, u0, u1), end-exclusive, that contain the capsule's image.

    The capsule lies inside the cubes of half-size ``radius`` around its endpoints' hull, whose
    image is the hull of the projected cube corners. None: entirely behind the camera; the whole
    image when it reaches the camera plane.
    """
    h, w = hw
    corners = _CUBE * radius
    pts = np.vstack([np.asarray(p0) + corners, np.asarray(p1) + corners])
    if np.all(pts[:, 2] <= 0):
        return None
    if np.any(pts[:, 2] <= 1e-3):
        return 0, h, 0, w
    uv, _ = project(K, pts)
    u0, v0 = np.floor(uv.min(0)).astype(int) - 1
    u1, v1 = np.ceil(uv.max(0)).astype(int) + 2
    u0, u1 = max(u0, 0), min(u1, w)
    v0, v1 = max(v0, 0), min(v1, h)
    if u0 >= u1 or v0 >= v1:
        return None
    return int(v0), int(v1), int(u0), int(u1)


def capsule_depth(view: View, capsules: Sequence[Capsule], scale: float = 1.0) -> FloatArray:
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


def robot_mask(view: View, capsules: Sequence[Capsule]) -> Mask:
    """Pixels covered by the robot's capsules (world frame) in ``view``."""
    return np.isfinite(capsule_depth(view, capsules))


def dilate(mask: Mask, px: int) -> Mask:
    """``mask`` grown by ``px`` pixels in every direction (a disc of that radius); px 0: as is."""
    if px < 0:
        raise ValueError(f"px must be >= 0, got {px}")
    if px == 0:
        return mask.copy()
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return np.asarray(cv2.dilate(mask.astype(np.uint8), disc) > 0)
