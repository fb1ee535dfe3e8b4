"""The mock world's stand-in for the person doing a calibration (``sessions.calibration_run``).

A person sees where the sheet lies on the table and where the camera stands; so does this
stand-in, from the world's own poses (nothing here is handed to a session). Told what the
routine asks, it acts in the world: the operator touches the rings or looks at the board
(``TaskOperator.begin_touch_routine`` / ``begin_look_routine``), the person's hands guide the arm
in freedrive onto the rings (``FreedriveGuide``), or the arm is placed at hand-eye poses that
turn the gripper marker towards the camera (``handeye_poses``). Positions are world [m].
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from core.board import DEFAULT_BOARD, TouchPoint
from hal.mock.calibration import board_points_world, handeye_poses
from hal.mock.world import MockWorld
from hal.types import FloatArray

#: The look routine: how long the head rests on each look [s] and from how far [m] (close
#: enough for the headset camera to resolve the board's markers).
LOOK_DWELL_S, LOOK_VIEW_M = 1.2, 0.42
#: Where on the sheet the operator looks, as fractions of the printed squares' extent: the
#: centre and two sides, so the views differ.
LOOK_AT = ((0.5, 0.5), (0.3, 0.35), (0.7, 0.65))


def ring_positions(world: MockWorld, points: Sequence[TouchPoint]) -> FloatArray:
    """The printed rings ``points`` where they lie in the world, (N, 3) [m]."""
    return board_points_world(world.T_world_board, np.array([p.p_board for p in points]))


def touch_rings(world: MockWorld, points: Sequence[TouchPoint]) -> None:
    """The operator touches each ring in turn with the right index tip and presses the left
    controller's trigger on it, then carries on with the task."""
    up = -world.T_world_board[:3, 2]  # board z points into the sheet
    world.operator.begin_touch_routine(ring_positions(world, points), normal_world=up)


def look_at_board(world: MockWorld) -> None:
    """The operator leans in and looks at the sheet from LOOK_VIEW_M, at LOOK_AT in turn."""
    spec = DEFAULT_BOARD  # the sheet the world renders
    w, h = spec.squares_x * spec.square_m, spec.squares_y * spec.square_m
    at = np.array([(fx * w, fy * h, 0.0) for fx, fy in LOOK_AT])
    world.operator.begin_look_routine(board_points_world(world.T_world_board, at),
                                      dwell_s=LOOK_DWELL_S, view_m=LOOK_VIEW_M)  # fmt: skip


def guide_arm_to_rings(world: MockWorld, points: Sequence[TouchPoint], q_now: FloatArray) -> None:
    """The person's hands take the arm in freedrive and rest its pointer tip (``POINTER_TCP``)
    on each ring in turn, confirming each (``took_confirmation``). q_now: joints [rad]."""
    world.freedrive.begin(ring_positions(world, points), q_now)


def took_confirmation(world: MockWorld) -> bool:
    """Whether the person confirmed a ring since the last call (the console's confirm key)."""
    return world.freedrive.take_confirmation() is not None


def arm_poses_for_handeye(world: MockWorld, n: int) -> list[FloatArray]:
    """``n`` joint configurations [rad] where the gripper marker faces the camera, rotations
    well spread: where a person would put the arm for a hand-eye calibration."""
    return handeye_poses(world.T_world_base, world.T_world_cam, n)
