"""The scripted operator's plan: the sequence of hand moves that does a task like a person.

Each task object is reached from above, pinched, lifted, carried on an arc and released just
above its destination (an ROI or, for stacking, inside the destination bowl), then the hand
retreats. Targets are evaluated when a move starts, so they see the world as it is then.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hal.mock.geometry import pose, rot_x, rot_y, rot_z
from hal.mock.motion import Stroke
from hal.mock.objects import ObjectKind, ObjectShape, grasp_offsets, grasp_width
from hal.mock.tasks import TASK_OBJECTS, TASK_PLAN, roi
from hal.types import FloatArray

#: Natural pinch orientation: approach down, closing axis (x) pointing back at the body (-x).
R_NATURAL = np.diag([-1.0, 1.0, -1.0])
REST_PINCH_XYZ = np.array([-0.17, -0.04, 0.17])
#: Thumb–index distance of the open hand [m].
OPEN = 0.085


class VisibleWorld(Protocol):
    """What the operator can see of the world (a person looks at the objects)."""

    def object_pose(self, name: str) -> FloatArray: ...

    def hand_grip(self, name: str) -> FloatArray | None:
        """T_pinch_obj of ``name`` when the operator's hand holds it, else None."""
        ...


@dataclass(frozen=True, slots=True)
class OperatorStyle:
    """Per-episode habits drawn from the seed: mean speed [m/s], approach tilt [rad], and which
    feasibility exercise (if any) this episode includes."""

    speed: float
    tilt: float
    too_fast: bool
    too_low: bool


@dataclass
class Move:
    """One step of the plan. target() gives the pinch pose to reach (evaluated when the move
    starts, so it sees the world as it is then); hold_s: dwell after reaching; press: button held
    down during the dwell ('x', 'y' or 'trigger' of the left controller); exercise: part of a
    deliberately infeasible motion. gaze: where the head looks during the move (world [m];
    default: the move's target); view_m: lean the head to this distance [m] from the gaze point
    (None: the head stays over the body); routine: part of a calibration routine (feedback and
    the give-up clock are ignored during it). settle_target: the pinch pose (world [m]) a
    teleoperator waits for the robot's TCP to reach at the end of the move (set when it starts;
    a correction keeps its move's); corrections: how many corrections of that move came before."""

    label: str
    target: Callable[[], FloatArray]
    aperture: float | Callable[[], float]
    speed_factor: float = 1.0
    min_duration_s: float = 0.35
    hold_s: float = 0.0
    press: str | None = None
    bulge: FloatArray = field(default_factory=lambda: np.zeros(3))
    exercise: bool = False
    retries: int = 0
    stroke: Stroke | None = None
    t_start_s: float = 0.0
    gaze: FloatArray | None = None
    view_m: float | None = None
    routine: bool = False
    settle_target: FloatArray | None = None
    corrections: int = 0


def rest_pose(style: OperatorStyle) -> FloatArray:
    """Where the hand waits before and after the task (pinch frame in world)."""
    return pose(R_NATURAL @ rot_y(-style.tilt), REST_PINCH_XYZ)


class TaskPlanner:
    """Builds the list of moves for one episode of ``task``."""

    def __init__(
        self, task: str, world: VisibleWorld, rng: np.random.Generator, style: OperatorStyle
    ) -> None:
        self.task = task
        self._world = world
        self._rng = rng
        self.style = style

    def plan(self) -> list[Move]:
        """Ready, press Y, each pick-and-place of TASK_PLAN, return to rest, press X."""
        return self._plan()

    def _plan(self) -> list[Move]:
        rest = self._rest_pose
        moves = [
            Move("ready", rest, OPEN, hold_s=0.4),
            Move("press-y", rest, OPEN, hold_s=0.25, press="y"),
        ]
        for i, (obj, dest) in enumerate(TASK_PLAN[self.task]):
            moves += self._pick_and_place(obj, dest, first=(i == 0))
        moves += [
            Move("return", rest, OPEN, bulge=np.array([0.0, 0.0, 0.03]), hold_s=0.3),
            Move("press-x", rest, OPEN, hold_s=0.25, press="x"),
        ]
        return moves

    def _pick_and_place(self, obj: str, dest: str, first: bool) -> list[Move]:
        shape = TASK_OBJECTS[self.task][obj][0]
        grasp = self._choose_grasp(obj, shape)
        width = grasp_width(shape, grasp)
        rng = self._rng

        def at_grasp(dz: float = 0.0) -> Callable[[], FloatArray]:
            def f() -> FloatArray:
                T = self._world.object_pose(obj) @ grasp
                T[:3, :3] = self._grasp_rotation(T[:3, :3], shape)
                T[2, 3] += dz
                return T

            return f

        place = self._place_target(obj, dest, shape)

        def at_place(dz: float) -> Callable[[], FloatArray]:
            def f() -> FloatArray:
                grip = self._world.hand_grip(obj)
                T_pinch_obj = grip if grip is not None else np.linalg.inv(grasp)
                T = place() @ np.linalg.inv(T_pinch_obj)
                T[2, 3] += dz
                return T

            return f

        # paths bow sideways at random but never towards the robot (+x), as a person keeps
        # their hand in front of themselves
        lateral = rng.normal(0.0, 0.03, 3) * np.array([1.0, 1.0, 0.0])
        lateral[0] = -abs(lateral[0])
        moves: list[Move] = []
        if first and self.style.too_low:
            moves.append(Move("skim-table", self._skim_target(at_grasp()), OPEN,
                              exercise=True, min_duration_s=0.5))  # fmt: skip
        moves += [
            Move("reach", at_grasp(rng.uniform(0.08, 0.12)), OPEN,
                 bulge=lateral + np.array([0.0, 0.0, 0.04])),
            Move("descend", at_grasp(), OPEN, speed_factor=0.45, min_duration_s=0.5,
                 hold_s=0.1),
            Move("pinch", at_grasp(), width, min_duration_s=0.35, hold_s=0.15),
            Move("lift", at_grasp(rng.uniform(0.10, 0.14)), width, speed_factor=0.6,
                 min_duration_s=0.5),
        ]  # fmt: skip
        carry_speed = 4.5 if (first and self.style.too_fast) else 1.0
        moves += [
            Move("carry", at_place(rng.uniform(0.08, 0.12)), width, speed_factor=carry_speed,
                 min_duration_s=0.12 if carry_speed > 1 else 0.5,
                 bulge=np.array([-rng.uniform(0.02, 0.05), rng.normal(0.0, 0.01),
                                 rng.uniform(0.03, 0.06)]),
                 exercise=carry_speed > 1),
            Move("place", at_place(0.004), width, speed_factor=0.4, min_duration_s=0.6,
                 hold_s=0.1),
            Move("release", at_place(0.004), OPEN, min_duration_s=0.35, hold_s=0.1),
            Move("retreat", at_place(rng.uniform(0.08, 0.11)), OPEN, speed_factor=0.6),
        ]  # fmt: skip
        return moves

    def _rest_pose(self) -> FloatArray:
        return rest_pose(self.style)

    def _grasp_rotation(self, R_grasp: FloatArray, shape: ObjectShape) -> FloatArray:
        """The hand's orientation for a grasp whose ideal frame is ``R_grasp`` (approach down):
        keep its closing axis and tilt the approach as a person's hand does: forward for the
        block; sideways about the closing axis for a low bowl rim, which keeps both fingers
        level above the table."""
        if shape.kind is ObjectKind.BOWL:
            return R_grasp @ rot_x(self.style.tilt)
        return R_grasp @ rot_y(-self.style.tilt)

    def _choose_grasp(self, obj: str, shape: ObjectShape) -> FloatArray:
        """The grasp offset (object frame) whose closing axis is nearest the natural one."""
        T_obj = self._world.object_pose(obj)
        best, best_cos = None, -2.0
        for G in grasp_offsets(shape):
            for flip in (False, True):
                if flip and shape.kind.value != "block":
                    continue
                Gf = G @ pose(rot_z(np.pi)) if flip else G
                cos = float((T_obj[:3, :3] @ Gf[:3, 0]) @ R_NATURAL[:, 0])
                if cos > best_cos:
                    best, best_cos = Gf, cos
        assert best is not None
        return best

    def _place_target(self, obj: str, dest: str, shape: ObjectShape) -> Callable[[], FloatArray]:
        """Desired pose of ``obj`` at release: upright in the destination ROI, or nested in the
        destination bowl (on top of whatever is already nested there)."""
        rng = self._rng
        if dest in TASK_OBJECTS[self.task]:
            jitter = rng.uniform(-0.005, 0.005, 2)

            def nested() -> FloatArray:
                T_dest = self._world.object_pose(dest)
                top = max(
                    self._world.object_pose(o)[2, 3]
                    for o in TASK_OBJECTS[self.task]
                    if o != obj
                    and np.hypot(*(self._world.object_pose(o)[:2, 3] - T_dest[:2, 3])) < 0.03
                )
                T = self._world.object_pose(obj)
                yaw = np.arctan2(T[1, 0], T[0, 0])
                xy = T_dest[:2, 3] + jitter
                return pose(rot_z(yaw), (xy[0], xy[1], top + 0.006))

            return nested
        r = roi(self.task, dest)
        slack = np.maximum(np.array(r.half) - shape.footprint_radius - 0.01, 0.0)
        xy = np.array(r.center) + rng.uniform(-slack, slack)

        def upright() -> FloatArray:
            T = self._world.object_pose(obj)
            yaw = np.arctan2(T[1, 0], T[0, 0])
            return pose(rot_z(yaw), (xy[0], xy[1], 0.0))

        return upright

    def _skim_target(self, grasp: Callable[[], FloatArray]) -> Callable[[], FloatArray]:
        """A point between rest and the object with the fingertips just above the table."""

        def f() -> FloatArray:
            T = grasp()
            T[:3, 3] = 0.5 * (T[:3, 3] + REST_PINCH_XYZ)
            T[2, 3] = 0.008
            return T

        return f
