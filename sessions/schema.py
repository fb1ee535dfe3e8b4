"""What an episode file holds: topics, frames, message schemas and their encoders.

Images, poses, joint states, the robot and hand scenes, the depth cloud and the event log use
foxglove's well-known protobuf schemas, so Foxglove opens a recording as is (``sessions.scene``
builds the views); the project's typed records are JSON messages on channels with a JSON schema
(``jsonschema`` encoding) and are what ``sessions`` reads back. Every JSON message carries its
stream's own timestamp (``t_ns``, console monotonic clock [ns]).

Clocks: in new files the MCAP ``log_time``/``publish_time`` and the protobuf
``timestamp`` fields are Unix time [ns] (session monotonic + ``wall_offset_ns``, exact in integer
ns), marked by ``LOG_CLOCK_KEY = "unix"`` in the episode metadata; older files have the session
monotonic clock there. ``sessions.mcapfile`` hands readers session-monotonic times for both. The
``log_time`` is the recording-grid time of the sample a message belongs to (events: their own
time); ``publish_time`` is the stream's own time.

Depth: 16-bit PNG in ``foxglove.CompressedImage`` (lossless; older files: ``foxglove.RawImage``
``16UC1``); :func:`depth_array` decodes both.
"""

from __future__ import annotations

import json
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.timestamp_pb2 import Timestamp
from scipy.spatial.transform import Rotation

from hal.types import CameraIntrinsics, FloatArray

EXT_COLOR = "/ext/color"
EXT_DEPTH = "/ext/depth"
EXT_CALIBRATION = "/ext/calibration"
EGO_COLOR = "/ego/color"
EGO_OVERLAY = "/ego/overlay"
HAND_JOINTS = "/hand/joints"
JOINT_STATE = "/robot/joint_state"
GRIPPER = "/robot/gripper"
CONTROLLER = "/controller"
FEASIBILITY = "/feasibility"
SAMPLE = "/armimic/sample"
PAUSE = "/armimic/pause"
EVENTS = "/armimic/events"
EXT_CLOUD = "/ext/cloud"
ROBOT_JOINTS = "/robot/joints"
ROBOT_SCENE = "/robot/scene"
HAND_SCENE = "/hand/scene"
LOG = "/log"

#: Further cameras (``[hal.cameras.<name>]``) record under ``/cam/<name>/<stream>``: colour
#: (JPEG CompressedImage), depth (16-bit PNG, RGB-D cameras only), calibration (CameraCalibration:
#: intrinsics), pose (FrameTransform world -> ``cam_<name>``, where the camera's pose is known)
#: and info (``armimic.CameraInfo``: serial, depth scale); frame id ``cam_<name>``.
CAM_PREFIX = "/cam/"
CAM_STREAMS = ("color", "depth", "calibration", "pose", "info")


def cam_topic(name: str, stream: str) -> str:
    """The topic of a further camera's ``stream`` (one of CAM_STREAMS)."""
    if stream not in CAM_STREAMS:
        raise ValueError(f"camera stream {stream!r}; valid: {', '.join(CAM_STREAMS)}")
    return f"{CAM_PREFIX}{name}/{stream}"


def cam_topic_parts(topic: str) -> tuple[str, str] | None:
    """(camera name, stream) of a ``/cam/<name>/<stream>`` topic, None for any other topic."""
    if not topic.startswith(CAM_PREFIX):
        return None
    name, _, stream = topic[len(CAM_PREFIX):].rpartition("/")
    return (name, stream) if name and stream in CAM_STREAMS else None


def cam_frame_id(name: str) -> str:
    return f"cam_{name}"


#: Pose topics: name -> (topic, parent frame, child frame).
POSES: dict[str, tuple[str, str, str]] = {
    "head": ("/tf/head", "world", "head"),
    "wrist": ("/tf/wrist", "world", "wrist"),
    "base": ("/tf/base", "world", "base"),
    "tcp": ("/tf/tcp", "base", "tcp"),
    "cam_ext": ("/tf/cam_ext", "world", "cam_ext"),
}
POSE_TOPICS = {topic: name for name, (topic, _p, _c) in POSES.items()}

#: Metadata record names.
META_EPISODE = "armimic.episode"
META_CALIBRATION = "armimic.calibration"
META_SUMMARY = "armimic.summary"
#: Key of the episode metadata record naming the log_time clock ("unix"; absent: monotonic).
LOG_CLOCK_KEY = "log_time_clock"
LOG_OFFSET_KEY = "log_time_offset_ns"

PROTOBUF_TOPICS: dict[str, Any] = {
    EXT_COLOR: CompressedImage,
    EGO_COLOR: CompressedImage,
    EGO_OVERLAY: CompressedImage,
    EXT_DEPTH: CompressedImage,
    EXT_CALIBRATION: CameraCalibration,
    EXT_CLOUD: PointCloud,
    ROBOT_JOINTS: JointStates,
    ROBOT_SCENE: SceneUpdate,
    HAND_SCENE: SceneUpdate,
    LOG: Log,
    **{topic: FrameTransform for topic, _p, _c in POSES.values()},
}


_CAM_PROTOBUF: dict[str, Any] = {"color": CompressedImage, "depth": CompressedImage,
                                 "calibration": CameraCalibration, "pose": FrameTransform}


def protobuf_class(topic: str) -> Any | None:
    """The foxglove protobuf class of ``topic`` (camera topics included), None if not one."""
    if topic in PROTOBUF_TOPICS:
        return PROTOBUF_TOPICS[topic]
    parts = cam_topic_parts(topic)
    return None if parts is None else _CAM_PROTOBUF.get(parts[1])


def json_schema(topic: str) -> tuple[str, dict[str, Any]] | None:
    """(schema name, JSON schema) of a JSON ``topic`` (camera info included), None if not one."""
    if topic in JSON_TOPICS:
        return JSON_TOPICS[topic]
    parts = cam_topic_parts(topic)
    return CAMERA_INFO if parts is not None and parts[1] == "info" else None


def _obj(name: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {"title": name, "type": "object", "properties": props, "required": required}


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_VEC = {"type": "array", "items": _NUM}

#: JSON topics: topic -> (schema name, JSON schema).
JSON_TOPICS: dict[str, tuple[str, dict[str, Any]]] = {
    HAND_JOINTS: ("armimic.HandJoints", _obj("armimic.HandJoints", {
        "t_ns": _INT, "frame_id": _STR, "confidence": _NUM,
        "positions": {"type": "array", "items": _VEC, "description": "(25, 3) [m] in world"},
    }, ["t_ns", "positions"])),
    JOINT_STATE: ("armimic.JointState", _obj("armimic.JointState", {
        "t_ns": _INT, "name": {"type": "array", "items": _STR},
        "position": _VEC, "source": _STR,
    }, ["t_ns", "position"])),
    GRIPPER: ("armimic.Gripper", _obj("armimic.Gripper", {
        "t_ns": _INT, "opening": _NUM, "closed": {"type": "boolean"},
        "finger_distance": _NUM,
    }, ["t_ns", "opening", "closed"])),
    CONTROLLER: ("armimic.ControllerEvent", _obj("armimic.ControllerEvent", {
        "t_ns": _INT, "event": _STR, "trigger": _NUM, "grip": _NUM,
        "x": {"type": "boolean"}, "y": {"type": "boolean"}, "joystick": _VEC,
    }, ["t_ns", "event"])),
    FEASIBILITY: ("armimic.FeasibilityEvent", _obj("armimic.FeasibilityEvent", {
        "t_ns": _INT, "kind": _STR, "from_state": _STR, "to_state": _STR, "reason": _STR,
        "solution_index": _INT, "n_solutions": _INT,
    }, ["t_ns", "kind"])),
    SAMPLE: ("armimic.Sample", _obj("armimic.Sample", {
        "step": _INT, "t_ns": _INT, "state": _STR,
        "streams": {"type": "object", "additionalProperties": _INT},
    }, ["step", "t_ns", "streams"])),
    PAUSE: ("armimic.Pause", _obj("armimic.Pause", {
        "t_ns": _INT, "event": {"enum": ["start", "end"]}, "reason": _STR,
    }, ["t_ns", "event"])),
    EVENTS: ("armimic.SessionEvent", _obj("armimic.SessionEvent", {
        "t_ns": _INT, "kind": _STR, "data": {"type": "object"},
    }, ["t_ns", "kind"])),
}  # fmt: skip

CAMERA_INFO: tuple[str, dict[str, Any]] = ("armimic.CameraInfo", _obj("armimic.CameraInfo", {
    "t_ns": _INT, "name": _STR, "serial": _STR, "has_depth": {"type": "boolean"},
    "depth_scale": {"type": ["number", "null"], "description": "metres per depth unit"},
}, ["t_ns", "name", "has_depth"]))  # fmt: skip


def stamp(t_ns: int) -> Timestamp:
    ts = Timestamp()
    ts.seconds, ts.nanos = divmod(int(t_ns), 1_000_000_000)
    return ts


def unstamp(ts: Timestamp) -> int:
    return int(ts.seconds) * 1_000_000_000 + int(ts.nanos)


def pose_to_xyz_qxyzw(T: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split a 4x4 pose into translation [m] and unit quaternion (x, y, z, w)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"pose must be a finite 4x4 matrix, got shape {T.shape}")
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


def xyz_qxyzw_to_pose(xyz: FloatArray, q: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = xyz
    return T


def frame_transform(t_ns: int, parent: str, child: str, T: FloatArray) -> FrameTransform:
    xyz, q = pose_to_xyz_qxyzw(T)
    msg = FrameTransform(timestamp=stamp(t_ns), parent_frame_id=parent, child_frame_id=child)
    msg.translation.x, msg.translation.y, msg.translation.z = (float(v) for v in xyz)
    msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = (float(v) for v in q)
    return msg


def frame_transform_pose(msg: FrameTransform) -> FloatArray:
    t, r = msg.translation, msg.rotation
    return xyz_qxyzw_to_pose(np.array([t.x, t.y, t.z]), np.array([r.x, r.y, r.z, r.w]))


def compressed_image(t_ns: int, frame_id: str, jpeg: bytes) -> CompressedImage:
    return CompressedImage(timestamp=stamp(t_ns), frame_id=frame_id, data=jpeg, format="jpeg")


#: 16-bit PNG at zlib level 1 with the RLE strategy: on D435-like noisy depth as small as the
#: default strategy at half its CPU (bench/recording.py, docs/recording.md).
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]


def depth_image(unix_ns: int, frame_id: str, depth: np.ndarray) -> CompressedImage:
    """Depth as a lossless 16-bit greyscale PNG (metres = value * depth_scale from metadata)."""
    ok, png = cv2.imencode(".png", np.ascontiguousarray(depth, dtype=np.uint16), _PNG)
    if not ok:
        raise ValueError(f"depth image {np.shape(depth)} could not be PNG-encoded")
    return CompressedImage(timestamp=stamp(unix_ns), frame_id=frame_id, data=png.tobytes(),
                           format="png")  # fmt: skip


def depth_array(msg: Any) -> np.ndarray:
    """The uint16 (H, W) depth of a message written by :func:`depth_image` or, in older files,
    a ``16UC1`` RawImage (as decoded from the file: classes built from its own schema, so told
    apart by schema name). ValueError says what the message holds instead."""
    if msg.DESCRIPTOR.full_name == RawImage.DESCRIPTOR.full_name:
        if msg.encoding != "16UC1":
            raise ValueError(f"depth encoding {msg.encoding!r}; expected 16UC1")
        return np.frombuffer(msg.data, dtype="<u2").reshape(msg.height, msg.width)
    if msg.format != "png":
        raise ValueError(f"depth image format {msg.format!r}; expected png")
    d = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
    if d is None or d.dtype != np.uint16 or d.ndim != 2:
        raise ValueError("depth image is not a 16-bit greyscale PNG")
    return np.asarray(d, dtype=np.uint16)


def camera_calibration(t_ns: int, frame_id: str, k: CameraIntrinsics) -> CameraCalibration:
    return CameraCalibration(
        timestamp=stamp(t_ns), frame_id=frame_id, width=k.width, height=k.height,
        distortion_model="plumb_bob", D=list(k.coeffs), K=k.K.flatten().tolist(),
        R=np.eye(3).flatten().tolist(),
        P=[k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )  # fmt: skip


def dumps(payload: dict[str, Any]) -> bytes:
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()


def matrix_list(T: FloatArray) -> list[list[float]]:
    return np.asarray(T, dtype=np.float64).round(12).tolist()
