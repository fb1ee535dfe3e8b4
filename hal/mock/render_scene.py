"""What the mock cameras see: the world's table, objects, operator and robot as primitives.

The static part of the scene (floor, walls, table, clutter) is drawn once per camera pose and
cached, since the external camera never moves; each frame copies it and adds the moving parts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from core.kinematics import fk
from hal.mock.calibration import board_primitive, plate_primitive
from hal.mock.geometry import pose
from hal.mock.hand import HAND_SEGMENTS, hand_joints_world
from hal.mock.objects import BOWL_WALL, ObjectKind, SimObject
from hal.mock.render import (
    F32,
    Box,
    Camera,
    Cone,
    DrawnCapsule,
    Frame,
    Plane,
    Primitive,
    TexturedQuad,
)
from hal.mock.scene import FLOOR_COLOR, FLOOR_Z, TABLE_CENTER, TABLE_COLOR, TABLE_HALF, Clutter
from hal.types import CameraIntrinsics, FloatArray

if TYPE_CHECKING:
    from hal.mock.world import MockWorld

SKIN = (222, 170, 138)
SLEEVE = (58, 72, 104)
ROBOT_LINK = (196, 200, 206)
ROBOT_JOINT = (70, 110, 160)
GRIPPER_COLOR = (48, 48, 54)
WALL_COLOR = (205, 208, 200)
_ROBOT_COLORS = {"base": ROBOT_JOINT, "shoulder": ROBOT_JOINT, "wrist_1": ROBOT_JOINT,
                 "wrist_2": ROBOT_JOINT, "wrist_3": ROBOT_JOINT, "gripper": GRIPPER_COLOR,
                 "finger_left": GRIPPER_COLOR, "finger_right": GRIPPER_COLOR}  # fmt: skip

_static_cache: dict[tuple[CameraIntrinsics, bytes, int, bytes], tuple[list[Clutter], Frame]] = {}


def static_primitives(clutter: list[Clutter], board: TexturedQuad) -> list[Primitive]:
    """Floor, two walls, the table (top and legs), the calibration board and the clutter."""
    cx, cy = TABLE_CENTER
    hx, hy = TABLE_HALF
    prims: list[Primitive] = [
        Plane(np.array([0.0, 0.0, FLOOR_Z]), np.array([0.0, 0.0, 1.0]), FLOOR_COLOR),
        Plane(np.array([0.0, 2.2, 0.0]), np.array([0.0, -1.0, 0.0]), WALL_COLOR),
        Plane(np.array([2.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]), WALL_COLOR),
        Plane(np.array([-2.5, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), WALL_COLOR),
        Plane(np.array([0.0, -2.5, 0.0]), np.array([0.0, 1.0, 0.0]), WALL_COLOR),
        Box(pose(None, (cx, cy, -0.015)), (hx, hy, 0.015), TABLE_COLOR),
    ]
    for sx in (-1, 1):
        for sy in (-1, 1):
            leg = (cx + sx * (hx - 0.04), cy + sy * (hy - 0.04), 0.5 * FLOOR_Z - 0.015)
            prims.append(
                Box(pose(None, leg), (0.025, 0.025, -0.5 * FLOOR_Z - 0.015), (120, 96, 70))
            )
    for c in clutter:
        T = c.T_world @ pose(None, (0.0, 0.0, 0.5 * c.size[2]))
        prims.append(Box(T, tuple(0.5 * s for s in c.size), c.color))  # type: ignore[arg-type]
    prims.append(board)
    return prims


def object_primitive(obj: SimObject) -> Primitive:
    """A block as a box; a bowl as a cone opening upwards with a darker inside."""
    T = obj.T_world
    if obj.shape.kind is ObjectKind.BLOCK:
        w, d, h = obj.shape.dims
        return Box(T @ pose(None, (0.0, 0.0, 0.5 * h)), (0.5 * w, 0.5 * d, 0.5 * h), obj.color)
    r_top, r_bot, h = obj.shape.dims
    r, g, b = (int(0.7 * c) for c in obj.color)
    top = T[:3, 3] + h * T[:3, 2]
    return Cone(T[:3, 3].copy(), top, r_bot, r_top, obj.color, (r, g, b), BOWL_WALL)


def operator_primitives(world: MockWorld) -> list[Primitive]:
    """Right upper arm, forearm and the 25-joint hand as capsules."""
    op = world.operator
    shoulder, elbow, wrist = op.arm_points()
    joints = hand_joints_world(op.T_world_wrist, op.aperture)
    prims: list[Primitive] = [
        DrawnCapsule(shoulder, elbow, 0.048, SLEEVE),
        DrawnCapsule(elbow, wrist - 0.03 * (wrist - elbow) / np.linalg.norm(wrist - elbow), 0.034,
                     SKIN),
    ]
    prims += [DrawnCapsule(joints[a], joints[b], r, SKIN) for a, b, r in HAND_SEGMENTS]
    return prims


def robot_primitives(world: MockWorld) -> list[Primitive]:
    """The arm's capsules and the hand-eye ChArUco plate on its gripper."""
    sim = world.robot_sim
    prims: list[Primitive] = [DrawnCapsule(p0, p1, r, _ROBOT_COLORS.get(n, ROBOT_LINK))
                              for n, p0, p1, r in sim.capsules_world()]  # fmt: skip
    prims.append(plate_primitive(sim.T_world_base @ fk(sim.q)))
    return prims


def dynamic_primitives(world: MockWorld, with_robot: bool) -> list[Primitive]:
    prims: list[Primitive] = [object_primitive(o) for o in world.objects]
    if world.show_operator:
        prims += operator_primitives(world)
    if with_robot:
        prims += robot_primitives(world)
    return prims


@dataclass(frozen=True)
class SceneSnapshot:
    """What a camera needs of the world at one instant, detached from the live state: the
    primitives own their arrays, so rendering one needs no lock while the world steps on."""

    clutter: list[Clutter]
    board: TexturedQuad
    dynamic: list[Primitive]


def snapshot(world: MockWorld, with_robot: bool = True) -> SceneSnapshot:
    """Copy the scene out of ``world`` (call with its lock held; takes well under a ms).

    with_robot: include the robot when ``world.show_robot`` (a camera sees a real arm, not a
    virtual overlay)."""
    # reset() replaces the clutter list rather than mutating it, so keeping the reference is safe
    return SceneSnapshot(world.clutter, board_primitive(world.T_world_board),
                         dynamic_primitives(world, with_robot and world.show_robot))  # fmt: skip


def _static_layer(scene: SceneSnapshot, cam: Camera, T_world_cam: FloatArray) -> Frame:
    # The entry keeps its clutter list alive and is checked by identity: an id alone is reused
    # once a world's list is freed, and the next world was drawn with the old world's clutter.
    key = (cam.intrinsics, T_world_cam.tobytes(), id(scene.clutter), scene.board.T.tobytes())
    hit = _static_cache.get(key)
    if hit is not None and hit[0] is scene.clutter:
        return hit[1]
    if len(_static_cache) > 16:
        _static_cache.clear()
    frame = Frame(cam, T_world_cam)
    frame.draw_all(static_primitives(scene.clutter, scene.board))
    _static_cache[key] = (scene.clutter, frame)
    return frame


def render(
    scene: SceneSnapshot,
    cam: Camera,
    T_world_cam: FloatArray,
    cache_static: bool = True,
    post: Callable[[F32], None] | None = None,
) -> tuple[NDArray[np.uint8], F32]:
    """Colour (uint8 RGB) and ideal depth [m] (0 = nothing) of ``scene`` seen from
    ``T_world_cam`` (optical frame). cache_static: reuse the static layer for a fixed camera;
    post: sensor effects applied to the float colour (see hal.mock.sensors)."""
    frame = Frame(cam, T_world_cam)
    if cache_static:
        frame.copy_from(_static_layer(scene, cam, T_world_cam))
        frame.draw_all(scene.dynamic)
    else:
        frame.draw_all([*static_primitives(scene.clutter, scene.board), *scene.dynamic])
    return frame.image(post)
