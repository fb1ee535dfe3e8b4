"""What an episode is: its identity (metadata), the calibration it was recorded with, its summary.

All three travel in the MCAP file's metadata records as JSON, so the index can be rebuilt from the
files alone. Times: ``*_ns`` on the session's monotonic clock, ``wall_offset_ns`` converts them to
Unix time (``unix = monotonic + wall_offset_ns``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import secrets
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hal.types import CameraIntrinsics, FloatArray
from sessions.errors import InvalidValueError

MODALITIES = ("robot", "hand", "teleop", "rollout")
LABELS = ("success", "failed", "unlabelled")
FORMAT_VERSION = 1


def check_choice(what: str, value: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise InvalidValueError(f"unknown {what} {value!r}; valid choices: {', '.join(choices)}")
    return value


def new_episode_id(task: str, wall_ns: int | None = None) -> str:
    """A sortable, unique id: ``YYYYmmddTHHMMSS-<task>-<4 hex>`` (UTC)."""
    wall = time.gmtime((wall_ns if wall_ns is not None else time.time_ns()) / 1e9)
    return f"{time.strftime('%Y%m%dT%H%M%S', wall)}-{task}-{secrets.token_hex(2)}"


def software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"armimic {version('armimic')}"
    except PackageNotFoundError:
        return "armimic (not installed)"


@dataclass(frozen=True)
class EpisodeMeta:
    """Identity of an episode. world: the mock world's config (task, seed, ...) so replay can
    rebuild the scene; empty for real hardware. rate_hz: recording grid rate [Hz].
    no_environment: recorded without the depth collision check (``armimic record
    --no-environment``; False in files older than the field). camera_calibration: where the
    camera pose came from (``sessions.anchor.CameraAnchor.to_dict``; empty when unknown)."""

    id: str
    task: str
    modality: str
    operator: str = ""
    collection_set: str = ""
    start_wall_ns: int = 0
    t0_ns: int = 0
    wall_offset_ns: int = 0
    rate_hz: float = 10.0
    world: dict[str, Any] = field(default_factory=dict)
    devices: dict[str, str] = field(default_factory=dict)
    software: str = field(default_factory=software_version)
    format_version: int = FORMAT_VERSION
    no_environment: bool = False
    camera_calibration: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_choice("modality", self.modality, MODALITIES)
        if not self.task:
            raise InvalidValueError("episode task must not be empty")
        if not (0.0 < self.rate_hz <= 1000.0):
            raise InvalidValueError(f"rate_hz must be in (0, 1000], got {self.rate_hz}")

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> EpisodeMeta:
        data = json.loads(text)
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


@dataclass(frozen=True)
class Calibration:
    """Transforms an episode was recorded with. T_world_base: robot base in world; T_world_cam:
    external camera optical frame in world; T_tool0_tcp: TCP in the flange frame; T_wrist_tcp: the
    hand-to-gripper offset (TCP target in the wrist frame); depth_scale: metres per depth unit;
    T_track_world: the session's world frame in the headset's tracking frame."""

    T_world_base: FloatArray = field(default_factory=lambda: np.eye(4))
    T_world_cam: FloatArray | None = None
    intrinsics: CameraIntrinsics | None = None
    depth_scale: float = 0.001
    T_tool0_tcp: FloatArray = field(default_factory=lambda: np.eye(4))
    T_wrist_tcp: FloatArray = field(default_factory=lambda: np.eye(4))
    robot_model: str = "UR3e (nominal DH) + parallel gripper"
    T_track_world: FloatArray | None = None

    def to_dict(self) -> dict[str, Any]:
        def m(T: FloatArray | None) -> list[list[float]] | None:
            return None if T is None else np.asarray(T, dtype=np.float64).round(12).tolist()

        return {
            "T_world_base": m(self.T_world_base),
            "T_world_cam": m(self.T_world_cam),
            "intrinsics": None if self.intrinsics is None else dataclasses.asdict(self.intrinsics),
            "depth_scale": self.depth_scale,
            "T_tool0_tcp": m(self.T_tool0_tcp),
            "T_wrist_tcp": m(self.T_wrist_tcp),
            "robot_model": self.robot_model,
            "T_track_world": m(self.T_track_world),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Calibration:
        def a(v: Any) -> FloatArray | None:
            return None if v is None else np.asarray(v, dtype=np.float64)

        k = d.get("intrinsics")
        return cls(
            T_world_base=a(d["T_world_base"]),  # type: ignore[arg-type]
            T_world_cam=a(d.get("T_world_cam")),
            intrinsics=None if k is None else CameraIntrinsics(**{**k,
                                                                  "coeffs": tuple(k["coeffs"])}),
            depth_scale=float(d.get("depth_scale", 0.001)),
            T_tool0_tcp=a(d.get("T_tool0_tcp", np.eye(4).tolist())),  # type: ignore[arg-type]
            T_wrist_tcp=a(d.get("T_wrist_tcp", np.eye(4).tolist())),  # type: ignore[arg-type]
            robot_model=str(d.get("robot_model", "")),
            T_track_world=a(d.get("T_track_world")),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @property
    def hash(self) -> str:
        """12 hex digits identifying this calibration (same transforms -> same hash)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:12]


def achieved_rate_hz(rate_hz: float, samples: int, missed: int) -> float | None:
    """Grid samples per second of unpaused recording [Hz]: the grid rate ``rate_hz`` [Hz] times
    the share of its steps that got a sample (``samples`` of ``samples + missed``), i.e. samples
    per second of unpaused grid time; None when no grid step passed."""
    steps = samples + missed
    return None if steps <= 0 else rate_hz * samples / steps


@dataclass
class Summary:
    """What an episode turned out to hold. pauses: [(start_ns, end_ns, reason)] (monotonic);
    status: ``ok``, ``recovered`` or ``error``; error: the message of the failure, if any;
    drops: grid steps without a recorded sample; achieved_rate_hz: see :func:`achieved_rate_hz`
    (None when the recorder did not close the episode: a file recovered after a crash)."""

    frames: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    pauses: list[tuple[int, int, str]] = field(default_factory=list)
    infeasible_events: int = 0
    solution_switches: int = 0
    drops: int = 0
    achieved_rate_hz: float | None = None
    status: str = "ok"
    end_reason: str = ""
    error: str = ""

    @property
    def duration_s(self) -> float:
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) / 1e9

    def to_json(self) -> str:
        return json.dumps({**dataclasses.asdict(self), "duration_s": self.duration_s})

    @classmethod
    def from_json(cls, text: str) -> Summary:
        data = json.loads(text)
        names = {f.name for f in dataclasses.fields(cls)}
        s = cls(**{k: v for k, v in data.items() if k in names})
        s.pauses = [(int(a), int(b), str(r)) for a, b, r in s.pauses]
        return s


class SummaryBuilder:
    """Builds a Summary from the JSON messages of an episode, live or when recovering a file."""

    def __init__(self) -> None:
        self.summary = Summary()
        self._pause_start: tuple[int, str] | None = None

    def observe(self, topic: str, log_time_ns: int, payload: dict[str, Any]) -> None:
        from sessions import schema

        s = self.summary
        if topic == schema.SAMPLE:
            s.frames += 1
            s.first_ns = log_time_ns if s.first_ns is None else s.first_ns
            s.last_ns = log_time_ns
        elif topic == schema.PAUSE:
            if payload["event"] == "start" and self._pause_start is None:
                self._pause_start = (int(payload["t_ns"]), str(payload.get("reason", "")))
            elif payload["event"] == "end" and self._pause_start is not None:
                start, reason = self._pause_start
                s.pauses.append((start, int(payload["t_ns"]), reason))
                self._pause_start = None
        elif topic == schema.FEASIBILITY:
            if payload.get("kind") == "state" and payload.get("to_state") == "infeasible":
                s.infeasible_events += 1
            elif payload.get("kind") == "solution":
                s.solution_switches += 1
        elif topic == schema.EVENTS and payload.get("kind") == "drops":
            s.drops = max(s.drops, int(payload.get("data", {}).get("total", 0)))

    def close(self, end_ns: int | None) -> Summary:
        """Close an open pause at ``end_ns`` (or the last sample) and return the summary."""
        if self._pause_start is not None:
            start, reason = self._pause_start
            end = end_ns if end_ns is not None else (self.summary.last_ns or start)
            self.summary.pauses.append((start, max(start, end), reason))
            self._pause_start = None
        return self.summary
