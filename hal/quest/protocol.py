"""Headset link protocol v1: message schema, pure decoder and encoders (see docs/protocol.md).

Every message is one binary WebSocket frame holding one msgpack map with ``type`` (str), ``seq``
(int, per connection, strictly increasing) and ``t`` (int ns on the sender's clock). Arrays travel
as little-endian float32 ``bin``. Poses are 7 float32: position [m] then quaternion (x, y, z, w),
in the protocol's tracking frame ``track``: right-handed, z up, x forward, y left (see
``hal.quest.poses``). Nothing here does I/O; the decoder raises only ``ProtocolError``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from hal.quest.poses import C_TRACK_WEBXR as C_TRACK_WEBXR
from hal.quest.poses import matrix_to_pose7, pose7_to_matrix
from hal.quest.poses import webxr_to_track as webxr_to_track
from hal.types import HAND_JOINT_NAMES, CameraIntrinsics, ControllerState, FloatArray

PROTOCOL_VERSION = 1
SUPPORTED_VERSIONS = (1,)
WS_PATH = "/ws"
CHANNELS = ("pose", "image")
#: Largest message accepted on each channel [bytes]; larger ones get a ``too_large`` error.
MAX_MESSAGE_BYTES = {"pose": 16 * 1024, "image": 2 * 1024 * 1024}
#: WebSocket frame limit [bytes]: a larger frame closes the connection with code 1009.
MAX_FRAME_BYTES = 4 * 1024 * 1024
#: Frame limit before the hello is accepted [bytes]: the largest valid hello (three strings of
#: at most MAX_STR characters, up to 4 bytes each in UTF-8, and a few small fields), so an
#: unauthenticated socket never makes the server buffer more.
MAX_HELLO_BYTES = 4 * 1024
MAX_INT = 2**63 - 1
MAX_STR = 256
N_JOINTS = len(HAND_JOINT_NAMES)
QUAT_NORM_TOLERANCE = 0.01
#: Largest image side accepted in ``intrinsics`` [px]; most distortion coefficients (OpenCV's 14).
MAX_IMAGE_SIDE = 16384
MAX_DISTORTION_COEFFS = 14
#: ``camera`` value of a sample while the client streams images (else: why it sends none).
CAMERA_ON = "on"
HANDSHAKE_TIMEOUT_S = 5.0

#: WebSocket close codes the server uses (4000-4999 is the application range).
CLOSE_BAD_HANDSHAKE = 4000
CLOSE_UNAUTHORIZED = 4001
CLOSE_UNSUPPORTED_VERSION = 4002
CLOSE_HANDSHAKE_TIMEOUT = 4003

#: Error codes of ``error`` replies.
ERROR_CODES = (
    "bad_frame",  # text frame, or bytes that are not one msgpack map
    "too_large",  # message above the channel's limit
    "bad_message",  # missing/ill-typed field, or a field out of range
    "unknown_type",  # ``type`` not defined in this protocol version
    "non_finite",  # NaN/inf where a finite number is required
    "out_of_order",  # seq not greater than the last accepted seq on this connection
    "wrong_channel",  # message type not allowed on this connection's channel
    "not_authenticated",  # first message was not a hello
    "unauthorized",  # wrong or missing pairing token
    "unsupported_version",  # protocol version not supported
    "handshake_timeout",  # no hello within HANDSHAKE_TIMEOUT_S
    "internal_error",  # the server failed on this message (a bug); the link stays up
)


class ProtocolError(Exception):
    """A message broke protocol v1. ``code`` is one of ERROR_CODES; ``ref_seq`` its seq if known."""

    def __init__(self, code: str, message: str, ref_seq: int | None = None) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.ref_seq = ref_seq


@dataclass(frozen=True, slots=True)
class Hello:
    """First message on every connection: protocol version, pairing token and channel."""

    seq: int
    t: int
    protocol: int
    token: str
    channel: str
    client: str


@dataclass(frozen=True, slots=True)
class SampleMessage:
    """A decoded ``sample``: poses 4x4 in ``track`` [m]; joints (25, 3) [m], NaN = untracked."""

    seq: int
    t: int
    T_head: FloatArray
    T_wrist: FloatArray | None
    hand_joints: FloatArray | None
    confidence: float
    controller: ControllerState
    rtt_us: int | None
    #: The client's camera: CAMERA_ON while it streams images, else why it sends none; None when
    #: it says nothing (a client older than the field).
    camera: str | None = None


@dataclass(frozen=True, slots=True)
class ImageMessage:
    """A decoded ``image``: JPEG bytes and the head pose (4x4 in ``track``) it was taken at.

    intrinsics: the pinhole model of this JPEG [px] where the client knows it. T_head_cam: the
    camera's optical frame (x right, y down, z forward) in the head frame [m] where the client
    knows it. Both None otherwise (the WebXR page: the browser exposes neither).
    """

    seq: int
    t: int
    jpeg: bytes
    T_head: FloatArray | None
    intrinsics: CameraIntrinsics | None = None
    T_head_cam: FloatArray | None = None


Message = Hello | SampleMessage | ImageMessage


# --- encoding -------------------------------------------------------------------------------------


def f32(values: Any) -> bytes:
    """Little-endian float32 bytes of an array-like."""
    return np.ascontiguousarray(values, dtype="<f4").tobytes()


def pack(message: dict[str, Any]) -> bytes:
    """One msgpack frame (bin type for bytes, str for strings)."""
    return msgpack.packb(message, use_bin_type=True)


def encode_hello(seq: int, t: int, token: str, channel: str, client: str = "python") -> bytes:
    return pack(
        {"type": "hello", "seq": seq, "t": t, "protocol": PROTOCOL_VERSION, "token": token,
         "channel": channel, "client": client}
    )  # fmt: skip


def encode_sample(
    seq: int,
    t: int,
    T_head: np.ndarray,
    T_wrist: np.ndarray | None,
    hand_joints: np.ndarray | None,
    confidence: float,
    controller: ControllerState,
    rtt_us: int | None = None,
    camera: str | None = None,
) -> bytes:
    """A ``sample`` frame; poses are 4x4 in ``track`` [m], joints (25, 3) [m]; camera: see
    SampleMessage."""
    msg: dict[str, Any] = {
        "type": "sample", "seq": seq, "t": t,
        "head": f32(matrix_to_pose7(T_head)),
        "wrist": None if T_wrist is None else f32(matrix_to_pose7(T_wrist)),
        "joints": None if hand_joints is None else f32(np.asarray(hand_joints).reshape(-1)),
        "confidence": float(confidence),
        "controller": {
            "trigger": float(controller.trigger), "grip": float(controller.grip),
            "x": bool(controller.x), "y": bool(controller.y),
            "joystick": f32(controller.joystick),
        },
    }  # fmt: skip
    if rtt_us is not None:
        msg["rtt_us"] = int(rtt_us)
    if camera is not None:
        msg["camera"] = camera
    return pack(msg)


def encode_image(
    seq: int,
    t: int,
    jpeg: bytes,
    T_head: np.ndarray | None = None,
    intrinsics: CameraIntrinsics | None = None,
    T_head_cam: np.ndarray | None = None,
) -> bytes:
    """An ``image`` frame: T_head 4x4 in ``track`` [m]; T_head_cam the optical frame in the head
    frame [m]; intrinsics of the JPEG [px]."""
    msg: dict[str, Any] = {"type": "image", "seq": seq, "t": t, "jpeg": bytes(jpeg)}
    if T_head is not None:
        msg["head"] = f32(matrix_to_pose7(T_head))
    if intrinsics is not None:
        msg["intrinsics"] = {
            "width": intrinsics.width, "height": intrinsics.height,
            "fx": intrinsics.fx, "fy": intrinsics.fy, "cx": intrinsics.cx, "cy": intrinsics.cy,
            "coeffs": f32(intrinsics.coeffs),
        }  # fmt: skip
    if T_head_cam is not None:
        msg["cam_in_head"] = f32(matrix_to_pose7(T_head_cam))
    return pack(msg)


def encode_error(seq: int, t: int, code: str, message: str, ref_seq: int | None) -> bytes:
    return pack(
        {"type": "error", "seq": seq, "t": t, "code": code, "message": message[:MAX_STR],
         "ref_seq": ref_seq}
    )  # fmt: skip


def encode_welcome(seq: int, t: int, channel: str, session: str, stale_ms: int) -> bytes:
    return pack(
        {"type": "welcome", "seq": seq, "t": t, "protocol": PROTOCOL_VERSION, "channel": channel,
         "session": session, "stale_ms": stale_ms,
         "max_message_bytes": MAX_MESSAGE_BYTES[channel]}
    )  # fmt: skip


# --- decoding -------------------------------------------------------------------------------------


def _field(msg: dict[Any, Any], name: str, seq: int | None) -> Any:
    if name not in msg:
        raise ProtocolError("bad_message", f"missing field {name!r}", seq)
    return msg[name]


def _int(msg: dict[Any, Any], name: str, seq: int | None, lo: int = 0) -> int:
    v = _field(msg, name, seq)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError("bad_message", f"{name} must be an int, got {type(v).__name__}", seq)
    if not lo <= v <= MAX_INT:
        raise ProtocolError("bad_message", f"{name}={v} out of range [{lo}, 2^63-1]", seq)
    return v


def _str(msg: dict[Any, Any], name: str, seq: int | None, default: str | None = None) -> str:
    v = msg.get(name, default)
    if not isinstance(v, str):
        raise ProtocolError("bad_message", f"{name} must be a string", seq)
    if len(v) > MAX_STR:
        raise ProtocolError("bad_message", f"{name} longer than {MAX_STR} characters", seq)
    return v


def _float(v: Any, name: str, seq: int, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ProtocolError("bad_message", f"{name} must be a number", seq)
    x = float(v)
    if not math.isfinite(x):
        raise ProtocolError("non_finite", f"{name} is not finite", seq)
    if not lo <= x <= hi:
        raise ProtocolError("bad_message", f"{name}={x:g} outside [{lo:g}, {hi:g}]", seq)
    return x


def _floats(v: Any, name: str, n: int, seq: int) -> np.ndarray:
    if not isinstance(v, bytes):
        raise ProtocolError("bad_message", f"{name} must be bin of {n} float32", seq)
    if len(v) != 4 * n:
        raise ProtocolError("bad_message", f"{name} has {len(v)} bytes, expected {4 * n}", seq)
    with np.errstate(invalid="ignore"):  # signalling NaNs are just NaN here
        return np.frombuffer(v, dtype="<f4").astype(np.float64)


def _pose(v: Any, name: str, seq: int) -> FloatArray:
    p = _floats(v, name, 7, seq)
    if not np.all(np.isfinite(p)):
        raise ProtocolError("non_finite", f"{name} pose has NaN/inf", seq)
    if abs(float(np.linalg.norm(p[3:])) - 1.0) > QUAT_NORM_TOLERANCE:
        raise ProtocolError("bad_message", f"{name} quaternion is not unit length", seq)
    return pose7_to_matrix(p)


def _controller(v: Any, seq: int) -> ControllerState:
    if v is None:
        return ControllerState()
    if not isinstance(v, dict):
        raise ProtocolError("bad_message", "controller must be a map or nil", seq)
    for key in ("x", "y"):
        if not isinstance(v.get(key, False), bool):
            raise ProtocolError("bad_message", f"controller.{key} must be a bool", seq)
    js = _floats(v.get("joystick", bytes(8)), "controller.joystick", 2, seq)
    if not np.all(np.isfinite(js)):
        raise ProtocolError("non_finite", "controller.joystick has NaN/inf", seq)
    if np.any(np.abs(js) > 1.0 + 1e-6):
        raise ProtocolError("bad_message", "controller.joystick outside [-1, 1]", seq)
    return ControllerState(
        trigger=_float(v.get("trigger", 0.0), "controller.trigger", seq, 0.0, 1.0),
        grip=_float(v.get("grip", 0.0), "controller.grip", seq, 0.0, 1.0),
        x=v.get("x", False),
        y=v.get("y", False),
        joystick=(float(np.clip(js[0], -1, 1)), float(np.clip(js[1], -1, 1))),
    )


def _decode_sample(msg: dict[Any, Any], seq: int, t: int) -> SampleMessage:
    T_head = _pose(_field(msg, "head", seq), "head", seq)
    wrist = msg.get("wrist")
    T_wrist = None if wrist is None else _pose(wrist, "wrist", seq)
    joints_raw = msg.get("joints")
    joints = None
    if joints_raw is not None:
        joints = _floats(joints_raw, "joints", 3 * N_JOINTS, seq).reshape(N_JOINTS, 3)
        if np.any(np.isinf(joints)):
            raise ProtocolError("non_finite", "joints has inf (use NaN for untracked)", seq)
    confidence = _float(msg.get("confidence", 0.0), "confidence", seq, 0.0, 1.0)
    rtt = msg.get("rtt_us")
    if rtt is not None:
        rtt = _int(msg, "rtt_us", seq)
    ctrl = _controller(msg.get("controller"), seq)
    camera = None if msg.get("camera") is None else _str(msg, "camera", seq)
    return SampleMessage(seq, t, T_head, T_wrist, joints, confidence, ctrl, rtt, camera)


def _side(v: Any, name: str, seq: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError("bad_message", f"{name} must be an int [px]", seq)
    if not 1 <= v <= MAX_IMAGE_SIDE:
        raise ProtocolError("bad_message", f"{name}={v} outside [1, {MAX_IMAGE_SIDE}] px", seq)
    return v


def _intrinsics(v: Any, seq: int) -> CameraIntrinsics:
    """The ``intrinsics`` map: width, height [px, int], fx, fy > 0, cx in [0, width], cy in
    [0, height] [px], optional coeffs (bin of 1..14 float32, OpenCV order)."""
    if not isinstance(v, dict):
        raise ProtocolError("bad_message", "intrinsics must be a map or nil", seq)
    for key in ("width", "height", "fx", "fy", "cx", "cy"):
        if key not in v:
            raise ProtocolError("bad_message", f"missing field 'intrinsics.{key}'", seq)
    width = _side(v["width"], "intrinsics.width", seq)
    height = _side(v["height"], "intrinsics.height", seq)
    focal_max = 100.0 * max(width, height)
    fx = _float(v["fx"], "intrinsics.fx", seq, 1e-6, focal_max)
    fy = _float(v["fy"], "intrinsics.fy", seq, 1e-6, focal_max)
    cx = _float(v["cx"], "intrinsics.cx", seq, 0.0, float(width))
    cy = _float(v["cy"], "intrinsics.cy", seq, 0.0, float(height))
    coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    raw = v.get("coeffs")
    if raw is not None:
        n = len(raw) // 4 if isinstance(raw, bytes) else 0
        if not 1 <= n <= MAX_DISTORTION_COEFFS:
            raise ProtocolError("bad_message", "intrinsics.coeffs must be bin of 1 to "
                                f"{MAX_DISTORTION_COEFFS} float32", seq)  # fmt: skip
        values = _floats(raw, "intrinsics.coeffs", n, seq)
        if not np.all(np.isfinite(values)):
            raise ProtocolError("non_finite", "intrinsics.coeffs has NaN/inf", seq)
        coeffs = tuple(float(c) for c in values)
    return CameraIntrinsics(width, height, fx, fy, cx, cy, coeffs)


def _decode_image(msg: dict[Any, Any], seq: int, t: int) -> ImageMessage:
    jpeg = _field(msg, "jpeg", seq)
    if not isinstance(jpeg, bytes) or len(jpeg) < 4 or jpeg[:2] != b"\xff\xd8":
        raise ProtocolError("bad_message", "jpeg must be bin starting with FF D8 (JPEG SOI)", seq)
    head = msg.get("head")
    intrinsics = msg.get("intrinsics")
    cam = msg.get("cam_in_head")
    return ImageMessage(
        seq, t, jpeg,
        T_head=None if head is None else _pose(head, "head", seq),
        intrinsics=None if intrinsics is None else _intrinsics(intrinsics, seq),
        T_head_cam=None if cam is None else _pose(cam, "cam_in_head", seq),
    )  # fmt: skip


def _decode_hello(msg: dict[Any, Any], seq: int, t: int) -> Hello:
    channel = _str(msg, "channel", seq, "pose")
    if channel not in CHANNELS:
        raise ProtocolError("bad_message", f"channel {channel!r}; valid: pose, image", seq)
    return Hello(
        seq=seq,
        t=t,
        protocol=_int(msg, "protocol", seq),
        token=_str(msg, "token", seq, ""),
        channel=channel,
        client=_str(msg, "client", seq, ""),
    )


_DECODERS: dict[str, Callable[[dict[Any, Any], int, int], Message]] = {
    "hello": _decode_hello, "sample": _decode_sample, "image": _decode_image,
}  # fmt: skip


def decode(data: bytes | bytearray | memoryview | str, max_bytes: int = MAX_FRAME_BYTES) -> Message:
    """Decode and validate one client frame; raises ProtocolError and nothing else."""
    if isinstance(data, str):
        raise ProtocolError("bad_frame", "text frame; protocol v1 uses binary msgpack frames")
    if len(data) > max_bytes:
        raise ProtocolError("too_large", f"{len(data)} bytes > limit {max_bytes}")
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise ProtocolError("bad_frame", f"not one msgpack object: {type(exc).__name__}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("bad_frame", f"message must be a msgpack map, got {type(msg).__name__}")
    raw_seq = msg.get("seq")
    seq_hint = raw_seq if type(raw_seq) is int and 0 <= raw_seq <= MAX_INT else None
    type_ = msg.get("type")
    if not isinstance(type_, str):
        raise ProtocolError("bad_message", "missing or non-string field 'type'", seq_hint)
    decoder = _DECODERS.get(type_)
    if decoder is None:
        raise ProtocolError(
            "unknown_type", f"type {type_[:40]!r}; valid: {', '.join(_DECODERS)}", seq_hint
        )
    seq = _int(msg, "seq", seq_hint)
    t = _int(msg, "t", seq)
    return decoder(msg, seq, t)


def decode_server(data: bytes) -> dict[str, Any]:
    """Decode a server → headset frame (welcome, feedback, error) into a plain dict."""
    msg = msgpack.unpackb(data, raw=False)
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise ProtocolError("bad_frame", "server frame is not a map with a type")
    return msg
