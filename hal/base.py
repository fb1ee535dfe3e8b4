"""Device ABCs. Each has the whole lifecycle: connect / disconnect / is_connected / context manager.

``read_latest(max_age_s)`` returns the newest item, raising DeviceTimeoutError when none newer
than ``max_age_s`` seconds exists (after waiting up to that long), DeviceNotConnectedError when
the device is not connected.

Optional capabilities are methods with a default here (``HeadsetLink.read_next``,
``HeadsetLink.link_status``), never probed with ``getattr``. ``SimWorld`` is what a session may
ask of a simulated world.
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

import numpy as np

from hal.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError, DeviceTimeoutError
from hal.types import (
    CameraFrame,
    EgocentricImage,
    Feedback,
    FloatArray,
    HeadsetSample,
    LinkStatus,
    RgbdFrame,
    RobotState,
)


class Device(abc.ABC):
    """Lifecycle shared by every device; subclasses implement ``_connect`` and ``_disconnect``."""

    name: str = "device"

    def __init__(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if self._connected:
            raise DeviceAlreadyConnectedError(f"{self.name} is already connected")
        self._connect()
        self._connected = True

    def disconnect(self) -> None:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self.name} is not connected")
        try:
            self._disconnect()
        finally:
            self._connected = False

    def _require_connected(self) -> None:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self.name} is not connected; call connect() first")

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._connected:
            self.disconnect()

    @abc.abstractmethod
    def _connect(self) -> None: ...

    @abc.abstractmethod
    def _disconnect(self) -> None: ...


class HeadsetLink(Device):
    """Stream of right-hand/head/controller samples from the headset; feedback goes back to it."""

    name = "headset"
    #: read_next's default: a sample older than this [s] is not handed out
    next_max_age_s = 0.15

    def connect(self) -> None:
        self._handed_t_ns: int | None = None  # read_next's default: newest t_ns handed out
        super().connect()

    @abc.abstractmethod
    def read_latest(self, max_age_s: float = 0.1) -> HeadsetSample:
        """Newest sample (latest wins; older unread samples are dropped, never queued)."""

    def read_next(self, timeout_s: float = 0.1) -> HeadsetSample | None:
        """The newest sample not handed out by ``read_next`` before, waiting up to ``timeout_s``
        [s] for one; None when none came. Keyed on ``t_ns`` (console receipt time), not ``seq``:
        a headset restarts seq when its page reloads. This default polls ``read_latest``; a link
        that can wait for its next sample overrides it."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                sample: HeadsetSample | None = self.read_latest(self.next_max_age_s)
            except DeviceTimeoutError:
                sample = None
            handed = self._handed_t_ns
            if sample is not None and (handed is None or sample.t_ns > handed):
                self._handed_t_ns = sample.t_ns
                return sample
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.002)

    @abc.abstractmethod
    def read_image(self, max_age_s: float = 0.5) -> EgocentricImage | None:
        """Newest egocentric JPEG frame, or None when the headset sends none."""

    @abc.abstractmethod
    def send_feedback(self, feedback: Feedback) -> None:
        """Send feedback for the last sample (robot q, state, reason, solution k/n, recording)."""

    def clock_ns(self) -> int:
        """Now on the clock samples' ``t_ns`` are stamped on [ns] (default: console monotonic)."""
        return time.monotonic_ns()

    def link_status(self) -> LinkStatus:
        """Connected / stale; rate and round trip where the link measures them (default: not)."""
        return LinkStatus(connected=self.is_connected, stale=self.stale)

    @property
    @abc.abstractmethod
    def stale(self) -> bool:
        """True when no sample arrived for longer than the link's stale threshold (150 ms)."""


@dataclass(frozen=True)
class RevealedPoses:
    """A simulated world's true set-up, handed to a session in place of calibration: the robot
    base and the external camera (optical frame: x right, y down, z forward) in the world, which
    is the headset's track frame, 4x4 [m]."""

    T_world_base: FloatArray
    T_world_cam: FloatArray


class SimWorld(Protocol):
    """What a session may ask of a simulated world (``hal.mock.world.MockWorld``). Each world (a
    ``generation``, one per ``reset``) has its own robot base and camera pose in the headset's
    track frame [m]; ``revealed`` hands them out, or is None when the world keeps them to itself
    as real devices do (``[hal.world] reveal_calibration = false``): the session then needs its
    stored calibrations."""

    @property
    def revealed(self) -> RevealedPoses | None:
        """The true base and camera poses of this generation, None when they are hidden."""

    @property
    def generation(self) -> int:
        """How many times the world was (re)started; a new one means a new set-up."""

    @property
    def seed(self) -> int: ...

    @property
    def t_ns(self) -> int:
        """World clock [ns] (stamps of the mock devices' samples and frames)."""

    @property
    def realtime(self) -> bool:
        """True when a background thread advances the world; ``step`` otherwise."""

    def step(self, dt_s: float) -> None:
        """Advance simulated time by dt_s [s]."""

    def describe(self) -> dict[str, object]:
        """The world's settings and seed, stored with each episode recorded in it."""


class Camera(Device):
    """A camera of the session, known by its name in ``[hal.cameras.<name>]``: colour frames, with
    depth where the camera has it (``RgbdCamera``)."""

    name = "camera"

    @abc.abstractmethod
    def read_latest(self, max_age_s: float = 0.2) -> CameraFrame:
        """Newest frame no older than ``max_age_s`` [s], waiting up to that long for one."""


class RgbdCamera(Camera):
    """A stationary RGB-D camera (external view): colour and depth aligned."""

    @abc.abstractmethod
    def read_latest(self, max_age_s: float = 0.2) -> RgbdFrame: ...


class RobotArm(Device):
    """A UR-class arm with a parallel gripper. Motion commands return what was actually sent."""

    name = "robot"

    @abc.abstractmethod
    def read_state(self) -> RobotState: ...

    @abc.abstractmethod
    def servo_j(self, q: FloatArray) -> FloatArray:
        """Stream a joint target [rad]; returns the target after clipping to limits/max step."""

    @abc.abstractmethod
    def move_j(self, q: FloatArray, speed: float = 1.0, acceleration: float = 1.4) -> FloatArray:
        """Blocking joint move [rad, rad/s, rad/s^2]; returns the target actually used."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Decelerate to standstill now (stopJ)."""

    @abc.abstractmethod
    def set_gripper(self, opening: float) -> float:
        """Command the gripper opening in [0, 1] (1 = open); returns the value sent."""

    def open_gripper(self) -> float:
        return self.set_gripper(1.0)

    def close_gripper(self) -> float:
        return self.set_gripper(0.0)


def clip_joint_target(
    q_target: FloatArray, q_now: FloatArray, q_min: FloatArray, q_max: FloatArray, max_step: float
) -> FloatArray:
    """Clip a joint target to the limits and to at most ``max_step`` [rad] from ``q_now``."""
    q = np.clip(np.asarray(q_target, dtype=np.float64), q_min, q_max)
    return np.asarray(q_now + np.clip(q - q_now, -max_step, max_step), dtype=np.float64)
