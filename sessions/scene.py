"""Foxglove views of a recording: the robot's link geometry, the hand skeleton, the depth cloud,
the joint states and the event log, as foxglove well-known protobuf messages.

These are what Foxglove's 3D, plot and log panels draw; the project's own readers keep reading
the typed JSON topics (``schema.JSON_TOPICS``), so nothing here is read back by ``sessions``.
Every ``unix_ns`` argument is Unix time [ns] (the MCAP ``log_time`` clock of a new file).
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.JointState_pb2 import JointState
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive

from core.environment import capsules_in_base, deproject, voxel_downsample
from core.robot import GRIPPER, JOINT_NAMES, LINK_CAPSULES
from hal.types import HAND_JOINT_NAMES, CameraIntrinsics, FloatArray
from sessions.schema import stamp

#: Name of the gripper's finger joint in ``/robot/joints``: each finger's travel from closed [m].
GRIPPER_JOINT = "gripper_finger"
#: Robot colours (r, g, b, a): tracking, and any other state (infeasible, awaiting the hand).
ROBOT_OK = (0.55, 0.62, 0.70, 0.9)
ROBOT_HELD = (0.90, 0.15, 0.15, 0.9)
HAND_COLOR = (1.0, 0.75, 0.3, 1.0)
#: Cloud downsampling: every CLOUD_STRIDE-th pixel, then one point per CLOUD_VOXEL_M voxel, up
#: to CLOUD_MAX_RANGE_M from the camera (as far as the collision environment looks, 2 m).
CLOUD_STRIDE, CLOUD_VOXEL_M, CLOUD_MAX_RANGE_M = 4, 0.02, 2.0


def _bones() -> list[int]:
    """Index pairs of the hand skeleton (WebXR joint order): wrist to each metacarpal, then
    along each finger to its tip."""
    pairs: list[int] = []
    for k in range(1, len(HAND_JOINT_NAMES)):
        pairs += [0, k] if HAND_JOINT_NAMES[k].endswith("metacarpal") else [k - 1, k]
    return pairs


HAND_BONES = tuple(_bones())


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _z_to(d: FloatArray) -> FloatArray:
    """Unit quaternions (x, y, z, w) (n, 4) turning +z onto the directions d (n, 3)."""
    n = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.divide(d, n, out=np.tile([0.0, 0.0, 1.0], (len(d), 1)), where=n > 1e-12)
    # half-way quaternion: (z x u, 1 + z.u), normalised; u = -z turns about x
    q = np.column_stack((-u[:, 1], u[:, 0], np.zeros(len(u)), 1.0 + u[:, 2]))
    flip = q[:, 3] < 1e-9
    q[flip] = (1.0, 0.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def robot_scene(unix_ns: int, q: FloatArray, opening: float | None, state: str) -> SceneUpdate:
    """The arm and gripper capsules (``core.robot.LINK_CAPSULES``) at q [rad] in frame ``base``,
    each a cylinder between two spheres; fingers at ``opening`` (fraction of the stroke, None:
    fully open); red unless ``state`` is ``tracking``."""
    opening_m = None if opening is None else float(opening) * GRIPPER.stroke
    p0, p1, r = capsules_in_base(q, opening_m=opening_m)
    mid, axis = (p0 + p1) / 2, p1 - p0
    length = np.linalg.norm(axis, axis=1)
    rot = _z_to(axis)
    color = _color(ROBOT_OK if state == "tracking" else ROBOT_HELD)
    ent = SceneEntity(timestamp=stamp(unix_ns), frame_id="base", id="robot", frame_locked=True)
    for i, cap in enumerate(LINK_CAPSULES):
        d = 2.0 * float(r[i])
        cyl = CylinderPrimitive(bottom_scale=1.0, top_scale=1.0, color=color)
        cyl.pose.position.x, cyl.pose.position.y, cyl.pose.position.z = (float(v) for v in mid[i])
        o = cyl.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in rot[i])
        cyl.size.x = cyl.size.y = d
        cyl.size.z = float(length[i])
        ent.cylinders.append(cyl)
        for p in (p0[i], p1[i]):
            s = SpherePrimitive(color=color)
            s.pose.position.x, s.pose.position.y, s.pose.position.z = (float(v) for v in p)
            s.pose.orientation.w = 1.0
            s.size.x = s.size.y = s.size.z = d
            ent.spheres.append(s)
        ent.metadata.add(key=f"capsule{i}", value=cap.name)
    return SceneUpdate(entities=[ent])


def hand_scene(unix_ns: int, positions: FloatArray) -> SceneUpdate:
    """The 25 hand joints (world frame [m]) as spheres and the skeleton as a line list; an
    untracked joint (NaN) and the bones touching it are left out."""
    P = np.asarray(positions, dtype=np.float64)
    ok = np.all(np.isfinite(P), axis=1)
    ent = SceneEntity(timestamp=stamp(unix_ns), frame_id="world", id="hand", frame_locked=True)
    color = _color(HAND_COLOR)
    for p in P[ok]:
        s = SpherePrimitive(color=color)
        s.pose.position.x, s.pose.position.y, s.pose.position.z = (float(v) for v in p)
        s.pose.orientation.w = 1.0
        s.size.x = s.size.y = s.size.z = 0.012
        ent.spheres.append(s)
    line = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=0.004, color=color)
    line.pose.orientation.w = 1.0
    for a, b in zip(HAND_BONES[::2], HAND_BONES[1::2], strict=True):
        if ok[a] and ok[b]:
            for k in (a, b):
                line.points.add(x=float(P[k, 0]), y=float(P[k, 1]), z=float(P[k, 2]))
    ent.lines.append(line)
    return SceneUpdate(entities=[ent])


def joint_states(unix_ns: int, q: FloatArray, opening: float | None) -> JointStates:
    """The six arm joints [rad] and, when known, the gripper finger joint [m] (each finger's
    travel: opening · stroke / 2)."""
    msg = JointStates(timestamp=stamp(unix_ns))
    for name, v in zip(JOINT_NAMES, np.asarray(q, dtype=np.float64), strict=True):
        msg.joints.append(JointState(name=name, position=float(v)))
    if opening is not None:
        msg.joints.append(JointState(name=GRIPPER_JOINT,
                                     position=float(opening) * GRIPPER.stroke / 2))  # fmt: skip
    return msg


_XYZ = [PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32)
        for i, n in enumerate("xyz")]  # fmt: skip


def depth_cloud(unix_ns: int, depth: np.ndarray, K: CameraIntrinsics,
                depth_scale: float) -> PointCloud:  # fmt: skip
    """The depth frame's points in ``cam_ext`` [m], downsampled as the collision environment
    is (``CLOUD_*``): float32 x, y, z."""
    pts = deproject(depth, K.K, stride=CLOUD_STRIDE, depth_scale=depth_scale)
    pts = voxel_downsample(pts[np.linalg.norm(pts, axis=1) <= CLOUD_MAX_RANGE_M], CLOUD_VOXEL_M)
    msg = PointCloud(timestamp=stamp(unix_ns), frame_id="cam_ext", point_stride=12, fields=_XYZ,
                     data=np.ascontiguousarray(pts, dtype="<f4").tobytes())  # fmt: skip
    msg.pose.orientation.w = 1.0
    return msg


def cloud_points(msg: PointCloud) -> FloatArray:
    """The (n, 3) points [m] of a cloud written by :func:`depth_cloud`."""
    return np.frombuffer(msg.data, dtype="<f4").reshape(-1, 3).astype(np.float64)


def log(unix_ns: int, name: str, message: str, warning: bool = False) -> Log:
    """One line of Foxglove's log panel; ``name`` is the source (feasibility, pause, ...)."""
    return Log(timestamp=stamp(unix_ns), level=Log.WARNING if warning else Log.INFO,
               message=message, name=name)  # fmt: skip
