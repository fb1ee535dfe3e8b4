"""Session events published to the UI, one frozen dataclass per kind, and a thread-safe fan-out.

Every event has ``t_ns`` [ns] on the session's clock. Front ends match on the class
(``isinstance`` or ``match``), never on a string kind.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

from hal.types import FloatArray


@dataclass(frozen=True, slots=True)
class SessionEvent:
    """Base of every event: something the operator should know about, at t_ns [ns]."""

    t_ns: int


@dataclass(frozen=True, slots=True)
class StateChanged(SessionEvent):
    """The feasibility state changed (``tracking`` | ``infeasible`` | ``awaiting_realign``);
    reason: why not tracking (a FeasibilityReason value, ``hand_lost``), or None."""

    from_state: str
    to_state: str
    reason: str | None


@dataclass(frozen=True, slots=True)
class SolutionChanged(SessionEvent):
    """The operator switched IK solution: index (0-based) of n for the same TCP pose."""

    index: int
    n: int


@dataclass(frozen=True, slots=True)
class WorldFrameSet(SessionEvent):
    """``world`` fixed from the first head pose: T_track_world [m]."""

    T_track_world: FloatArray


@dataclass(frozen=True, slots=True)
class BaseMoved(SessionEvent):
    """The operator jogged the robot base: its new pose T_world_base [m]."""

    T_world_base: FloatArray


@dataclass(frozen=True, slots=True)
class WorldRestarted(SessionEvent):
    """The simulated world restarted (a new set-up): the session took its base and camera as
    the calibration of the episodes recorded from now on. seed: the new world's seed."""

    seed: int


@dataclass(frozen=True, slots=True)
class LinkChanged(SessionEvent):
    """The headset link went stale (healthy False) or came back."""

    healthy: bool


@dataclass(frozen=True, slots=True)
class RecordingStarted(SessionEvent):
    episode_id: str


@dataclass(frozen=True, slots=True)
class RecordingPaused(SessionEvent):
    """Recording paused; reason: what stopped it (``infeasible:...``, ``stale``, ``hand_lost``)."""

    episode_id: str
    reason: str


@dataclass(frozen=True, slots=True)
class RecordingResumed(SessionEvent):
    episode_id: str


@dataclass(frozen=True, slots=True)
class RecordingStopped(SessionEvent):
    """An episode ended. status: its index row's status (``ok``, ``error``...); frames: grid
    samples written; missed_steps: grid steps that passed with no sample (counted as drops);
    achieved_rate_hz: frames per second of unpaused recording; error: why it failed, or None."""

    episode_id: str
    status: str
    frames: int
    duration_s: float
    missed_steps: int
    achieved_rate_hz: float | None
    error: str | None


@dataclass(frozen=True, slots=True)
class RecorderFailed(SessionEvent):
    """The recorder stopped (disk full, write error); message says what was kept."""

    message: str


@dataclass(frozen=True, slots=True)
class SamplesDropped(SessionEvent):
    """The recorder's queue was full: total samples dropped in this episode so far."""

    total: int


@dataclass(frozen=True, slots=True)
class RecordingRefused(SessionEvent):
    """Y was pressed but the recording may not start; message says why and what to run."""

    message: str


@dataclass(frozen=True, slots=True)
class CameraAnchored(SessionEvent):
    """The session found its camera pose during the session (``source``: ``board``, a
    re-anchor); residual_mm: its residual [mm] (None: not measured)."""

    source: str
    residual_mm: float | None


@dataclass(frozen=True, slots=True)
class CalibrationDrift(SessionEvent):
    """A board re-anchor disagrees with the camera pose in use: by distance_mm [mm] and
    angle_deg [deg], above ``sessions.anchor.DRIFT_MM`` / ``DRIFT_DEG``. Recalibrate."""

    distance_mm: float
    angle_deg: float


@dataclass(frozen=True, slots=True)
class SessionFailed(SessionEvent):
    """A device or input error in the real-time loop; the loop goes on."""

    message: str


class EventBus:
    """Publish events to every subscriber. Queues are bounded: a slow consumer loses its oldest
    events (counted in ``lost``), never blocks the publisher."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._queues: list[queue.Queue[SessionEvent]] = []
        self._callbacks: list[Callable[[SessionEvent], None]] = []
        self.lost = 0

    def subscribe(self, maxsize: int = 1000) -> queue.Queue[SessionEvent]:
        q: queue.Queue[SessionEvent] = queue.Queue(maxsize=maxsize)
        with self._lock:
            self._queues.append(q)
        return q

    def unsubscribe(self, q: queue.Queue[SessionEvent]) -> None:
        with self._lock:
            if q in self._queues:
                self._queues.remove(q)

    def add_callback(self, callback: Callable[[SessionEvent], None]) -> None:
        """``callback`` runs on the publishing thread; it must be quick and must not raise."""
        with self._lock:
            self._callbacks.append(callback)

    def remove_callback(self, callback: Callable[[SessionEvent], None]) -> None:
        with self._lock:
            if callback in self._callbacks:
                self._callbacks.remove(callback)

    def publish(self, event: SessionEvent) -> None:
        with self._lock:
            queues, callbacks = list(self._queues), list(self._callbacks)
        for q in queues:
            while True:
                try:
                    q.put_nowait(event)
                    break
                except queue.Full:
                    try:
                        q.get_nowait()
                        self.lost += 1
                    except queue.Empty:
                        pass
        for cb in callbacks:
            cb(event)
