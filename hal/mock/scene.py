"""The static scene (table, floor) and the seeded randomisation of an episode's initial state."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hal.mock.calibration import BOARD_CENTER_XY, BOARD_JITTER_M
from hal.mock.geometry import look_at, pose, rot_z
from hal.mock.objects import SimObject
from hal.mock.tasks import ROIS, TASK_OBJECTS, check_task, roi
from hal.types import FloatArray

#: Table top: the plane z = 0 of world, centre (x, y) and half sizes [m]; legs down to the floor.
TABLE_CENTER = (0.0, 0.0)
TABLE_HALF = (0.40, 0.55)
TABLE_HEIGHT = 0.75
FLOOR_Z = -TABLE_HEIGHT

#: Nominal robot base on the table, facing the operator (-x) [m].
BASE_NOMINAL_XY = (0.12, 0.0)

#: Half sizes (x, y) [m] of the area no clutter box centre enters around the board's nominal
#: centre: the sheet (long side along x) turned by up to its yaw jitter, its position jitter, and
#: 6.5 cm (more than the largest box's half diagonal).
BOARD_KEEP_OUT_HALF = (0.14 + BOARD_JITTER_M + 0.065, 0.112 + BOARD_JITTER_M + 0.065)

#: Default object colours (RGB) and the palette drawn from when colours are randomised.
DEFAULT_COLORS = {
    "block": (200, 40, 40),
    "bowl_middle": (40, 90, 200),
    "bowl_left": (230, 180, 30),
    "bowl_right": (40, 160, 70),
}
PALETTE = (
    (200, 40, 40), (40, 90, 200), (230, 180, 30), (40, 160, 70), (150, 60, 170),
    (240, 120, 20), (20, 170, 170), (230, 90, 150), (120, 80, 40), (90, 90, 90),
)  # fmt: skip
TABLE_COLOR = (176, 146, 108)
FLOOR_COLOR = (92, 92, 100)


def on_table(xy: FloatArray, margin: float = 0.0) -> bool:
    """True when the point (x, y) [m] lies over the table top."""
    return bool(
        abs(xy[0] - TABLE_CENTER[0]) <= TABLE_HALF[0] - margin
        and abs(xy[1] - TABLE_CENTER[1]) <= TABLE_HALF[1] - margin
    )


@dataclass(frozen=True, slots=True)
class Clutter:
    """A static distractor box on the table: pose of its bottom centre, size [m], colour."""

    T_world: FloatArray
    size: tuple[float, float, float]
    color: tuple[int, int, int]


def random_objects(task: str, rng: np.random.Generator, randomize_colors: bool) -> list[SimObject]:
    """Task objects at random poses inside their start ROIs (upright, random yaw)."""
    out = []
    colors = list(PALETTE)
    rng.shuffle(colors)
    for i, (name, (shape, roi_name)) in enumerate(TASK_OBJECTS[check_task(task)].items()):
        r = roi(task, roi_name)
        slack = np.maximum(np.array(r.half) - 0.5 * shape.footprint_radius, 0.0)
        xy = np.array(r.center) + rng.uniform(-slack, slack)
        T = pose(rot_z(rng.uniform(-np.pi, np.pi)), (xy[0], xy[1], 0.0))
        color = colors[i] if randomize_colors else DEFAULT_COLORS[name]
        out.append(SimObject(name, shape, color, T))
    return out


def random_clutter(task: str, n: int, rng: np.random.Generator) -> list[Clutter]:
    """``n`` distractor boxes on the table, away from the ROIs, the robot base and the
    calibration board."""
    out: list[Clutter] = []
    tries = 0
    while len(out) < n and tries < 200 * max(n, 1):
        tries += 1
        xy = rng.uniform([-0.32, -0.48], [0.32, 0.48])
        if any(r.contains(xy, margin=-0.08) for r in ROIS[task]):
            continue
        if np.hypot(*(xy - np.array(BASE_NOMINAL_XY))) < 0.16:
            continue
        if np.all(np.abs(xy - np.array(BOARD_CENTER_XY)) < BOARD_KEEP_OUT_HALF):
            continue  # the calibration board lies there
        if any(np.hypot(*(xy - c.T_world[:2, 3])) < 0.1 for c in out):
            continue
        size = (float(rng.uniform(0.03, 0.07)), float(rng.uniform(0.03, 0.07)),
                float(rng.uniform(0.02, 0.09)))  # fmt: skip
        color = tuple(int(c) for c in rng.integers(30, 230, 3))
        T = pose(rot_z(rng.uniform(-np.pi, np.pi)), (xy[0], xy[1], 0.0))
        out.append(Clutter(T, size, color))  # type: ignore[arg-type]
    return out


def random_base(rng: np.random.Generator, jitter_m: float, jitter_yaw_deg: float) -> FloatArray:
    """T_world_base: the robot base on the table facing the operator, with random jitter."""
    xy = np.array(BASE_NOMINAL_XY) + rng.uniform(-jitter_m, jitter_m, 2)
    yaw = np.pi + np.deg2rad(rng.uniform(-jitter_yaw_deg, jitter_yaw_deg))
    return pose(rot_z(yaw), (xy[0], xy[1], 0.0))


def external_camera_pose(rng: np.random.Generator, jitter_m: float) -> FloatArray:
    """T_world_cam (optical frame) of the stationary RealSense: across the table from the
    operator, to their right, looking down at the workspace."""
    eye = np.array([0.40, 0.78, 0.62]) + rng.uniform(-jitter_m, jitter_m, 3)
    return look_at(eye, (-0.10, 0.0, 0.03))
