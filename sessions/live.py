"""The live session engine: headset samples in, a feasible virtual robot and feedback out, episodes
recorded on a 10 Hz grid.

Per headset sample: wrist pose (tracking frame) → ``world`` (fixed from the first head pose) → TCP
target (the hand-to-TCP offset) → robot ``base`` frame → IK on the current branch + feasibility
(``core.feasibility.FeasibilityMonitor``) → feedback to the headset. Each new camera frame refreshes
the collision environment, minus the operator's hand and forearm. Controller: trigger cycles IK
solutions, grip + joystick moves the base (kept per collection set), Y starts and X ends a
recording. Recording pauses while the robot is infeasible, awaiting realignment, the hand is lost
or the link is stale, and resumes when tracking again; pauses are marked in the episode.

Drive it step by step (``tick()`` advances a stepped simulated world by ``sim_dt_s`` and
processes one sample, as fast as the CPU allows) or in real time in a thread (``start()`` /
``stop()``). Front ends read ``status()`` (a frozen snapshot), subscribe to ``events`` (one
dataclass per kind, ``sessions.events``) and add controller input with ``inject_controller``.

With a simulated world that reveals its set-up (``hal.base.SimWorld.revealed``) its truth is the
calibration: each world the session sees (a new ``generation`` after a restart) brings its own
base and camera, and the session starts afresh on it (world frame, tracker, recording grid), as a
new session would. Otherwise (real devices, or a world that hides its truth) the camera comes from
the stored calibration or a board re-anchor, the base from its placement relative to the camera,
the table plane from the board on the table (``sessions.anchor``); without a camera pose a
``robot`` session refuses to record, and a ``teleop`` session holds the arm, unless
``no_environment`` says to go without the depth collision check. A ``teleop`` session's gate
checks every command against each camera frame's depth with the measured robot and the tracked
operator removed (``sessions.teleop.TeleopDriver.see``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from core.kinematics import fk
from core.poses import invert
from hal.base import RevealedPoses, SimWorld
from hal.errors import DeviceError, DeviceTimeoutError
from hal.factory import Devices
from hal.types import (
    INDEX_TIP,
    THUMB_TIP,
    ControllerState,
    EgocentricImage,
    Feedback,
    FeedbackState,
    FloatArray,
    HeadsetSample,
    LinkStatus,
    RecordingState,
    RgbdFrame,
)
from sessions.anchor import (
    CALIBRATE_CAMERA,
    DEFAULT_CAMERA,
    CameraAnchor,
    board_in_camera,
    is_drift,
    migrate_track_base,
    pose_difference,
    reanchor_from_board,
    save_cam_base,
    stored_cam_base,
    stored_camera,
    table_z_in_base,
)
from sessions.base_calibration import load_base
from sessions.calibrate import MIN_BOARD_IMAGES
from sessions.cameras import ExtraCameras
from sessions.capture import EpisodeCapture
from sessions.controls import ControllerEdges, ControllerInjection, Gestures
from sessions.episode import MODALITIES, Calibration, achieved_rate_hz, check_choice
from sessions.errors import RecordingError, RecordingRefusedError
from sessions.events import (
    BaseMoved,
    CalibrationDrift,
    CameraAnchored,
    EventBus,
    LinkChanged,
    RecorderFailed,
    RecordingPaused,
    RecordingRefused,
    RecordingResumed,
    RecordingStarted,
    RecordingStopped,
    SamplesDropped,
    SessionFailed,
    SolutionChanged,
    StateChanged,
    WorldFrameSet,
    WorldRestarted,
)
from sessions.operator_mask import held_capsule, operator_capsules, to_frame
from sessions.recorder import (
    GripperSample,
    HandJointsSample,
    JointSample,
    RecorderConfig,
    RecordSample,
    StampedPose,
)
from sessions.store import EpisodeRecord, EpisodeStore
from sessions.teleop import TeleopDriver, teleop_driver
from sessions.tracking import Tracker, TrackResult, make_tracker

if TYPE_CHECKING:
    from core.feasibility import FeasibilityEvent


@dataclass(frozen=True)
class LiveConfig:
    """Settings of a live session.

    modality: robot | hand | teleop | rollout. rate_hz: recording grid [Hz]. T_wrist_tcp: TCP
    target in the wrist frame (None: the default hand-to-gripper offset). T_track_cam: external
    camera (optical frame) in the headset's tracking frame (None: a simulated world's revealed
    one, else the stored ``track_cam`` calibration of ``camera``, else a board re-anchor once the
    board is seen by both cameras; see ``sessions.anchor``). T_track_base: robot base for the
    whole session (None: a simulated world's revealed one, else the stored placement relative to
    the camera, else 0.5 m ahead of the first head pose). camera: the external camera's name in
    the calibrations. no_environment: record without the depth collision check (stored in each
    episode); without it a ``robot`` session with no camera pose refuses to record.
    reanchor_period_s: how often the board is looked for in both cameras [s] (re-anchoring a
    session without a camera pose, and checking a stored one for drift).
    sim_dt_s: world step of one ``tick`` [s]; camera_period_s: how often ``tick`` reads the camera
    [s]; stale_s: link stale after this long without a sample [s]; jog_speed [m/s] and
    jog_yaw_rate [rad/s] at full joystick; max_episode_s: stop a recording after this long;
    voxel_m: environment point-cloud voxel [m]; gripper_close_m / gripper_open_m: thumb–index
    distance [m] closing / re-opening the binary gripper command (hysteresis);
    environment_margin_m: clearance to the depth cloud counted as a collision [m]; scene_prior:
    remember the scene behind the operator's hand and arm (``sessions.scene_prior``);
    table_z_m: z of the table top in the robot base frame [m], from calibration: the robot's links
    are kept above it even where objects hide the table from the camera (None: the simulated
    world's table when there is one, else no table plane).
    """

    modality: str = "robot"
    task: str = "pickplace"
    operator: str = ""
    collection_set: str = "default"
    rate_hz: float = 10.0
    data_dir: str | None = None
    T_wrist_tcp: FloatArray | None = None
    T_track_cam: FloatArray | None = None
    T_track_base: FloatArray | None = None
    sim_dt_s: float = 1.0 / 72.0
    camera_period_s: float = 0.1
    stale_s: float = 0.15
    jog_speed: float = 0.10
    jog_yaw_rate: float = 0.5
    max_episode_s: float | None = None
    voxel_m: float = 0.01
    gripper_close_m: float = 0.055
    gripper_open_m: float = 0.07
    environment_margin_m: float = 0.0
    scene_prior: bool = True
    table_z_m: float | None = None
    camera: str = DEFAULT_CAMERA
    no_environment: bool = False
    reanchor_period_s: float = 5.0
    recorder: RecorderConfig = field(default_factory=RecorderConfig)

    def __post_init__(self) -> None:
        check_choice("modality", self.modality, MODALITIES)
        for name in ("rate_hz", "sim_dt_s", "camera_period_s", "stale_s", "reanchor_period_s"):
            if not float(getattr(self, name)) > 0.0:
                raise ValueError(f"LiveConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("T_wrist_tcp", "T_track_cam", "T_track_base"):
            T = getattr(self, name)
            if T is not None and (np.shape(T) != (4, 4) or not np.all(np.isfinite(T))):
                raise ValueError(f"LiveConfig.{name} must be a finite 4x4 pose")


@dataclass(frozen=True)
class ProcessedSample:
    """What one processed sample (or a stale poll) produced: the feedback sent and whether a
    grid sample was submitted to the recorder."""

    t_ns: int
    feedback: Feedback
    recorded: bool
    stale: bool


@dataclass(frozen=True)
class RecordingStatus:
    """The episode in progress. frames: grid samples submitted; missed_steps: grid steps that
    passed with no sample (each one a drop); achieved_rate_hz: frames per second of unpaused
    recording (None before a second of it); elapsed_s: since the start [s, session clock]."""

    episode_id: str
    paused: bool
    elapsed_s: float
    frames: int
    missed_steps: int
    achieved_rate_hz: float | None


@dataclass(frozen=True)
class SessionStatus:
    """A snapshot of the session for front ends (``LiveSession.status``).

    state / reason: what the headset is told (``FeedbackState`` value; ``stale`` while the link
    is); track: the last feasibility result (None before the first sample); feedback: the last
    feedback sent; link: the headset link's own view; recording: the episode in progress or
    None; T_world_base / T_world_cam [m]: the calibration now (None until the world frame is
    set); episodes: episodes finished in this session; error: the last failure of the real-time
    loop or the recorder (None: none); frame: the last camera frame; camera_frames: distinct
    camera frames read so far; running: the real-time thread is alive. calibration: where the
    camera pose came from (None: unknown); calibration_text: that in one line for the UI
    ("calibration: touch 4.1 mm, 2 h ago"); drift: the last board re-anchor's disagreement with
    the camera pose in use [mm, deg] when above ``sessions.anchor.DRIFT_MM`` / ``DRIFT_DEG``;
    environment_off: why the depth collision check is off (None: on)."""

    t_ns: int
    state: str
    reason: str | None
    track: TrackResult | None
    feedback: Feedback | None
    link: LinkStatus
    recording: RecordingStatus | None
    T_world_base: FloatArray | None
    T_world_cam: FloatArray | None
    episodes: int
    error: str | None
    frame: RgbdFrame | None
    camera_frames: int
    running: bool
    calibration: CameraAnchor | None = None
    calibration_text: str = "calibration: none"
    drift: tuple[float, float] | None = None
    environment_off: str | None = None


def _recorder_payload(ev: FeasibilityEvent) -> dict[str, object]:
    """A feasibility transition as the recorder's ``/feasibility`` message."""
    return {"kind": "state", "from_state": ev.from_state.value, "to_state": ev.to_state.value,
            "reason": None if ev.reason is None else ev.reason.value}  # fmt: skip


class LiveSession:
    """One live collection session over ``devices``. clock: session time [ns], the clock the
    headset's sample stamps are on (default: ``HeadsetLink.clock_ns``). events: the EventBus
    the UI subscribes to. finished: index rows of the episodes recorded so far.
    """

    def __init__(self, devices: Devices, config: LiveConfig | None = None,
                 store: EpisodeStore | None = None,
                 clock: Callable[[], int] | None = None) -> None:  # fmt: skip
        self.devices = devices
        self.world: SimWorld | None = devices.world
        self.config = config or LiveConfig()
        self.store = store or EpisodeStore(self.config.data_dir)
        self.root = self.store.root
        self.clock = clock or devices.headset.clock_ns
        self.events = EventBus()
        self.capture: EpisodeCapture | None = None
        self.finished: list[EpisodeRecord] = []
        self.errors: list[str] = []
        self._failure_lock = threading.Lock()
        self._failures_reported: set[str] = set()
        self._injected = ControllerInjection()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self._last_feedback: Feedback | None = None
        self._frame: RgbdFrame | None = None
        self._ego: EgocentricImage | None = None
        self._extra = ExtraCameras(devices)
        self._camera_frames = 0
        self._begin_world()

    # ---- set-up ----------------------------------------------------------------------------
    def _begin_world(self) -> None:
        """Everything that belongs to one set-up: world frame, camera, base, tracker, grid."""
        world = self.world
        self._world_generation = None if world is None else world.generation
        self._edges = ControllerEdges()
        self._T_world_track: FloatArray | None = None
        self._anchor = self._initial_anchor()
        self._T_track_cam = None if self._anchor is None else self._anchor.T_track_cam
        self._drift: tuple[float, float] | None = None
        self._next_reanchor_ns: int | None = None
        self._board_views: deque[EgocentricImage] = deque(maxlen=MIN_BOARD_IMAGES)
        self._T_track_base = self._initial_base()
        self._base_unsaved = False
        self.tracker: Tracker = self._make_tracker()
        self.teleop = self._make_teleop()
        self._T_wrist_tcp = self._initial_wrist_tcp()
        self._last_sample: HeadsetSample | None = None
        self._last_result: TrackResult | None = None
        self._frame = None
        self._extra.reset()
        self._next_camera_ns: int | None = None
        self._next_grid_ns = 0
        self._missed_steps = 0
        self._stale = False
        self._last_t_ns = 0

    def _make_tracker(self) -> Tracker:
        c = self.config
        return make_tracker(c.modality, c.gripper_close_m, c.gripper_open_m,
                            c.environment_margin_m, c.scene_prior, self._table_z())  # fmt: skip

    def _make_teleop(self) -> TeleopDriver | None:
        """The real arm's driver in a ``teleop`` session (``sessions.teleop``), else None."""
        robot = self.devices.robot
        if self.config.modality != "teleop" or robot is None:
            return None
        return teleop_driver(robot, self.config.sim_dt_s, self._table_z())

    def _follow_world(self) -> None:
        """Start afresh when the simulated world restarted (ending an episode recorded in the
        old one: its calibration would not hold in the new)."""
        world = self.world
        if world is None or world.generation == self._world_generation:
            return
        self.stop_recording(reason="the simulated world restarted")
        self._begin_world()
        self.events.publish(WorldRestarted(self.clock(), world.seed))

    def _revealed_world(self) -> RevealedPoses | None:
        return None if self.world is None else self.world.revealed

    def _table_z(self) -> float | None:
        """Table top z in the base frame [m]: configured, else the simulated world's revealed
        one (its table top is z = 0 of its frame, the base stands level on it), else the board's
        plane seen by the camera now (it lies on the table), else None."""
        if self.config.table_z_m is not None:
            return float(self.config.table_z_m)
        revealed = self._revealed_world()
        if revealed is not None:
            return -float(revealed.T_world_base[2, 3])
        if self._T_track_cam is None or self._T_track_base is None:
            return None
        board = board_in_camera(self.devices.camera)
        if board is None:
            return None
        return table_z_in_base(board.T_cam_board, invert(self._T_track_cam) @ self._T_track_base)

    def _initial_base(self) -> FloatArray | None:
        """Robot base in the tracking frame [m]: configured, else revealed, else the stored
        placement relative to the camera (``sessions.anchor.stored_cam_base``, the old
        ``T_track_base`` file of the set converted once), else None (placed at the first
        sample). Without a camera pose only the old file can place it."""
        if self.config.T_track_base is not None:
            return np.asarray(self.config.T_track_base, dtype=np.float64)
        revealed = self._revealed_world()
        if revealed is not None:
            return np.array(revealed.T_world_base, dtype=np.float64)
        T_track_cam = self._T_track_cam
        if T_track_cam is None:
            return load_base(self.root, self.config.collection_set)
        T_cam_base = stored_cam_base(self.root, self.config.camera)
        if T_cam_base is None:
            T_cam_base = migrate_track_base(self.root, self.config.collection_set,
                                            self.config.camera, T_track_cam)  # fmt: skip
        return None if T_cam_base is None else T_track_cam @ T_cam_base

    def _initial_wrist_tcp(self) -> FloatArray:
        if self.config.T_wrist_tcp is not None:
            return np.asarray(self.config.T_wrist_tcp, dtype=np.float64)
        return self.tracker.default_wrist_tcp()

    def _initial_anchor(self) -> CameraAnchor | None:
        """The camera pose at the start (``LiveConfig.T_track_cam`` docstring)."""
        if self.config.T_track_cam is not None:
            return CameraAnchor("config", np.asarray(self.config.T_track_cam, dtype=np.float64))
        revealed = self._revealed_world()
        if revealed is not None:
            return CameraAnchor("revealed", np.array(revealed.T_world_cam, dtype=np.float64))
        return stored_camera(self.root, self.config.camera)

    @property
    def T_world_base(self) -> FloatArray | None:
        """Robot base in world [m] (None until the world frame is set)."""
        if self._T_world_track is None or self._T_track_base is None:
            return None
        return self._T_world_track @ self._T_track_base

    @property
    def T_world_cam(self) -> FloatArray | None:
        """External camera (optical frame) in world [m] (None while unknown)."""
        if self._T_world_track is None or self._T_track_cam is None:
            return None
        return self._T_world_track @ self._T_track_cam

    def calibration(self) -> Calibration:
        """The transforms episodes recorded now are stored with."""
        frame = self._frame
        T_wb = self.T_world_base
        return Calibration(
            T_world_base=T_wb if T_wb is not None else np.eye(4), T_world_cam=self.T_world_cam,
            intrinsics=None if frame is None else frame.intrinsics,
            depth_scale=0.001 if frame is None else frame.depth_scale,
            T_tool0_tcp=self.tracker.tcp(), T_wrist_tcp=self._T_wrist_tcp,
            T_track_world=None if self._T_world_track is None else invert(self._T_world_track),
        )  # fmt: skip

    # ---- front-end API ---------------------------------------------------------------------
    def inject_controller(self, state: ControllerState, samples: int = 1) -> None:
        """Merge ``state`` into the next ``samples`` headset samples processed (the console's
        keys as a second left controller: the trigger cycles IK solutions, grip + joystick jogs
        the base, exactly as the headset's controller does)."""
        self._injected.press(state, samples)

    def status(self) -> SessionStatus:
        """A consistent snapshot of what the session is doing now."""
        with self._lock:
            r, fb = self._last_result, self._last_feedback
            state = "stale" if self._stale else (r.state if r is not None else "connecting")
            reason = "stale" if self._stale else (None if r is None else r.reason)
            return SessionStatus(
                t_ns=self._last_t_ns, state=state, reason=reason, track=r, feedback=fb,
                link=self.devices.headset.link_status(), recording=self._recording_status(),
                T_world_base=self.T_world_base, T_world_cam=self.T_world_cam,
                episodes=len(self.finished), error=self.errors[-1] if self.errors else None,
                frame=self._frame, camera_frames=self._camera_frames,
                running=self._thread is not None and self._thread.is_alive(),
                calibration=self._anchor, calibration_text=self._calibration_text(),
                drift=self._drift, environment_off=self.environment_off(),
            )  # fmt: skip

    def _calibration_text(self) -> str:
        a = self._anchor
        if a is None:
            return f"calibration: none (run `{CALIBRATE_CAMERA}`)"
        text = a.text(time.time())
        if self._drift is not None:
            text += f"; DRIFT {self._drift[0]:.0f} mm / {self._drift[1]:.1f} deg from the board"
        return text

    def environment_off(self) -> str | None:
        """Why the depth collision check is off now (None: it is on)."""
        if self.config.modality not in ("robot", "teleop"):
            return f"{self.config.modality} modality: no virtual robot to check"
        if self.config.no_environment:
            return "off by request (--no-environment)"
        if self.devices.camera is None:
            return "no external camera configured"
        if self._T_track_cam is None:
            return f"no calibration of camera {self.config.camera!r}"
        return None

    def _teleop_hold(self) -> str | None:
        """Why the teleoperated arm must not move now (None: it may): no depth check (no camera,
        or no calibration of it) unless ``no_environment`` says to go without, or no depth frame
        seen yet."""
        if self.config.no_environment:
            return None
        off = self.environment_off()
        if off is not None:
            return f"{off}: the arm is held (run `{CALIBRATE_CAMERA}`, or --no-environment)"
        if self.teleop is not None and not self.teleop.has_environment:
            return "no depth frame of the external camera yet"
        return None

    def _recorded_without_check(self) -> bool:
        return self.config.modality in ("robot", "teleop") and self.environment_off() is not None

    def recording_refusal(self) -> str | None:
        """Why a recording would be refused now (None: it may start): a ``robot`` session with
        an external camera records only with the depth collision check on, unless
        ``no_environment`` says not (without a camera there is no check to lose: the episode's
        ``no_environment`` says it was off)."""
        off = self.environment_off()
        if (off is None or self.config.modality != "robot" or self.config.no_environment
                or self.devices.camera is None):  # fmt: skip
            return None
        return (f"cannot record: {off}, so the depth collision check would be off; run "
                f"`{CALIBRATE_CAMERA}` (or record with --no-environment to go without it)")

    def _recording_status(self) -> RecordingStatus | None:
        cap = self.capture
        if cap is None:
            return None
        rec = cap.recorder
        return RecordingStatus(
            episode_id=cap.id, paused=rec.paused,
            elapsed_s=max(0, self._last_t_ns - rec.meta.t0_ns) / 1e9, frames=rec.submitted,
            missed_steps=self._missed_steps, achieved_rate_hz=self._achieved_rate(cap),
        )  # fmt: skip

    def _achieved_rate(self, cap: EpisodeCapture) -> float | None:
        """``sessions.episode.achieved_rate_hz`` so far: missed grid steps and samples the
        recorder dropped count against it (None before a second of grid steps)."""
        frames, missed = cap.recorder.submitted, self._missed_steps + cap.recorder.drops
        if frames + missed < self.config.rate_hz:
            return None
        return achieved_rate_hz(self.config.rate_hz, frames, missed)

    # ---- driving ---------------------------------------------------------------------------
    def tick(self) -> ProcessedSample | None:
        """Advance a stepped simulated world by ``sim_dt_s`` and process the newest sample."""
        if self.world is not None and not self.world.realtime:
            self.world.step(self.config.sim_dt_s)
        return self.poll()

    def poll(self, wait_s: float = 0.0) -> ProcessedSample | None:
        """Read the devices once and process what is new (real-time loops call this).

        wait_s: how long to wait for a new headset sample [s] (``HeadsetLink.read_next``); the
        wait holds no lock, so controls stay responsive meanwhile."""
        with self._lock:
            self._follow_world()
        sample = self.devices.headset.read_next(wait_s)
        with self._lock:
            if sample is not None:
                return self.process(sample)
            now = self.clock()
            self._read_camera(now)
            last = self._last_sample
            if last is None or now - last.t_ns > self.config.stale_s * 1e9:
                return self._on_stale(now)
            return None

    def start(self, period_s: float = 1.0 / 120.0) -> None:
        """Run ``poll`` in a background thread (waiting up to ``period_s`` [s] for each sample)
        until ``stop``. A device error or a failed recording is published and the loop goes on;
        a failed recording is stopped, keeping what it wrote."""
        if self._thread is not None:
            raise RuntimeError("the live session is already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True,
                                        name="live-session")  # fmt: skip
        self._thread.start()

    def _run(self, period_s: float) -> None:
        while not self._stop.is_set():
            try:
                self.poll(wait_s=period_s)
            except RecordingError as exc:
                self._recorder_failed(str(exc))
                try:  # what it wrote is saved and indexed; stopping says the same error again
                    self.stop_recording(reason=f"recorder failed: {exc}")
                except RecordingError as again:
                    self._recorder_failed(str(again))
            except (DeviceError, ValueError) as exc:
                self._fail(str(exc), SessionFailed)
                self._stop.wait(period_s)

    def _recorder_failed(self, message: str) -> None:
        """Publish a recording's failure once: the recorder's writer thread and this loop both
        see it, in either order (a lock of its own: the writer must never wait on the session)."""
        with self._failure_lock:
            if message in self._failures_reported:
                return
            self._failures_reported.add(message)
        self._fail(message, RecorderFailed)

    def _fail(self, message: str, kind: type[RecorderFailed | SessionFailed | RecordingRefused]) -> None:  # noqa: E501
        self.errors.append(message)
        self.events.publish(kind(self.clock(), message))

    def stop(self) -> None:
        """Stop the thread (if running) and end a recording in progress."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self.stop_recording(reason="session stopped")

    # ---- one sample ------------------------------------------------------------------------
    def process(self, sample: HeadsetSample) -> ProcessedSample:
        """Process one headset sample (see the module docstring); returns the feedback sent."""
        with self._lock:
            sample = dataclasses.replace(sample,
                                         controller=self._injected.merge(sample.controller))
            t = int(sample.t_ns)
            self._last_t_ns = max(self._last_t_ns, t)
            if self._stale:
                self._stale = False
                self.events.publish(LinkChanged(t, healthy=True))
            if self._T_world_track is None:
                self._init_world(sample)
            self._last_sample = sample  # the hand the camera frame is masked with
            self._read_camera(self.clock())
            gestures = self._edges.update(sample.controller)
            self._apply_gestures(gestures, sample)
            result = self._track(sample)
            if self.teleop is not None:  # the hand drives the real arm, through the gate
                if result.state != "tracking":
                    # paused: the operator comes back to the arm they watch, which stopped
                    # short of the last target (sessions.teleop); resume there
                    self.tracker.hold_at(self.teleop.measured_q())
                result = self.teleop.drive(result, t, self._teleop_hold())
            self._last_result = result
            ego = self.devices.headset.read_image()
            if ego is not None and (self._ego is None or ego.t_ns != self._ego.t_ns):
                self._ego = ego
                self._reanchor(ego, t)
            recorded = self._record(t, sample, result)
            feedback = self._feedback(result)
            self._last_feedback = feedback
            self.devices.headset.send_feedback(feedback)
            return ProcessedSample(t, feedback, recorded, False)

    def _init_world(self, sample: HeadsetSample) -> None:
        T_track_world = self.tracker.world_from_head(sample.T_head)
        self._T_world_track = invert(T_track_world)
        if self._T_track_base is None:
            ahead = T_track_world.copy()
            ahead[:3, 3] += T_track_world[:3, 0] * 0.5 - np.array([0.0, 0.0, 0.4])
            self._T_track_base = ahead
        self.events.publish(WorldFrameSet(sample.t_ns, T_track_world))

    def _apply_gestures(self, g: Gestures, sample: HeadsetSample) -> None:
        t = sample.t_ns
        if g.next_solution and self.config.modality == "robot":
            result = self.tracker.next_solution(t)
            if result is not None and result.solution_index is not None:
                self.events.publish(SolutionChanged(t, result.solution_index, result.n_solutions))
                if self.capture is not None:
                    self.capture.recorder.event("/feasibility", t, {
                        "kind": "solution", "solution_index": result.solution_index,
                        "n_solutions": result.n_solutions})  # fmt: skip
        if g.jog is not None and self.capture is None and self._T_world_track is not None:
            self._jog(g, t)
        elif self._base_unsaved:  # the grip was let go: the placement is done
            self._save_base()
        if g.start_recording:
            self._start_from_gesture(t)
        if g.stop_recording:
            self.stop_recording(t, reason="operator pressed X")
        if self.capture is not None and (g.start_recording or g.stop_recording
                                         or g.next_solution):  # fmt: skip
            c = sample.controller
            event = "y" if g.start_recording else "x" if g.stop_recording else "trigger"
            self.capture.recorder.event("/controller", t, {
                "event": event, "trigger": c.trigger, "grip": c.grip, "x": c.x, "y": c.y,
                "joystick": list(c.joystick)})  # fmt: skip

    def _jog(self, g: Gestures, t_ns: int) -> None:
        """Move the base in world: joystick y forward (world x), x sideways, yaw about z."""
        assert self._T_world_track is not None and self._T_track_base is not None
        dt = self.config.sim_dt_s
        jx, jy = g.jog or (0.0, 0.0)
        T_wb = self._T_world_track @ self._T_track_base
        T_wb[:3, 3] += np.array([jy, -jx, 0.0]) * self.config.jog_speed * dt
        a = -g.jog_yaw * self.config.jog_yaw_rate * dt
        Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
        T_wb[:3, :3] = Rz @ T_wb[:3, :3]
        self._T_track_base = invert(self._T_world_track) @ T_wb
        self._base_unsaved = True
        self.tracker.base_moved()
        self.events.publish(BaseMoved(t_ns, T_wb))

    def _save_base(self) -> None:
        """Store the jogged base relative to the camera (``cam_base``), so it survives a new
        headset session; without a camera pose it cannot be, and is kept for this session."""
        self._base_unsaved = False
        if self._T_track_cam is not None and self._T_track_base is not None:
            save_cam_base(self.root, self.config.camera,
                          invert(self._T_track_cam) @ self._T_track_base)  # fmt: skip

    def _start_from_gesture(self, t_ns: int) -> None:
        """Y pressed: start, or publish why not (the loop goes on)."""
        try:
            self.start_recording(t_ns)
        except RecordingRefusedError as exc:
            self._fail(str(exc), RecordingRefused)

    def _reanchor(self, ego: EgocentricImage, t_ns: int) -> None:
        """Look for the board in the camera and the last MIN_BOARD_IMAGES headset images every
        ``reanchor_period_s``: it places a camera with no pose yet, and checks a stored one for
        drift (``CalibrationDrift``)."""
        frame, anchor = self._frame, self._anchor
        if anchor is not None and anchor.source in ("config", "revealed"):
            return
        if ego.T_head is None or ego.intrinsics is None or ego.T_head_cam is None:
            return  # a headset that does not say where its camera was cannot re-anchor
        self._board_views.append(ego)
        if frame is None or len(self._board_views) < MIN_BOARD_IMAGES:
            return
        if self._next_reanchor_ns is not None and t_ns < self._next_reanchor_ns:
            return
        self._next_reanchor_ns = t_ns + int(self.config.reanchor_period_s * 1e9)
        found = reanchor_from_board([frame], list(self._board_views), time.time())
        if found is None:
            return
        if anchor is None:
            self._anchored(found, t_ns)
        elif is_drift(anchor.T_track_cam, found.T_track_cam):
            self._drift = pose_difference(anchor.T_track_cam, found.T_track_cam)
            self.events.publish(CalibrationDrift(t_ns, *self._drift))
        else:
            self._drift = None

    def _anchored(self, anchor: CameraAnchor, t_ns: int) -> None:
        """The first camera pose of this set-up: the base placed relative to the camera and the
        table plane follow (before a recording only; one in progress keeps its set-up)."""
        self._anchor, self._T_track_cam = anchor, anchor.T_track_cam
        if self.capture is None:
            base = self._initial_base()
            if base is not None:
                self._T_track_base = base
            self.tracker = self._make_tracker()
        self.events.publish(CameraAnchored(t_ns, anchor.source, anchor.residual_mm))

    def _track(self, sample: HeadsetSample) -> TrackResult:
        W = self._T_world_track
        T_world_base = self.T_world_base
        assert W is not None and T_world_base is not None
        T_world_wrist = None
        if sample.hand_tracked and sample.T_wrist is not None:
            T_world_wrist = W @ sample.T_wrist
        hand = None if sample.hand_joints is None else sample.hand_joints @ W[:3, :3].T + W[:3, 3]
        T_base_tcp = None
        if T_world_wrist is not None:
            T_base_tcp = invert(T_world_base) @ T_world_wrist @ self._T_wrist_tcp
        finger = float("nan")
        if hand is not None and np.all(np.isfinite(hand[[THUMB_TIP, INDEX_TIP]])):
            finger = float(np.linalg.norm(hand[THUMB_TIP] - hand[INDEX_TIP]))
        before = self._last_result.state if self._last_result is not None else "tracking"
        result = self.tracker.step(T_base_tcp, sample.t_ns, finger, T_world_wrist, hand)
        if result.state != before:
            self.events.publish(StateChanged(sample.t_ns, before, result.state, result.reason))
        self._record_feasibility(result.events)
        return result

    def _record_feasibility(self, events: tuple[FeasibilityEvent, ...]) -> None:
        if self.capture is not None:
            for ev in events:
                self.capture.recorder.event("/feasibility", ev.t_ns, _recorder_payload(ev))

    def _read_camera(self, now: int) -> None:
        camera = self.devices.camera
        if camera is None or (self._next_camera_ns is not None and now < self._next_camera_ns):
            return
        self._next_camera_ns = now + int(self.config.camera_period_s * 1e9)
        self._extra.read()
        try:
            frame = camera.read_latest()
        except DeviceTimeoutError:
            return
        if self._frame is not None and frame.t_ns == self._frame.t_ns:
            return
        self._frame = frame
        self._camera_frames += 1
        self._refresh_environment(frame)

    def _refresh_environment(self, frame: RgbdFrame) -> None:
        T_world_cam, T_world_base = self.T_world_cam, self.T_world_base
        if T_world_cam is None or T_world_base is None or self.environment_off() is not None:
            return
        exclude, held = [], []
        s, r = self._last_sample, self._last_result
        if s is not None and s.hand_tracked and s.T_wrist is not None:
            assert self._T_world_track is not None
            T_track_base = invert(self._T_world_track) @ T_world_base
            caps = operator_capsules(s.T_wrist, s.hand_joints, s.T_head)
            exclude = to_frame(invert(T_track_base), caps)
            if r is not None and r.gripper_closed and r.T_base_tcp is not None:
                held = [held_capsule(r.T_base_tcp)]
        if self.teleop is not None:  # the real arm's gate; the gripper holds, not the hand
            self.teleop.see(frame, T_world_cam, T_world_base, exclude, self.config.voxel_m)
            return
        self.tracker.set_environment(frame, invert(T_world_base) @ T_world_cam, exclude,
                                     self.config.voxel_m, held)  # fmt: skip

    def _on_stale(self, now: int) -> ProcessedSample:
        if not self._stale:
            self._stale = True
            self.events.publish(LinkChanged(now, healthy=False))
            self._record_feasibility(self.tracker.force_stale(now))
        recorded = self._record(now, None, None)
        feedback = Feedback(state=FeedbackState.STALE, reason="stale",
                            recording=self._recording_state())  # fmt: skip
        self._last_feedback = feedback
        with contextlib.suppress(DeviceError):  # the link may still carry feedback one way
            self.devices.headset.send_feedback(feedback)
        return ProcessedSample(now, feedback, recorded, True)

    # ---- recording -------------------------------------------------------------------------
    def start_recording(self, t_ns: int | None = None,
                        operator: str | None = None) -> EpisodeCapture:  # fmt: skip
        """Begin an episode now (Y); a no-op returning the current one when already recording.
        operator: who takes it (None: ``config.operator``). Raises RecordingError (e.g.
        ``DiskFullError``) when the recorder cannot start, RecordingRefusedError when the
        depth collision check would be off (``recording_refusal``)."""
        with self._lock:
            self._follow_world()
            if self.capture is not None:
                return self.capture
            refusal = self.recording_refusal()
            if refusal is not None:
                raise RecordingRefusedError(refusal)
            if self._base_unsaved:
                self._save_base()
            t = int(t_ns if t_ns is not None else self.clock())
            self.capture = EpisodeCapture.open(
                self.store, task=self.config.task, modality=self.config.modality,
                calibration=self.calibration(), t0_ns=t,
                operator=self.config.operator if operator is None else operator,
                collection_set=self.config.collection_set, rate_hz=self.config.rate_hz,
                world={} if self.world is None else self.world.describe(),
                devices=self._device_names(), config=self.config.recorder,
                on_event=self._on_recorder_event, no_environment=self._recorded_without_check(),
                camera_calibration={} if self._anchor is None else self._anchor.to_dict(),
                camera_poses=self._extra.poses(self.root, self._revealed_world() is not None,
                                               self._T_world_track),
            )  # fmt: skip
            self._next_grid_ns = t
            self._missed_steps = 0
            with self._failure_lock:
                self._failures_reported.clear()
            self.events.publish(RecordingStarted(t, self.capture.id))
            return self.capture

    def _on_recorder_event(self, kind: str, data: dict[str, object]) -> None:
        """The recorder's callback (writer thread): ``recorder_error`` or ``drops``."""
        if kind == "drops":
            total = data.get("total")
            self.events.publish(SamplesDropped(self._last_t_ns,
                                               total if isinstance(total, int) else 0))
        else:
            self._recorder_failed(str(data.get("message", data)))

    def stop_recording(self, t_ns: int | None = None, reason: str = "stopped") -> EpisodeRecord | None:  # noqa: E501
        """End the episode in progress (X); returns its index row, None when not recording."""
        with self._lock:
            if self.capture is None:
                return None
            capture, self.capture = self.capture, None
            t = int(t_ns if t_ns is not None else self._last_t_ns)
            if self._missed_steps:
                capture.recorder.count_drops(self._missed_steps)
            try:
                record = capture.stop(t, reason)
            finally:  # a full disk raises after the episode was saved and indexed: list it too
                if capture.record is not None:
                    self._finished(capture.record, t)
            return record

    def _finished(self, record: EpisodeRecord, t_ns: int) -> None:
        self.finished.append(record)
        self.events.publish(RecordingStopped(
            t_ns, record.id, record.status, record.frames, record.duration_s,
            self._missed_steps, record.achieved_rate_hz, record.error))  # fmt: skip

    def _device_names(self) -> dict[str, str]:
        d = self.devices
        return {kind: type(dev).__name__ for kind, dev in
                (("headset", d.headset), ("camera", d.camera), ("robot", d.robot))
                if dev is not None}  # fmt: skip

    def _recording_state(self) -> RecordingState:
        if self.capture is None:
            return RecordingState.IDLE
        return RecordingState.PAUSED if self.capture.recorder.paused else RecordingState.RECORDING

    def _pause_cause(self, result: TrackResult | None, stale: bool) -> str | None:
        if stale:
            return "stale"
        assert result is not None
        if result.recording_allowed:
            return None
        if result.state == "tracking":
            return result.reason or "not_allowed"
        return result.state if result.reason is None else f"{result.state}:{result.reason}"

    def _record(self, t: int, sample: HeadsetSample | None, result: TrackResult | None) -> bool:
        cap = self.capture
        if cap is None:
            return False
        if not cap.recorder.running:
            self.stop_recording(t, reason="recorder stopped")
            return False
        cfg = self.config
        if cfg.max_episode_s is not None and t - cap.recorder.meta.t0_ns >= cfg.max_episode_s * 1e9:
            self.stop_recording(t, reason="max_episode_s reached")
            return False
        cause = self._pause_cause(result, sample is None)
        if cause is not None:
            if not cap.recorder.paused:
                cap.recorder.pause(t, cause)
                self.events.publish(RecordingPaused(t, cap.id, cause))
            return False
        if cap.recorder.paused:
            cap.recorder.resume(t)
            self.events.publish(RecordingResumed(t, cap.id))
            self._next_grid_ns = t
        if t < self._next_grid_ns or sample is None or result is None:
            return False
        # every grid step that passed with no sample is a drop: the grid never re-anchors
        period = int(1e9 / cfg.rate_hz)
        missed = (t - self._next_grid_ns) // period
        self._missed_steps += missed
        self._next_grid_ns += (missed + 1) * period
        return cap.submit(self._sample(t, sample, result))

    def _sample(self, t: int, s: HeadsetSample, r: TrackResult) -> RecordSample:
        assert self._T_world_track is not None
        W = self._T_world_track
        poses = {"head": StampedPose(s.t_ns, W @ s.T_head)}
        if r.T_world_wrist is not None:
            poses["wrist"] = StampedPose(s.t_ns, r.T_world_wrist)
        if self.T_world_base is not None:
            poses["base"] = StampedPose(s.t_ns, self.T_world_base)
        if self.T_world_cam is not None:
            poses["cam_ext"] = StampedPose(s.t_ns, self.T_world_cam)
        if r.T_base_tcp is not None:
            poses["tcp"] = StampedPose(s.t_ns, r.T_base_tcp)
        hand = None if r.hand_world is None else HandJointsSample(s.t_ns, r.hand_world,
                                                                  s.hand_confidence)  # fmt: skip
        joints = None if r.q is None else JointSample(s.t_ns, r.q, r.q_source)
        gripper = None
        if r.gripper_opening is not None:
            gripper = GripperSample(s.t_ns, r.gripper_opening, r.gripper_closed, r.finger_distance)
        robot = self.devices.robot
        real_arm = self.config.modality in ("teleop", "rollout")
        if real_arm and robot is not None and robot.is_connected:
            state = robot.read_state()  # the real arm is what these modalities record
            joints = JointSample(state.t_ns, state.q, "robot")
            # closed = the command (fingers stopped on an object read half open)
            cmd = state.gripper if state.gripper_command is None else state.gripper_command
            gripper = GripperSample(state.t_ns, float(state.gripper), cmd < 0.5)
            poses["tcp"] = StampedPose(state.t_ns, state.T_base_tcp)
        return RecordSample(t, r.state, poses, self._frame, self._ego, None, hand, joints, gripper,
                            cameras=dict(self._extra.frames))

    def _feedback(self, r: TrackResult) -> Feedback:
        robot = self.config.modality == "robot"
        n = r.n_solutions
        held = None
        if robot and r.q is not None and r.state != "tracking" and self._T_track_base is not None:
            held = self._T_track_base @ fk(r.q, self.tracker.tcp())
        return Feedback(
            state=FeedbackState(r.state), q=r.q if robot else None, reason=r.reason,
            solution_index=r.solution_index if n > 0 else None, n_solutions=n,
            recording=self._recording_state(), T_track_base=self._T_track_base,
            held_T_track_tcp=held, gripper=r.gripper_opening,
        )  # fmt: skip
