"""What the mock world offers calibration: the printed board on its table, a ChArUco plate on
the gripper, a scripted freedrive of the arm onto the board points, and arm poses for hand-eye.

Frames follow ``core.board``: the board frame has its origin at the first chessboard corner and
z pointing INTO the sheet (down into the table); the gripper plate's frame is the same
convention (origin at its chessboard's first outer corner, z into the plate). All poses are
4x4 [m] in world (the mock headset's track frame).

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
    GRIPPER_PLATE,
    BoardSpec,
    PlateSpec,
    board_texture,
    plate_origin_m,
    plate_texture,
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
#: Texture resolution of the rendered sheet and plate [px/m] (0.25 mm texels).
TEXTURE_PX_PER_M = 4000.0


def _plate_mount(plate: PlateSpec) -> FloatArray:
    """T_tool0_plate: the plate flat on the gripper body's -y side, 6 mm proud of it, facing out
    (plate z = tool0 +y, into the body), its x along tool0 x, its centre 45 mm below the flange."""
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    centre = np.array([plate.squares_x, plate.squares_y, 0.0]) * plate.square_m / 2
    return pose(R, np.array([0.0, -(GRIPPER.body_radius + 0.006), 0.045]) - R @ centre)


#: The gripper plate (``core.board.GRIPPER_PLATE``) in tool0.
T_TOOL0_PLATE = _plate_mount(GRIPPER_PLATE)
T_TOOL0_PLATE.setflags(write=False)
#: The pointer the freedrive touches the board with: the closed fingertips' end, in tool0 (a
#: TCP for ``core.kinematics.fk``), 10 mm beyond the grasp TCP.
POINTER_TCP = translation(0.0, 0.0, GRIPPER.body_length + GRIPPER.finger_length)
POINTER_TCP.setflags(write=False)


@dataclass(frozen=True)
class MockTruth:
    """The mock world's true set-up, for CLI reports and tests only (never for sessions):
    robot base, external camera (optical frame), the board and the gripper plate's mount in
    world / tool0, 4x4 [m]."""

    T_world_base: FloatArray
    T_world_cam: FloatArray
    T_world_board: FloatArray
    T_tool0_plate: FloatArray
    board: BoardSpec
    plate: PlateSpec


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
def _plate_mips(plate: PlateSpec) -> tuple[F32, ...]:
    return mipmaps(plate_texture(plate, TEXTURE_PX_PER_M))


def board_primitive(T_world_board: FloatArray, spec: BoardSpec = DEFAULT_BOARD) -> TexturedQuad:
    """The printed sheet as the renderer draws it."""
    return TexturedQuad(T_world_board.copy(), _board_mips(spec), TEXTURE_PX_PER_M,
                        texture_origin_m(spec))  # fmt: skip


def plate_primitive(T_world_tool0: FloatArray) -> TexturedQuad:
    """The gripper plate (GRIPPER_PLATE at T_TOOL0_PLATE) where the flange is now."""
    return TexturedQuad(T_world_tool0 @ T_TOOL0_PLATE, _plate_mips(GRIPPER_PLATE),
                        TEXTURE_PX_PER_M, plate_origin_m(GRIPPER_PLATE))  # fmt: skip


def board_points_world(T_world_board: FloatArray, points_board: FloatArray) -> FloatArray:
    """(N, 3) board points [m] in world."""
    P = np.asarray(points_board, dtype=np.float64).reshape(-1, 3)
    return np.asarray(P @ T_world_board[:3, :3].T + T_world_board[:3, 3])


# ----------------------------------------------------------------------- hand-eye poses
#: A hand-eye pose turns the plate within this angle [deg] of the line to the camera and keeps
#: it within this range [m] of it: at 640x480 (f ~ 615 px) the plate's 15 mm markers are then
#: >= ~7 px across, enough to be decoded.
HANDEYE_MAX_FACING_DEG = 35.0
HANDEYE_MAX_RANGE_M = 0.95
#: Candidate tool0 positions, relative to the base (dx, dy) [m], and tool-axis tilts about world
#: x and y [deg], each tilt once (the plate turned to the camera, two poses with one tilt differ
#: by only a few degrees); tried in order, heights cycling.
_HANDEYE_OFFSETS = ((-0.24, 0.10), (-0.16, 0.04), (-0.10, 0.28), (-0.20, 0.30), (-0.04, 0.30),
                    (-0.24, 0.10), (0.00, 0.20), (-0.08, 0.12), (-0.16, 0.04), (0.04, 0.30),
                    (-0.20, 0.30), (-0.10, 0.28), (0.00, 0.20), (-0.24, 0.10))  # fmt: skip
_HANDEYE_TILTS = ((20, 0), (0, -20), (15, 15), (15, -15), (0, -25), (30, 5), (25, -15),
                  (-15, -15), (8, 8), (-8, -28), (10, -30), (30, -5), (5, -10),
                  (-10, -5))  # fmt: skip
_HANDEYE_HEIGHTS = (0.30, 0.36, 0.42, 0.33, 0.39)  # tool0 [m]: the fingertips 0.16 m lower


def handeye_poses(T_world_base: FloatArray, T_world_cam: FloatArray,
                  n: int = 10) -> list[FloatArray]:  # fmt: skip
    """``n`` distinct arm configurations [rad] (>= 8 for a hand-eye solve) over the table, the
    gripper plate turned towards the camera, with tilts about different axes so the rotations
    between them are well spread. Each is reachable, faces the plate within
    HANDEYE_MAX_FACING_DEG of the camera and keeps it within HANDEYE_MAX_RANGE_M; raises
    ValueError when fewer than ``n`` are found."""
    if n < 1:
        raise ValueError(f"handeye_poses: n must be >= 1, got {n}")
    base_xy = T_world_base[:2, 3]
    cam = T_world_cam[:3, 3]
    centre = np.array([GRIPPER_PLATE.squares_x, GRIPPER_PLATE.squares_y, 0.0]) * (
        GRIPPER_PLATE.square_m / 2)  # fmt: skip
    out: list[FloatArray] = []
    for i, ((dx, dy), (ax, ay)) in enumerate(zip(_HANDEYE_OFFSETS, _HANDEYE_TILTS, strict=True)):
        p = np.array([base_xy[0] + dx, base_xy[1] + dy, _HANDEYE_HEIGHTS[i % 5]])
        down = axis_angle(np.array([1.0, 0.0, 0.0]), np.deg2rad(ax)) @ axis_angle(
            np.array([0.0, 1.0, 0.0]), np.deg2rad(ay)) @ np.array([0.0, 0.0, -1.0])  # fmt: skip
        # plate normal (-y of tool0) towards the camera, in the plane normal to the tool axis
        to_cam = cam - p
        face = to_cam - (to_cam @ down) * down
        face /= np.linalg.norm(face)
        y = -face
        R = np.column_stack([np.cross(y, down), y, down])
        T_world_plate = pose(R, p) @ T_TOOL0_PLATE
        sight = cam - T_world_plate[:3, :3] @ centre - T_world_plate[:3, 3]
        dist = float(np.linalg.norm(sight))
        facing = np.degrees(np.arccos(-T_world_plate[:3, 2] @ sight / dist))
        if facing > HANDEYE_MAX_FACING_DEG or dist > HANDEYE_MAX_RANGE_M:
            continue
        # elbow up, the posture nearest home: joint moves between these stay above the table
        q = start_solution(inv(T_world_base) @ pose(R, p), None)
        if q is None:
            continue
        out.append(np.asarray(q, dtype=np.float64))
        if len(out) == n:
            return out
    raise ValueError(f"handeye_poses: only {len(out)} of {n} poses reachable with the plate "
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
