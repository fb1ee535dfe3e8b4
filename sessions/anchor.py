"""Where a live session's external camera, robot base and table are, and how it knows.

The external camera ``cam`` is the anchor (DESIGN.md, "Anchor frame"). A session takes its camera
pose in the headset's tracking frame, T_track_cam, from the first of: its ``LiveConfig``, a
simulated world's revealed poses (``hal.base.RevealedPoses``), the current stored ``track_cam``
calibration of the camera (``sessions.calibrations``), a board re-anchor (the board seen by the
RGB-D camera and by the headset's passthrough camera, ``sessions.calibrate.board_track_cam``).
The robot base for collection is stored relative to the camera (``cam_base``), the table plane
comes from the board lying on it. Every source says what it is (``CameraAnchor.text``) so a front
end can show "calibration: touch 4.1 mm, 2 h ago".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.board import DEFAULT_BOARD, BoardDetection, BoardNotFound, BoardSpec, detect_board
from core.poses import invert
from core.rigid_fit import CalibrationError
from hal.base import RgbdCamera
from hal.errors import DeviceError
from hal.types import EgocentricImage, FloatArray, RgbdFrame
from sessions import calibrations
from sessions.base_calibration import load_base
from sessions.calibrate import board_track_cam

#: A later board re-anchor farther than this from the camera pose in use is drift [mm, deg].
DRIFT_MM = 10.0
DRIFT_DEG = 1.0

#: What ``LiveConfig`` names the camera when it names none (the contract's default).
DEFAULT_CAMERA = "camera"

CALIBRATE_CAMERA = "armimic calibrate camera --method touch|board"


@dataclass(frozen=True)
class CameraAnchor:
    """Where T_track_cam (external camera optical frame in the tracking frame [m]) came from.

    source: ``config`` | ``revealed`` (a simulated world's truth) | ``stored`` (a saved
    calibration) | ``board`` (re-anchored from the board this session); method: the calibration's
    (``touch``, ``board``, ...), empty for config / revealed; residual_mm: its rms residual [mm]
    (None where none was measured); made_unix_s: when it was measured [Unix s] (None: never);
    file: the stored calibration's file (None unless stored)."""

    source: str
    T_track_cam: FloatArray
    method: str = ""
    residual_mm: float | None = None
    made_unix_s: float | None = None
    file: str | None = None

    def text(self, now_unix_s: float) -> str:
        """One line for a UI: ``calibration: touch 4.1 mm, 2 h ago``."""
        if self.source == "config":
            return "calibration: given in the session settings"
        if self.source == "revealed":
            return "calibration: the simulated world's own (revealed)"
        age = "" if self.made_unix_s is None else f" {age_text(now_unix_s - self.made_unix_s)} ago"
        residual = "" if self.residual_mm is None else f" {self.residual_mm:.1f} mm"
        if self.source == "board":
            return f"re-anchored from board{residual},{age}".rstrip(",")
        return f"calibration: {self.method}{residual},{age}".rstrip(",")

    def to_dict(self) -> dict[str, Any]:
        """What an episode's metadata stores of it (``EpisodeMeta.camera_calibration``)."""
        return {"source": self.source, "method": self.method, "residual_mm": self.residual_mm,
                "made_unix_s": self.made_unix_s, "file": self.file}  # fmt: skip


def age_text(seconds: float) -> str:
    """An age in the largest whole unit: ``12 s``, ``5 min``, ``2 h``, ``3 d``."""
    s = max(0.0, seconds)
    for unit, size in (("d", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= size:
            return f"{int(s // size)} {unit}"
    return f"{int(s)} s"


def pose_difference(T_a: FloatArray, T_b: FloatArray) -> tuple[float, float]:
    """How far apart two poses are: translation [mm] and rotation angle [deg]."""
    d_mm = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])) * 1000.0
    R = T_a[:3, :3].T @ T_b[:3, :3]
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    return d_mm, math.degrees(math.acos(cos))


def is_drift(T_in_use: FloatArray, T_new: FloatArray) -> bool:
    """True when a re-anchor disagrees with the pose in use by more than DRIFT_MM / DRIFT_DEG."""
    mm, deg = pose_difference(T_in_use, T_new)
    return mm > DRIFT_MM or deg > DRIFT_DEG


def stored_camera(root: Path, camera: str) -> CameraAnchor | None:
    """The current stored ``track_cam`` calibration of ``camera`` as an anchor, or None."""
    cal = calibrations.current(root, "track_cam", camera)
    if cal is None:
        return None
    return CameraAnchor("stored", np.asarray(cal.T, dtype=np.float64), cal.method,
                        cal.residual_mm, cal.created, str(cal.path))  # fmt: skip


def stored_cam_base(root: Path, camera: str) -> FloatArray | None:
    """The robot base in the camera frame for collection, T_cam_base [m]: the current
    ``cam_base`` calibration, else the inverse of the current ``base_cam`` one (the robot
    itself calibrated against the camera), else None."""
    cal = calibrations.current(root, "cam_base", camera)
    if cal is not None:
        return np.asarray(cal.T, dtype=np.float64)
    cal = calibrations.current(root, "base_cam", camera)
    return None if cal is None else invert(np.asarray(cal.T, dtype=np.float64))


def save_cam_base(root: Path, camera: str, T_cam_base: FloatArray) -> Path:
    """Store the grip+joystick base placement relative to the camera (kind ``cam_base``,
    method ``joystick``: placed by eye, no residual)."""
    return calibrations.save_calibration(root, calibrations.CalibrationFile(
        kind="cam_base", camera=camera, method="joystick",
        T=np.asarray(T_cam_base, dtype=np.float64)))  # fmt: skip


def migrate_track_base(root: Path, collection_set: str, camera: str,
                       T_track_cam: FloatArray) -> FloatArray | None:  # fmt: skip
    """The old ``T_track_base`` file of a collection set (``sessions.base_calibration``),
    converted once to a ``cam_base`` calibration with the camera pose it is read with; returns
    T_cam_base [m], None when the set has no old file."""
    T_track_base = load_base(root, collection_set)
    if T_track_base is None:
        return None
    T_cam_base = invert(T_track_cam) @ T_track_base
    save_cam_base(root, camera, T_cam_base)
    return T_cam_base


def board_in_camera(camera: RgbdCamera | None,
                    spec: BoardSpec = DEFAULT_BOARD) -> BoardDetection | None:  # fmt: skip
    """The board in the camera's newest colour frame (T_cam_board [m]), None when there is no
    camera, no frame or no board in it."""
    if camera is None:
        return None
    try:
        return board_in_frame(camera.read_latest(), spec)
    except DeviceError:
        return None


def board_in_frame(frame: RgbdFrame, spec: BoardSpec = DEFAULT_BOARD) -> BoardDetection | None:
    """The board in ``frame``'s colour image, None when it is not seen well enough for a pose."""
    try:
        return detect_board(frame.color, frame.intrinsics, spec)
    except BoardNotFound:
        return None


def table_z_in_base(T_cam_board: FloatArray, T_cam_base: FloatArray) -> float:
    """z of the table top in the robot base frame [m]: the board lies face up on the table, its
    printed surface (board z = 0) is the table plane."""
    return float((invert(T_cam_base) @ T_cam_board)[2, 3])


def reanchor_from_board(frames: Sequence[RgbdFrame], images: Sequence[EgocentricImage],
                        now_unix_s: float,
                        spec: BoardSpec = DEFAULT_BOARD) -> CameraAnchor | None:  # fmt: skip
    """T_track_cam from the board seen in camera ``frames`` and headset ``images``
    (``sessions.calibrate.board_track_cam``); None when the board is not seen in both."""
    try:
        result = board_track_cam(list(frames), list(images), spec)
    except (BoardNotFound, CalibrationError):
        return None
    return CameraAnchor("board", np.asarray(result.T, dtype=np.float64), "board",
                        result.residual_mm, now_unix_s)  # fmt: skip
