"""Least-squares rigid fit of two point sets (Kabsch / Umeyama without scale).

Used by every touch calibration: the same physical points measured in two frames (board points in
the camera frame from PnP, fingertips in the headset's tracking frame; or TCP tips in the robot
base frame) give the transform between the frames and a residual per point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.poses import FloatArray

#: A fit needs at least this many point pairs: 3 non-collinear points fix a pose exactly, the
#: fourth is what makes the residual say anything about the measurement.
MIN_POINTS = 4
#: The centred source cloud must spread at least this far [m] (RMS) along its second principal
#: axis; below it the points are (nearly) on one line and the rotation about it is not determined.
MIN_SPREAD_M = 0.005


class CalibrationError(ValueError):
    """A calibration could not be computed from the data given; the message says what was wrong
    and, where it helps, what would have been valid."""


@dataclass(frozen=True)
class RigidFit:
    """Result of :func:`fit_rigid`.

    T_dst_src: the source frame in the destination frame (4x4 [m]), ``dst ≈ T_dst_src @ src``.
    residuals_m: per point distance ||T_dst_src @ src_i - dst_i|| [m]. rms_m: their RMS [m].
    """

    T_dst_src: FloatArray
    residuals_m: FloatArray
    rms_m: float


def fit_rigid(src: object, dst: object) -> RigidFit:
    """Rotation and translation (no scale) minimising sum ||R src_i + t - dst_i||^2.

    src, dst: (N, 3) matching points [m] in the source and destination frames, N >= MIN_POINTS.
    Raises CalibrationError for too few points, mismatched shapes, non-finite entries, or points
    that are coincident or collinear (second principal spread below MIN_SPREAD_M).
    """
    a = _points(src, "source")
    b = _points(dst, "destination")
    if a.shape != b.shape:
        raise CalibrationError(
            f"source has {len(a)} points, destination {len(b)}: they must pair up"
        )
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ca, b - cb
    for name, centred in (("source", A), ("destination", B)):
        spread = np.linalg.svd(centred, compute_uv=False) / np.sqrt(len(a))
        if spread[1] < MIN_SPREAD_M:
            raise CalibrationError(
                f"the {len(a)} {name} points are coincident or on one line (spread across it "
                f"{spread[1] * 1000:.1f} mm, need >= {MIN_SPREAD_M * 1000:.0f} mm): use points "
                "that span an area, e.g. the board's corners"
            )
    U, _, Vt = np.linalg.svd(B.T @ A)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    R = U @ D @ Vt
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cb - R @ ca
    residuals = np.linalg.norm(a @ R.T + T[:3, 3] - b, axis=1)
    return RigidFit(T, residuals, float(np.sqrt(np.mean(residuals**2))))


def _points(p: object, name: str) -> FloatArray:
    arr = np.asarray(p, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise CalibrationError(f"{name} points must have shape (N, 3), got {arr.shape}")
    if len(arr) < MIN_POINTS:
        raise CalibrationError(
            f"{len(arr)} point(s) given, a rigid fit needs at least {MIN_POINTS}"
        )
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise CalibrationError(f"{name} points {bad.tolist()} are not finite (NaN or inf)")
    return arr
