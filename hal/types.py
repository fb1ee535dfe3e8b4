"""Data types that cross the hal boundary. Units: metres, radians, seconds; timestamps int ns.

Every timestamp named ``t_ns`` is on the console's monotonic clock (``time.monotonic_ns``) at the
moment the sample was received or produced; headset timestamps are kept separately as sent.
Poses are 4x4 homogeneous float64 matrices.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Names of the hand joints a HeadsetSample may carry (OpenXR / WebXR order, 25 joints).
HAND_JOINT_NAMES = (
    "wrist",
    "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
    "index-finger-metacarpal", "index-finger-phalanx-proximal",
    "index-finger-phalanx-intermediate", "index-finger-phalanx-distal", "index-finger-tip",
    "middle-finger-metacarpal", "middle-finger-phalanx-proximal",
    "middle-finger-phalanx-intermediate", "middle-finger-phalanx-distal", "middle-finger-tip",
    "ring-finger-metacarpal", "ring-finger-phalanx-proximal",
    "ring-finger-phalanx-intermediate", "ring-finger-phalanx-distal", "ring-finger-tip",
    "pinky-finger-metacarpal", "pinky-finger-phalanx-proximal",
    "pinky-finger-phalanx-intermediate", "pinky-finger-phalanx-distal", "pinky-finger-tip",
)  # fmt: skip
THUMB_TIP = HAND_JOINT_NAMES.index("thumb-tip")
INDEX_TIP = HAND_JOINT_NAMES.index("index-finger-tip")


@dataclass(frozen=True, slots=True)
class ControllerState:
    """Left controller: analog trigger/grip in [0, 1], X/Y buttons, joystick axes in [-1, 1]."""

    trigger: float = 0.0
    grip: float = 0.0
    x: bool = False
    y: bool = False
    joystick: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True, slots=True)
class HeadsetSample:
    """One headset tracking sample; poses in the headset's tracking frame (z up, docs/protocol.md).

    seq: sender's sequence number; headset_t_ns: sender clock; t_ns: console receive time
    (monotonic).
    T_head: head pose. T_wrist: right-hand wrist pose. hand_joints: (25, 3) joint positions
    (HAND_JOINT_NAMES order; untracked joints are NaN), or None when the hand is lost.
    hand_confidence: tracking confidence in [0, 1].
    """

    seq: int
    headset_t_ns: int
    t_ns: int
    T_head: FloatArray
    T_wrist: FloatArray | None
    hand_joints: FloatArray | None
    hand_confidence: float
    controller: ControllerState = field(default_factory=ControllerState)

    @property
    def hand_tracked(self) -> bool:
        return self.T_wrist is not None and self.hand_confidence > 0.0


@dataclass(frozen=True, slots=True)
class EgocentricImage:
    """An egocentric (passthrough) JPEG frame from the headset, with the head pose at capture.

    T_head: head pose in the headset's ``track`` frame at exposure [m]. intrinsics: the image's
    pinhole model where the headset reports it. T_head_cam: the camera's optical frame (x right,
    y down, z forward) in the head frame [m] where the headset reports it; the camera's pose at
    exposure is ``T_head @ T_head_cam``."""

    seq: int
    headset_t_ns: int
    t_ns: int
    jpeg: bytes
    T_head: FloatArray | None = None
    intrinsics: CameraIntrinsics | None = None
    T_head_cam: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """Pinhole intrinsics [px] of a width x height image (Brown-Conrady coeffs optional)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def K(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, slots=True)
class ColorFrame:
    """Colour only (HxWx3 uint8 RGB) from a camera without depth (a UVC webcam, the headset's
    passthrough stream). intrinsics [px]: the camera's pinhole model where it is known (configured
    or reported), else None. t_ns: console monotonic time the frame arrived (a camera that gives
    no exposure time is stamped on arrival). T_world_cam: where a camera that moves (the headset)
    was at exposure, optical frame in the headset's track frame [m]; None for a fixed camera."""

    color: NDArray[np.uint8]
    intrinsics: CameraIntrinsics | None
    t_ns: int
    serial: str
    frame_number: int = 0
    T_world_cam: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class RgbdFrame:
    """Colour (HxWx3 uint8 RGB) and depth (HxW uint16, metres = value * depth_scale), aligned.

    intrinsics apply to both (depth is aligned to colour). t_ns: console monotonic time of capture.
    """

    color: NDArray[np.uint8]
    depth: NDArray[np.uint16]
    depth_scale: float
    intrinsics: CameraIntrinsics
    t_ns: int
    serial: str
    frame_number: int = 0


#: What any camera gives: colour, with depth where the camera has it.
CameraFrame = ColorFrame | RgbdFrame


class RobotMode(enum.StrEnum):
    DISCONNECTED = "disconnected"
    IDLE = "idle"
    RUNNING = "running"


class SafetyMode(enum.StrEnum):
    NORMAL = "normal"
    PROTECTIVE_STOP = "protective_stop"
    EMERGENCY_STOP = "emergency_stop"


@dataclass(frozen=True, slots=True)
class RobotState:
    """State of an arm. q [rad], qd [rad/s], T_base_tcp 4x4 [m], gripper opening in [0, 1]
    (1 = fully open), gripper_object: name of the grasped object (simulation only) or None,
    gripper_command: the opening last commanded in [0, 1] (None: unknown). Holding an object the
    fingers stop at its width, so the opening alone does not tell whether a close was commanded."""

    t_ns: int
    q: FloatArray
    qd: FloatArray
    T_base_tcp: FloatArray
    gripper: float
    robot_mode: RobotMode
    safety_mode: SafetyMode
    gripper_object: str | None = None
    gripper_command: float | None = None

    @property
    def protective_stop(self) -> bool:
        return self.safety_mode is not SafetyMode.NORMAL


class FeedbackState(enum.StrEnum):
    """What the headset draws: the robot tracking the hand, red (infeasible), waiting for the hand
    to come back to the held pose, or the console's data gone stale."""

    TRACKING = "tracking"
    INFEASIBLE = "infeasible"
    AWAITING_REALIGN = "awaiting_realign"
    STALE = "stale"


class RecordingState(enum.StrEnum):
    IDLE = "idle"
    RECORDING = "recording"
    PAUSED = "paused"


def _enum_value(cls: type[enum.StrEnum], field_name: str, value: str) -> enum.StrEnum:
    try:
        return cls(value)
    except ValueError:
        valid = ", ".join(m.value for m in cls)
        raise ValueError(f"Feedback.{field_name}={value!r}; valid: {valid}") from None


def _finite_pose(field_name: str, value: object) -> FloatArray:
    T = np.asarray(value, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"Feedback.{field_name} must be a finite 4x4 pose, got shape {T.shape}")
    return T


@dataclass(frozen=True, slots=True)
class Feedback:
    """Console → headset answer to a sample (docs/protocol.md "feedback"); validated here.

    q: the virtual UR3e's 6 joint angles [rad] or None (draw nothing new); reason: why infeasible
    (a FeasibilityReason value) or None; solution_index: IK solution shown, 0-based, of
    n_solutions; T_track_base: robot base pose in the headset's ``track`` frame [m];
    held_T_track_tcp: TCP pose the robot holds while the hand must come back to it, in ``track``
    [m]; gripper: opening in [0, 1] (1 = open); text: status line for the overlay (<= 256 chars).
    ``state`` and ``recording`` accept their enum's string values too.
    """

    state: FeedbackState = FeedbackState.TRACKING
    q: FloatArray | None = None
    reason: str | None = None
    solution_index: int | None = None
    n_solutions: int = 0
    recording: RecordingState = RecordingState.IDLE
    T_track_base: FloatArray | None = None
    held_T_track_tcp: FloatArray | None = None  # noqa: N815 (frame names: T_a_b)
    gripper: float | None = None
    text: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "state", _enum_value(FeedbackState, "state", self.state))
        object.__setattr__(self, "recording",
                           _enum_value(RecordingState, "recording", self.recording))  # fmt: skip
        if self.q is not None:
            q = np.asarray(self.q, dtype=np.float64).reshape(-1)
            if q.shape != (6,) or not np.all(np.isfinite(q)):
                raise ValueError(f"Feedback.q must be 6 finite joint angles [rad], "
                                 f"got {q.tolist()}")
            object.__setattr__(self, "q", q)
        n, k = int(self.n_solutions), self.solution_index
        if n < 0 or (k is not None and not 0 <= int(k) < n):
            raise ValueError(f"Feedback.solution_index={k} out of range for n_solutions={n}")
        for name in ("T_track_base", "held_T_track_tcp"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _finite_pose(name, value))
        g = self.gripper
        if g is not None and not (np.isfinite(g) and 0.0 <= float(g) <= 1.0):
            raise ValueError(f"Feedback.gripper={g!r} must be in [0, 1]")


@dataclass(frozen=True, slots=True)
class LinkStatus:
    """What any headset link can say about itself: a headset attached (connected), no sample for
    longer than the stale threshold (stale), samples accepted over the last second [Hz] and the
    sample → feedback round trip [s] (None where the link does not measure them)."""

    connected: bool
    stale: bool
    rate_hz: float | None = None
    rtt_s: float | None = None
