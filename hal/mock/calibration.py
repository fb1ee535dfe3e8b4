"""What the mock world offers calibration: the printed board on its table, a marker on the
gripper, a scripted freedrive of the arm onto the board points, and arm poses for hand-eye.

Frames follow ``core.board``: the board frame has its origin at the first chessboard corner and
z pointing INTO the sheet (down into the table); the marker frame has its origin at the marker's
centre, z into the plate. All poses are 4x4 [m] in world (the mock headset's track frame).

The world keeps these poses to itself when ``reveal_calibration`` is false; only
``MockWorld.truth()`` (CLI reports and tests) hands them out then.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from core.board import (
    DEFAULT_BOARD,
    GRIPPER_MARKER,
    BoardSpec,
    MarkerSpec,
    board_texture,
    marker_texture,
    texture_origin_m,
)
from core.ik import ik_solutions, start_solution
from core.kinematics import fk
from core.poses import translation
from core.robot import GRIPPER
from hal.mock.geometry import axis_angle, inv, pose, rot_z
from hal.mock.motion import min_jerk
from hal.mock.render import F32, TexturedQuad, mipmaps
from hal.types import FloatArray

#: Nominal centre (x, y) [m] of the printed sheet on the table: beside the robot base on the
#: operator's left, clear of the task ROIs, inside the external camera's view and the arm's reach.
BOARD_CENTER_XY = (0.16, 0.28)
#: Per-world placement jitter of the sheet: position [m] and yaw [deg].
BOARD_JITTER_M, BOARD_JITTER_DEG = 0.01, 5.0
#: The sheet's printed surface above the table top [m] (paper on the table; no z-fighting).
BOARD_LIFT_M = 0.0003
#: Texture resolution of the rendered sheet and marker [px/m] (0.25 mm texels).
TEXTURE_PX_PER_M = 4000.0
#: The gripper marker's quiet zone around the black square [m].
MARKER_QUIET_M = 0.008
#: The marker plate on the gripper, in tool0: on the body's -y side, facing out (-y of tool0).
T_TOOL0_MARKER = pose(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
                      (0.0, -(GRIPPER.body_radius + 0.006), 0.045))  # fmt: skip
#: The pointer the freedrive touches the board with: the closed fingertips' end, in tool0 (a
#: TCP for ``core.kinematics.fk``), 10 mm beyond the grasp TCP.
POINTER_TCP = translation(0.0, 0.0, GRIPPER.body_length + GRIPPER.finger_length)
POINTER_TCP.setflags(write=False)


@dataclass(frozen=True)
class MockTruth:
    """The mock world's true set-up, for CLI reports and tests only (never for sessions):
    robot base, external camera (optical frame), the board and the gripper marker's mount in
    world / tool0, 4x4 [m]."""

    T_world_base: FloatArray
    T_world_cam: FloatArray
    T_world_board: FloatArray
    T_tool0_marker: FloatArray
    board: BoardSpec
    marker: MarkerSpec


def board_pose(rng: np.random.Generator, spec: BoardSpec = DEFAULT_BOARD) -> FloatArray:
    """T_world_board of the sheet lying face up: board z down, the sheet's long side along world
    x, jittered by BOARD_JITTER_M / BOARD_JITTER_DEG."""
    R = rot_z(np.deg2rad(rng.uniform(-BOARD_JITTER_DEG, BOARD_JITTER_DEG))) @ np.array(
        [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    )
    x0, y0 = texture_origin_m(spec)
    w, h = spec.size_m
    centre_board = np.array([x0 + w / 2, y0 + h / 2, 0.0])
    centre = np.array([*BOARD_CENTER_XY, BOARD_LIFT_M])
    centre[:2] += rng.uniform(-BOARD_JITTER_M, BOARD_JITTER_M, 2)
    return pose(R, centre - R @ centre_board)


def board_footprint(T_world_board: FloatArray, spec: BoardSpec = DEFAULT_BOARD,
                    margin_m: float = 0.0) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Axis-aligned (xy_min, xy_max) [m] in world of the sheet grown by ``margin_m``."""
    x0, y0 = texture_origin_m(spec)
    w, h = spec.size_m
    c = np.array([[x0, y0, 0], [x0 + w, y0, 0], [x0 + w, y0 + h, 0], [x0, y0 + h, 0], [0, 0, 0]])
    xy = (c[:4] @ T_world_board[:3, :3].T + T_world_board[:3, 3])[:, :2]
    return xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m


@lru_cache(maxsize=4)
def _board_mips(spec: BoardSpec) -> tuple[F32, ...]:
    return mipmaps(board_texture(spec, TEXTURE_PX_PER_M))


@lru_cache(maxsize=4)
def _marker_mips(marker: MarkerSpec) -> tuple[F32, ...]:
    return mipmaps(marker_texture(marker, TEXTURE_PX_PER_M, MARKER_QUIET_M))


def board_primitive(T_world_board: FloatArray, spec: BoardSpec = DEFAULT_BOARD) -> TexturedQuad:
    """The printed sheet as the renderer draws it."""
    return TexturedQuad(T_world_board.copy(), _board_mips(spec), TEXTURE_PX_PER_M,
                        texture_origin_m(spec))  # fmt: skip


def marker_primitive(T_world_tool0: FloatArray,
                     marker: MarkerSpec = GRIPPER_MARKER) -> TexturedQuad:  # fmt: skip
    """The gripper marker plate (marker + quiet zone) where the flange is now."""
    half = marker.size_m / 2 + MARKER_QUIET_M
    return TexturedQuad(T_world_tool0 @ T_TOOL0_MARKER, _marker_mips(marker),
                        TEXTURE_PX_PER_M, (-half, -half))  # fmt: skip


def board_points_world(T_world_board: FloatArray, points_board: FloatArray) -> FloatArray:
    """(N, 3) board points [m] in world."""
    P = np.asarray(points_board, dtype=np.float64).reshape(-1, 3)
    return np.asarray(P @ T_world_board[:3, :3].T + T_world_board[:3, 3])


# ----------------------------------------------------------------------- hand-eye poses
def handeye_poses(T_world_base: FloatArray, T_world_cam: FloatArray,
                  n: int = 10) -> list[FloatArray]:  # fmt: skip
    """``n`` distinct arm configurations [rad] (>= 8 for a hand-eye solve) over the table, the
    gripper marker turned towards the camera, with tilts about different axes so the rotations
    between them are well spread. Each is reachable and faces the marker within 60 deg of the
    camera; raises ValueError when fewer than ``n`` are found."""
    if n < 1:
        raise ValueError(f"handeye_poses: n must be >= 1, got {n}")
    base_xy = T_world_base[:2, 3]
    cam = T_world_cam[:3, 3]
    out: list[FloatArray] = []
    offsets = [(-0.24, 0.10), (-0.20, 0.22), (-0.10, 0.28), (-0.28, -0.02), (-0.14, 0.16),
               (-0.22, -0.12), (-0.06, 0.22), (-0.30, 0.14), (-0.16, 0.04), (-0.12, 0.30),
               (-0.26, 0.20), (-0.18, -0.06)]  # fmt: skip
    tilts = [(20, 0), (0, 20), (-20, 0), (0, -20), (15, 15), (-15, 15), (15, -15), (-15, -15),
             (25, 5), (5, 25), (-25, -5), (-5, -25)]  # fmt: skip
    heights = [0.30, 0.36, 0.42, 0.33, 0.39]  # tool0 [m]: the fingertips 0.16 m lower
    for i, ((dx, dy), (ax, ay)) in enumerate(zip(offsets, tilts, strict=True)):
        p = np.array([base_xy[0] + dx, base_xy[1] + dy, heights[i % len(heights)]])
        down = axis_angle(np.array([1.0, 0.0, 0.0]), np.deg2rad(ax)) @ axis_angle(
            np.array([0.0, 1.0, 0.0]), np.deg2rad(ay)) @ np.array([0.0, 0.0, -1.0])  # fmt: skip
        # marker normal (-y of tool0) towards the camera, in the plane normal to the tool axis
        to_cam = cam - p
        face = to_cam - (to_cam @ down) * down
        face /= np.linalg.norm(face)
        y = -face
        R = np.column_stack([np.cross(y, down), y, down])
        T_world_tool0 = pose(R, p)
        normal = T_world_tool0[:3, :3] @ T_TOOL0_MARKER[:3, 2]  # into the plate
        if -normal @ (to_cam / np.linalg.norm(to_cam)) < np.cos(np.deg2rad(60)):
            continue
        # elbow up, the posture nearest home: joint moves between these stay above the table
        q = start_solution(inv(T_world_base) @ T_world_tool0, None)
        if q is None:
            continue
        out.append(np.asarray(q, dtype=np.float64))
        if len(out) == n:
            return out
    raise ValueError(f"handeye_poses: only {len(out)} of {n} poses reachable with the marker "
                     "facing the camera")  # fmt: skip


# ------------------------------------------------------------------ freedrive routine
#: Freedrive speeds: joint-space travel between points [rad/s of the largest joint], the final
#: descent onto a point [m/s], and how long the person holds still before and after confirming.
FREEDRIVE_JOINT_SPEED = 0.6
FREEDRIVE_DESCENT_M_S = 0.03
FREEDRIVE_SETTLE_S, FREEDRIVE_HOLD_S = 0.5, 0.3
#: Hover height [m] above a point before the descent onto it.
FREEDRIVE_HOVER_M = 0.04


@dataclass
class _Segment:
    q0: FloatArray
    q1: FloatArray
    duration_s: float
    confirm: int | None  # board point confirmed when this (still) segment ends


class FreedriveGuide:
    """The mock person guiding the arm in freedrive: puts the pointer tip (``POINTER_TCP``)
    on each point in turn (above it, a slow descent, still for FREEDRIVE_SETTLE_S), then
    confirms it, as a person presses the console's confirm key, and lifts off to the next.

    ``begin(points_world, q_now)`` starts; the world steps it and sets the arm's joints.
    ``take_confirmation()`` returns the index of a point confirmed since the last call (each
    once, in order), else None; ``active`` is False once the arm is back above the last point.
    """

    def __init__(self, T_world_base: FloatArray) -> None:
        self._T_base_world = inv(T_world_base)
        self._segments: list[_Segment] = []
        self._t_s = 0.0
        self._confirmed: list[int] = []
        self.confirmations = 0

    @property
    def active(self) -> bool:
        return bool(self._segments)

    def begin(self, points_world: Sequence[FloatArray] | FloatArray, q_now: FloatArray) -> None:
        """Plan the routine over ``points_world`` (N, 3) [m] from joints ``q_now`` [rad]; raises
        ValueError naming a point the pointer cannot reach pointing down."""
        pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            raise ValueError("freedrive: no points to touch")
        q = np.asarray(q_now, dtype=np.float64).copy()
        segments: list[_Segment] = []
        for i, p in enumerate(pts):
            hover = self._ik(p + np.array([0.0, 0.0, FREEDRIVE_HOVER_M]), q, i)
            on = self._ik(p, hover, i)
            travel = float(np.abs(hover - q).max()) / FREEDRIVE_JOINT_SPEED
            segments += [
                _Segment(q, hover, max(travel, 0.8), None),
                _Segment(hover, on, FREEDRIVE_HOVER_M / FREEDRIVE_DESCENT_M_S, None),
                _Segment(on, on, FREEDRIVE_SETTLE_S, i),
                _Segment(on, on, FREEDRIVE_HOLD_S, None),
                _Segment(on, hover, 0.8, None),
            ]
            q = hover
        self._segments, self._t_s, self._confirmed = segments, 0.0, []

    def _ik(self, p_world: FloatArray, q_ref: FloatArray, i: int) -> FloatArray:
        # pointer straight down, the gripper's x along world y as in the task grasps
        T_world_tip = pose(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), p_world)
        sols = ik_solutions(self._T_base_world @ T_world_tip, POINTER_TCP, q_ref=q_ref)
        if len(sols) == 0:
            raise ValueError(f"freedrive: board point {i + 1} at {np.round(p_world, 3)} m is out "
                             "of the arm's reach")  # fmt: skip
        return np.asarray(sols[int(np.argmin(np.abs(sols - q_ref).max(axis=1)))])

    def step(self, dt_s: float) -> FloatArray | None:
        """Advance ``dt_s`` [s]; the joints [rad] the person holds the arm at, None when idle."""
        if not self._segments:
            return None
        self._t_s += dt_s
        seg = self._segments[0]
        while self._t_s >= seg.duration_s:
            self._t_s -= seg.duration_s
            if seg.confirm is not None:
                self._confirmed.append(seg.confirm)
                self.confirmations += 1
            self._segments.pop(0)
            if not self._segments:
                return seg.q1.copy()
            seg = self._segments[0]
        s = min_jerk(self._t_s / seg.duration_s)
        return np.asarray(seg.q0 + s * (seg.q1 - seg.q0))

    def take_confirmation(self) -> int | None:
        """The index (0-based, in ``begin``'s order) of the oldest unread confirmed point."""
        return self._confirmed.pop(0) if self._confirmed else None


def pointer_tip_world(T_world_base: FloatArray, q: FloatArray) -> FloatArray:
    """The pointer tip (``POINTER_TCP``) in world [m] at joints ``q``."""
    return np.asarray((T_world_base @ fk(q, POINTER_TCP))[:3, 3])
