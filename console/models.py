"""Plain data the console shows: what the screens render, built from the library layers' objects.

These are the console's view of the system, kept free of textual so they can be built and tested
without a UI. Units: metres, radians, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

#: How loud a message is (the same words as textual's notification severities).
Severity = Literal["information", "warning", "error"]

#: The operator stored with the episodes that the console's simulated operator takes by itself
#: (its Y) on the mock world, so Episodes tells them from the ones the user started (r).
MOCK_OPERATOR = "mock operator"
#: What the Live screen collects, in the order its modality key cycles them.
LIVE_MODALITIES = ("robot", "teleop", "hand")


@dataclass(frozen=True, slots=True)
class LinkHealth:
    """Headset link: sample rate [Hz], round-trip time [s] (None until measured), stale flag."""

    rate_hz: float = 0.0
    rtt_s: float | None = None
    stale: bool = True
    connected: bool = False


@dataclass(frozen=True, slots=True)
class LiveStatus:
    """One frame of the live view: the session's latest feasibility result and device health.
    While recording: elapsed_s [s], achieved_rate_hz (grid samples per second of unpaused
    recording, None before a second of it) and missed_steps (grid steps with no sample).
    calibration: where the camera pose comes from, in one line ("calibration: touch 1.8 mm, 2 h
    ago"); calibration_alert: it is missing or drifted; environment_off: why the depth
    collision check is off (None: on)."""

    state: str = "tracking"
    reason: str | None = None
    realign_distance: float | None = None
    solution_index: int = 0
    n_solutions: int = 0
    q: tuple[float, ...] = ()
    clearance: dict[str, float] = field(default_factory=dict)
    gripper: float | None = None
    link: LinkHealth = field(default_factory=LinkHealth)
    camera_fps: float = 0.0
    robot_status: str = "disconnected"
    recording: bool = False
    recording_paused: bool = False
    elapsed_s: float = 0.0
    achieved_rate_hz: float | None = None
    missed_steps: int = 0
    episodes_in_set: int = 0
    base_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_yaw: float = 0.0
    task: str = ""
    calibration: str = ""
    calibration_alert: bool = False
    environment_off: str | None = None


@dataclass(frozen=True, slots=True)
class LiveEvent:
    """Something the operator should see in the event log (a feasibility change, a recording...)."""

    t_s: float
    text: str
    severity: Severity = "information"


@dataclass(frozen=True, slots=True)
class TrainingProgress:
    """One progress line of a training child process."""

    step: int
    total_steps: int
    loss: float | None = None
    eta_s: float | None = None
    lr: float | None = None
