"""The episode recorder: samples on the recording grid go to a writer thread through a bounded
queue; the live loop never waits for encoding or the disk.

Each ``RecordSample`` holds the latest item of every stream with that stream's own timestamp; a
stream's message is written only when it is newer than the one already written, and every sample
writes an ``/armimic/sample`` message naming the timestamps it refers to. When the queue is full
the sample is dropped and counted (events — pauses, feasibility, controller — are never dropped).
A write error (full disk, I/O error) stops the recording with a clear message; the chunks already
on disk are kept and the file is recovered. A full disk raises ``DiskFullError`` (typed, with the
samples kept and the free space), and so does starting an episode with less than
``RecorderConfig.min_free_mb`` free.

Foxglove views (``sessions.scene``), built in the writer thread: the robot's capsules at every
new q, the joint states, the hand skeleton, a downsampled cloud of the external depth frame every
``RecorderConfig.cloud_period_s`` (what the collision environment is built from, before the
operator's arm is cut out of it) and a ``/log`` line per event. Message stamps are Unix time.

Crash loss: the writer thread closes a chunk once its oldest message is ``chunk_seconds`` old,
also while no new sample arrives, so a SIGKILL loses at most that much written data plus the
samples still queued (at most ``max_pending``); docs/recording.md gives the measured figure.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from hal.jpeg import encode_jpeg
from hal.types import CameraFrame, EgocentricImage, FloatArray, RgbdFrame
from sessions import scene, schema
from sessions.episode import Calibration, EpisodeMeta, Summary, SummaryBuilder, achieved_rate_hz
from sessions.errors import DiskFullError, RecordingError, is_disk_full
from sessions.mcapfile import EpisodeWriter
from sessions.paths import free_bytes


@dataclass(frozen=True, slots=True)
class StampedPose:
    """A pose at its stream's time t_ns [ns]; frames from ``schema.POSES`` by name."""

    t_ns: int
    T: FloatArray


@dataclass(frozen=True, slots=True)
class HandJointsSample:
    """Hand joint positions (25, 3) [m] in world (HAND_JOINT_NAMES order, NaN = untracked)."""

    t_ns: int
    positions: FloatArray
    confidence: float


@dataclass(frozen=True, slots=True)
class JointSample:
    """Joint positions q (6,) [rad]; source: ``virtual`` (IK of the hand) or ``robot``."""

    t_ns: int
    q: FloatArray
    source: str = "virtual"


@dataclass(frozen=True, slots=True)
class GripperSample:
    """Gripper opening in [0, 1] (1 = open), binary command, thumb–index distance [m]."""

    t_ns: int
    opening: float
    closed: bool
    finger_distance: float = float("nan")


@dataclass(frozen=True)
class RecordSample:
    """One step of the recording grid at t_ns [ns]; poses keyed by ``schema.POSES`` names.
    ext: the primary camera's frame; cameras: the latest frame of each further camera by name
    (recorded under ``schema.cam_topic``, with depth where the frame has it)."""

    t_ns: int
    state: str = "tracking"
    poses: dict[str, StampedPose] = field(default_factory=dict)
    ext: RgbdFrame | None = None
    ego: EgocentricImage | None = None
    overlay: EgocentricImage | None = None
    hand: HandJointsSample | None = None
    joints: JointSample | None = None
    gripper: GripperSample | None = None
    cameras: Mapping[str, CameraFrame] = field(default_factory=dict)


MIN_FREE_ENV = "ARMIMIC_MIN_FREE_MB"
DEFAULT_MIN_FREE_MB = 500.0
# When set, every sample the recorder accepts appends "<episode id> <t_ns>" to this file with one
# unbuffered write (it survives a SIGKILL): what bench/crash_campaign.py measures the loss against.
SUBMIT_LOG_ENV = "ARMIMIC_RECORDER_SUBMIT_LOG"


@dataclass(frozen=True)
class RecorderConfig:
    """max_pending: samples queued before new ones are dropped; chunk_seconds: a chunk reaches the
    disk once it spans this much recording time or its oldest message is this old [s] (a crash
    loses at most that plus the samples still queued); jpeg_quality: external colour JPEG
    quality (0-100); cloud_period_s: time between two ``/ext/cloud`` point clouds [s]
    (0: none); block_when_full: wait for room instead of dropping — only for simulated
    time (a mock world stepped as fast as possible), where no real-time loop can be stalled;
    min_free_mb: free space an episode needs
    on the recordings' filesystem to start [MiB] (default $ARMIMIC_MIN_FREE_MB, else 500)."""

    max_pending: int = 16
    chunk_seconds: float = 0.5
    jpeg_quality: int = 90
    cloud_period_s: float = 1.0
    fsync: bool = True
    block_when_full: bool = False
    min_free_mb: float = field(
        default_factory=lambda: float(os.environ.get(MIN_FREE_ENV, DEFAULT_MIN_FREE_MB)))

    def __post_init__(self) -> None:
        if self.max_pending < 1:
            raise ValueError(f"max_pending must be >= 1, got {self.max_pending}")
        if not (0.0 < self.chunk_seconds <= 5.0):
            raise ValueError(f"chunk_seconds must be in (0, 5], got {self.chunk_seconds}")
        if not (0 <= self.jpeg_quality <= 100):
            raise ValueError(f"jpeg_quality must be in [0, 100], got {self.jpeg_quality}")
        if not self.cloud_period_s >= 0.0:
            raise ValueError(f"cloud_period_s must be >= 0, got {self.cloud_period_s}")
        if not self.min_free_mb >= 0.0:
            raise ValueError(f"min_free_mb must be >= 0, got {self.min_free_mb}")


EventCallback = Callable[[str, dict[str, Any]], None]


def event_log_line(topic: str, payload: dict[str, Any]) -> tuple[str, str, bool] | None:
    """The ``/log`` line of an event message: (source, text, is_warning); None for topics that
    are not events."""
    if topic == schema.FEASIBILITY:
        if payload.get("kind") == "state":
            to = str(payload.get("to_state"))
            why = f" ({payload['reason']})" if payload.get("reason") else ""
            return "feasibility", f"{payload.get('from_state')} -> {to}{why}", to == "infeasible"
        return "feasibility", f"IK solution {payload.get('solution_index')} selected (of " \
                              f"{payload.get('n_solutions')})", False
    if topic == schema.PAUSE:
        event = payload.get("event")
        return "pause", f"recording pause {event}: {payload.get('reason', '')}", event == "start"
    if topic == schema.CONTROLLER:
        return "controller", str(payload.get("event")), False
    if topic == schema.EVENTS:
        return "session", f"{payload.get('kind')}: {json.dumps(payload.get('data', {}))}", True
    return None


class Recorder:
    """Records one episode into ``path``. Thread-safe; ``submit`` never blocks.

    on_event(kind, data) is called (from the writer thread) on ``recorder_error`` and ``drops``.
    camera_poses: the further cameras' optical frames in world (4x4 [m]) where they are known,
    written once at the start as ``/cam/<name>/pose``.
    """

    def __init__(
        self,
        path: Path,
        meta: EpisodeMeta,
        calibration: Calibration,
        config: RecorderConfig | None = None,
        on_event: EventCallback | None = None,
        opener: Callable[[Path], IO[bytes]] | None = None,
        camera_poses: Mapping[str, FloatArray] | None = None,
    ) -> None:
        self.path = Path(path)
        self.meta = meta
        self.calibration = calibration
        self.config = config or RecorderConfig()
        self._on_event = on_event
        free = free_bytes(self.path.parent)
        if free < self.config.min_free_mb * 2**20:
            raise DiskFullError(self.path, 0, free, detail=(
                f"not starting episode {meta.id}: {free / 2**20:.1f} MB free on "
                f"{self.path.parent}, below the minimum of {self.config.min_free_mb:.0f} MB "
                f"(RecorderConfig.min_free_mb, ${MIN_FREE_ENV})"))  # fmt: skip
        try:
            self._writer = EpisodeWriter(self.path, meta, calibration, self.config.chunk_seconds,
                                         fsync=self.config.fsync, opener=opener)  # fmt: skip
        except OSError as exc:
            if is_disk_full(exc):
                raise DiskFullError(self.path, 0, free_bytes(self.path.parent), detail=(
                    f"cannot start episode {meta.id}: {exc}")) from exc  # fmt: skip
            raise
        log = os.environ.get(SUBMIT_LOG_ENV)
        self._submit_log = (os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
                            if log else None)  # fmt: skip
        self._flushed_at = self._writer.bytes_flushed
        self.samples_kept = 0
        self._builder = SummaryBuilder()
        self._items: collections.deque[tuple[str, Any]] = collections.deque()
        self._pending_samples = 0
        self._cv = threading.Condition()
        self._closing = False
        self._paused: str | None = None
        self._last_written: dict[str, int] = {}
        self._unix_offset = meta.wall_offset_ns
        self._next_cloud_ns: int | None = None
        self._last_drop_event_ns = -(10**18)
        self.drops = 0
        self.submitted = 0
        self.error: RecordingError | None = None
        self._summary: Summary | None = None
        if calibration.intrinsics is not None:
            self.event(schema.EXT_CALIBRATION, meta.t0_ns, schema.camera_calibration(
                self._unix(meta.t0_ns), "cam_ext", calibration.intrinsics))  # fmt: skip
        for name, T in (camera_poses or {}).items():
            _check_pose(f"camera_poses[{name!r}]", T)
            self.event(schema.cam_topic(name, "pose"), meta.t0_ns, schema.frame_transform(
                self._unix(meta.t0_ns), "world", schema.cam_frame_id(name), T))  # fmt: skip
        self._cameras_seen: set[str] = set()
        self._thread = threading.Thread(target=self._run, name=f"recorder-{meta.id}", daemon=True)
        self._thread.start()

    # ---- producer side (live loop) -------------------------------------------------------
    @property
    def paused(self) -> bool:
        return self._paused is not None

    @property
    def running(self) -> bool:
        return not self._closing and self.error is None

    def submit(self, sample: RecordSample) -> bool:
        """Queue a grid sample; False when it was dropped (queue full), paused or stopped.

        Raises ValueError naming the field when the sample is malformed (nothing is queued).
        """
        validate_sample(sample)
        with self._cv:
            if self._closing or self.error is not None or self._paused is not None:
                return False
            while self.config.block_when_full and self._pending_samples >= self.config.max_pending:
                self._cv.wait()
                if self._closing or self.error is not None:
                    return False
            if self._pending_samples >= self.config.max_pending:
                self.drops += 1
                if sample.t_ns - self._last_drop_event_ns >= 1_000_000_000:
                    self._last_drop_event_ns = sample.t_ns
                    self._items.append(("event", (schema.EVENTS, sample.t_ns, {
                        "t_ns": sample.t_ns, "kind": "drops", "data": {"total": self.drops}})))
                    self._cv.notify_all()
                return False
            self._pending_samples += 1
            self.submitted += 1
            self._items.append(("sample", sample))
            self._cv.notify_all()
            if self._submit_log is not None:  # under the lock: stop() closes it
                os.write(self._submit_log, f"{self.meta.id} {sample.t_ns}\n".encode())
        return True

    def count_drops(self, n: int) -> None:
        """Count ``n`` grid steps the live loop could not fill as drops (the row's ``drops``)."""
        with self._cv:
            self.drops += n

    def event(self, topic: str, t_ns: int, payload: Any) -> None:
        """Write an event message (JSON dict or protobuf) at t_ns [ns]; never dropped."""
        if isinstance(payload, dict):
            payload = {"t_ns": int(t_ns), **payload}
        with self._cv:
            if self._closing or self.error is not None:
                return
            self._items.append(("event", (topic, int(t_ns), payload)))
            self._cv.notify_all()

    def pause(self, t_ns: int, reason: str) -> None:
        """Stop accepting samples from t_ns [ns]; the pause is marked in the file."""
        if self._paused is None:
            self.event(schema.PAUSE, t_ns, {"event": "start", "reason": reason})
            self._paused = reason

    def resume(self, t_ns: int) -> None:
        if self._paused is not None:
            self.event(schema.PAUSE, t_ns, {"event": "end", "reason": self._paused})
            self._paused = None

    def stop(self, t_ns: int, end_reason: str = "stopped") -> Summary:
        """Drain the queue, close an open pause at t_ns, write the summary and footer.

        Returns the summary; its status is ``error`` (and ``error`` says why) when a write failed,
        in which case the file holds every chunk written before the failure (recover it).
        """
        self.resume(t_ns)
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        self._thread.join()
        with self._cv:
            if self._submit_log is not None:
                os.close(self._submit_log)
                self._submit_log = None
        assert self._summary is not None
        self._summary.end_reason = end_reason
        return self._summary

    # ---- writer thread -------------------------------------------------------------------
    def _run(self) -> None:
        try:
            while True:
                with self._cv:
                    while not self._items and not self._closing:
                        due = self._writer.flush_due_in_s()
                        if due == 0.0:
                            break
                        self._cv.wait(due)
                    if self._items:
                        kind, item = self._items.popleft()
                        if kind == "sample":
                            self._pending_samples -= 1
                            self._cv.notify_all()
                    elif self._closing:
                        break
                    else:
                        kind, item = "flush", None
                if kind == "sample":
                    self._write_sample(item)
                elif kind == "flush":  # no new message for chunk_seconds: close the chunk now
                    self._writer.flush()
                    self._note_flush()
                else:
                    self._write_event(*item)
            summary = self._builder.close(None)
            self._count_steps(summary)
            self._summary = summary
            self._writer.finish(summary)
        except Exception as exc:  # any failure must end in a kept, recoverable file
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        full = is_disk_full(exc)
        if full:
            self._writer.abort(keep_flushed_only=True)
        else:
            with contextlib.suppress(Exception):  # keep the chunk in progress if the disk takes it
                self._writer.flush()
                self._note_flush()
        summary = self._builder.close(None)
        if full:
            self.error = DiskFullError(self.path, self.samples_kept, free_bytes(self.path.parent))
            summary.frames = self.samples_kept
        else:
            self.error = RecordingError(f"recording {self.path.name} stopped: {exc}; the "
                                        f"{self.samples_kept} samples written before are kept")
        msg = str(self.error)
        summary.status, summary.error = "error", msg
        self._count_steps(summary)
        self._summary = summary
        with self._cv:
            self._items.clear()
            self._closing = True
            self._cv.notify_all()
        self._writer.abort()
        if self._on_event is not None:
            self._on_event("recorder_error", {"message": msg, "path": str(self.path)})

    def _count_steps(self, summary: Summary) -> None:
        """Drops (queue full, and grid steps the live loop missed: ``count_drops``) and the
        achieved rate: every grid step either got a submitted sample or is a drop."""
        with self._cv:
            summary.drops = self.drops
            summary.achieved_rate_hz = achieved_rate_hz(self.meta.rate_hz, self.submitted,
                                                        self.drops)  # fmt: skip

    def _unix(self, t_ns: int) -> int:
        """Session monotonic [ns] -> Unix time [ns] (the protobuf stamps)."""
        return int(t_ns) + self._unix_offset

    def _write_event(self, topic: str, t_ns: int, payload: Any) -> None:
        self._write(topic, t_ns, payload, t_ns)
        line = event_log_line(topic, payload) if isinstance(payload, dict) else None
        if line is not None:
            self._write(schema.LOG, t_ns, scene.log(self._unix(t_ns), *line), t_ns)

    def _write(self, topic: str, t_ns: int, payload: Any, log_time: int) -> None:
        self._writer.write(topic, log_time, t_ns, payload)
        if isinstance(payload, dict):
            self._builder.observe(topic, log_time, payload)
            if topic == schema.EVENTS and payload.get("kind") == "drops" and self._on_event:
                self._on_event("drops", dict(payload["data"]))
        self._note_flush()

    def _note_flush(self) -> None:
        """Count the samples safely on disk after a chunk closed (the writer flushes after adding
        the message that made it due, so a sample's own message is in the chunk it closes)."""
        if self._writer.bytes_flushed != self._flushed_at:
            self._flushed_at = self._writer.bytes_flushed
            self.samples_kept = self._builder.summary.frames

    def _fresh(self, stream: str, t_ns: int, streams: dict[str, int]) -> bool:
        streams[stream] = int(t_ns)
        if self._last_written.get(stream) == t_ns:
            return False
        self._last_written[stream] = int(t_ns)
        return True

    def _write_sample(self, s: RecordSample) -> None:
        grid, streams = s.t_ns, dict[str, int]()
        for name, pose in s.poses.items():
            topic, parent, child = schema.POSES[name]
            if self._fresh(name, pose.t_ns, streams):
                self._write(topic, pose.t_ns, schema.frame_transform(
                    self._unix(pose.t_ns), parent, child, pose.T), grid)  # fmt: skip
        if s.ext is not None and self._fresh("ext", s.ext.t_ns, streams):
            try:
                jpeg = encode_jpeg(s.ext.color, self.config.jpeg_quality)
            except ValueError as exc:
                raise RecordingError(str(exc)) from exc
            unix = self._unix(s.ext.t_ns)
            self._write(schema.EXT_COLOR, s.ext.t_ns,
                        schema.compressed_image(unix, "cam_ext", jpeg), grid)
            self._write(schema.EXT_DEPTH, s.ext.t_ns,
                        schema.depth_image(unix, "cam_ext", s.ext.depth), grid)
            self._write_cloud(s.ext, grid)
        for name, frame in s.cameras.items():
            if self._fresh(f"cam/{name}", frame.t_ns, streams):
                self._write_camera(name, frame, grid)
        for name, topic, img in (("ego", schema.EGO_COLOR, s.ego),
                                 ("overlay", schema.EGO_OVERLAY, s.overlay)):  # fmt: skip
            if img is not None and self._fresh(name, img.t_ns, streams):
                self._write(topic, img.t_ns, schema.compressed_image(
                    self._unix(img.t_ns), "head", img.jpeg), grid)  # fmt: skip
        if s.hand is not None and self._fresh("hand", s.hand.t_ns, streams):
            self._write(schema.HAND_JOINTS, s.hand.t_ns, {
                "t_ns": s.hand.t_ns, "frame_id": "world", "confidence": float(s.hand.confidence),
                "positions": _finite_or_none(s.hand.positions)}, grid)  # fmt: skip
            self._write(schema.HAND_SCENE, s.hand.t_ns,
                        scene.hand_scene(self._unix(s.hand.t_ns), s.hand.positions), grid)
        if s.joints is not None and self._fresh("joints", s.joints.t_ns, streams):
            from core.robot import JOINT_NAMES

            self._write(schema.JOINT_STATE, s.joints.t_ns, {
                "t_ns": s.joints.t_ns, "name": list(JOINT_NAMES),
                "position": [float(v) for v in s.joints.q], "source": s.joints.source}, grid)
            opening = None if s.gripper is None else float(s.gripper.opening)
            unix = self._unix(s.joints.t_ns)
            self._write(schema.ROBOT_JOINTS, s.joints.t_ns,
                        scene.joint_states(unix, s.joints.q, opening), grid)
            self._write(schema.ROBOT_SCENE, s.joints.t_ns,
                        scene.robot_scene(unix, s.joints.q, opening, s.state), grid)
        if s.gripper is not None and self._fresh("gripper", s.gripper.t_ns, streams):
            g = s.gripper
            fd = float(g.finger_distance)
            self._write(schema.GRIPPER, g.t_ns, {
                "t_ns": g.t_ns, "opening": float(g.opening), "closed": bool(g.closed),
                **({"finger_distance": fd} if np.isfinite(fd) else {})}, grid)  # fmt: skip
        step = self._builder.summary.frames
        self._write(schema.SAMPLE, grid, {"step": step, "t_ns": grid, "state": s.state,
                                          "streams": streams}, grid)  # fmt: skip


    def _write_camera(self, name: str, frame: CameraFrame, grid: int) -> None:
        """A further camera's colour (and depth); its intrinsics and info with its first frame."""
        unix, fid = self._unix(frame.t_ns), schema.cam_frame_id(name)
        depth = frame if isinstance(frame, RgbdFrame) else None
        if name not in self._cameras_seen:
            self._cameras_seen.add(name)
            if frame.intrinsics is not None:
                self._write(schema.cam_topic(name, "calibration"), frame.t_ns,
                            schema.camera_calibration(unix, fid, frame.intrinsics), grid)
            self._write(schema.cam_topic(name, "info"), frame.t_ns, {
                "t_ns": frame.t_ns, "name": name, "serial": frame.serial,
                "has_depth": depth is not None,
                "depth_scale": None if depth is None else float(depth.depth_scale)}, grid)
        try:
            jpeg = encode_jpeg(frame.color, self.config.jpeg_quality)
        except ValueError as exc:
            raise RecordingError(f"camera {name!r}: {exc}") from exc
        self._write(schema.cam_topic(name, "color"), frame.t_ns,
                    schema.compressed_image(unix, fid, jpeg), grid)
        if depth is not None:
            self._write(schema.cam_topic(name, "depth"), frame.t_ns,
                        schema.depth_image(unix, fid, depth.depth), grid)

    def _write_cloud(self, ext: RgbdFrame, grid: int) -> None:
        """A downsampled cloud of this depth frame, every ``cloud_period_s`` of stream time."""
        period = int(self.config.cloud_period_s * 1e9)
        if period == 0 or (self._next_cloud_ns is not None and ext.t_ns < self._next_cloud_ns):
            return
        self._next_cloud_ns = ext.t_ns + period
        self._write(schema.EXT_CLOUD, ext.t_ns, scene.depth_cloud(
            self._unix(ext.t_ns), ext.depth, ext.intrinsics, ext.depth_scale), grid)  # fmt: skip


def _check_pose(where: str, T: object) -> None:
    a = np.asarray(T)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"RecordSample.{where}: must be a finite 4x4 pose, got shape {a.shape}")


def validate_sample(s: RecordSample) -> None:
    """Reject a malformed sample with an error naming the field."""
    for name, pose in s.poses.items():
        if name not in schema.POSES:
            raise ValueError(f"RecordSample.poses: unknown pose {name!r}; valid: "
                             f"{', '.join(schema.POSES)}")  # fmt: skip
        _check_pose(f"poses[{name!r}]", pose.T)
    if s.ext is not None:
        c, d = s.ext.color, s.ext.depth
        if c.dtype != np.uint8 or c.ndim != 3 or c.shape[2] != 3:
            raise ValueError(f"RecordSample.ext.color: must be HxWx3 uint8, got {c.dtype} "
                             f"{c.shape}")
        if d.dtype != np.uint16 or d.shape != c.shape[:2]:
            raise ValueError(f"RecordSample.ext.depth: must be uint16 {c.shape[:2]}, got "
                             f"{d.dtype} {d.shape}")  # fmt: skip
    for name, frame in s.cameras.items():
        c = frame.color
        if schema.cam_topic_parts(schema.cam_topic(name, "color")) != (name, "color"):
            raise ValueError(f"RecordSample.cameras: {name!r} is not a usable camera name")
        if c.dtype != np.uint8 or c.ndim != 3 or c.shape[2] != 3:
            raise ValueError(f"RecordSample.cameras[{name!r}].color: must be HxWx3 uint8, got "
                             f"{c.dtype} {c.shape}")  # fmt: skip
        if isinstance(frame, RgbdFrame) and (frame.depth.dtype != np.uint16
                                             or frame.depth.shape != c.shape[:2]):  # fmt: skip
            raise ValueError(f"RecordSample.cameras[{name!r}].depth: must be uint16 "
                             f"{c.shape[:2]}, got {frame.depth.dtype} {frame.depth.shape}")
    for name in ("ego", "overlay"):
        img = getattr(s, name)
        if img is not None and not bytes(img.jpeg[:2]) == b"\xff\xd8":
            raise ValueError(f"RecordSample.{name}: not a JPEG (no SOI marker)")
    if s.joints is not None:
        q = np.asarray(s.joints.q)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"RecordSample.joints.q: must be 6 finite angles, got {q.tolist()}")
    if s.hand is not None and np.shape(s.hand.positions) != (25, 3):
        raise ValueError(f"RecordSample.hand.positions: must be (25, 3), got "
                         f"{np.shape(s.hand.positions)}")  # fmt: skip
    if s.gripper is not None and not 0.0 <= float(s.gripper.opening) <= 1.0:
        raise ValueError(f"RecordSample.gripper.opening: must be in [0, 1], got "
                         f"{s.gripper.opening}")  # fmt: skip


def _finite_or_none(a: FloatArray) -> list[list[float | None]]:
    return [[float(v) if np.isfinite(v) else None for v in row] for row in np.asarray(a)]
