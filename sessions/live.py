"""The live session engine: headset samples in, a feasible virtual robot and feedback out, episodes
recorded on a 10 Hz grid.

Per headset sample: wrist pose (tracking frame) → ``world`` (fixed from the first head pose) → TCP
target (the hand-to-TCP offset) → robot ``base`` frame → IK on the current branch + feasibility
(``core.feasibility.FeasibilityMonitor``) → feedback to the headset. Each new camera frame refreshes
the collision environment, minus the operator's hand and forearm. Controller: trigger cycles IK
solutions, grip + joystick moves the base (kept per collection set), Y starts and X ends a
recording. Recording pauses while the robot is infeasible, awaiting realignment, the hand is lost
or the link is stale, and resumes when tracking again; pauses are marked in the episode.

Drive it step by step (``tick()`` advances a mock world by ``sim_dt_s`` and processes one sample,
as fast as the CPU allows) or in real time in a thread (``start()`` / ``stop()``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from hal.errors import DeviceError, DeviceTimeoutError
from hal.types import INDEX_TIP, THUMB_TIP, FloatArray, HeadsetSample, RgbdFrame
from sessions.base_calibration import load_base, save_base
from sessions.capture import EpisodeCapture
from sessions.controls import ControllerEdges, Gestures
from sessions.episode import MODALITIES, Calibration, check_choice
from sessions.events import EventBus, SessionEvent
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
from sessions.tracking import Tracker, TrackResult, make_tracker


@dataclass(frozen=True)
class LiveConfig:
    """Settings of a live session.

    modality: robot | hand | teleop | rollout. rate_hz: recording grid [Hz]. T_wrist_tcp: TCP
    target in the wrist frame (None: the default hand-to-gripper offset). T_track_cam: external
    camera (optical frame) in the headset's tracking frame (None: the mock world's, else unknown:
    no environment model). T_track_base: initial robot base (None: the collection set's stored
    calibration, else the mock world's, else 0.5 m ahead of the first head pose on the table).
    sim_dt_s: world step of one ``tick`` [s]; camera_period_s: how often ``tick`` reads the camera
    [s]; stale_s: link stale after this long without a sample [s]; jog_speed [m/s] and
    jog_yaw_rate [rad/s] at full joystick; max_episode_s: stop a recording after this long;
    voxel_m: environment point-cloud voxel [m]; gripper_close_m / gripper_open_m: thumb–index
    distance [m] closing / re-opening the binary gripper command (hysteresis);
    environment_margin_m: clearance to the depth cloud counted as a collision [m]; scene_prior:
    remember the scene behind the operator's hand and arm (``sessions.scene_prior``);
    table_z_m: z of the table top in the robot base frame [m], from calibration: the robot's links
    are kept above it even where objects hide the table from the camera (None: the mock world's
    table when the devices include one, else no table plane).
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
    recorder: RecorderConfig = field(default_factory=RecorderConfig)

    def __post_init__(self) -> None:
        check_choice("modality", self.modality, MODALITIES)
        for name in ("rate_hz", "sim_dt_s", "camera_period_s", "stale_s"):
            if not float(getattr(self, name)) > 0.0:
                raise ValueError(f"LiveConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("T_wrist_tcp", "T_track_cam", "T_track_base"):
            T = getattr(self, name)
            if T is not None and (np.shape(T) != (4, 4) or not np.all(np.isfinite(T))):
                raise ValueError(f"LiveConfig.{name} must be a finite 4x4 pose")


@dataclass(frozen=True)
class TickResult:
    """What one processed sample produced: the feedback sent and the recorder's view of it."""

    t_ns: int
    feedback: dict[str, Any]
    recorded: bool
    stale: bool


def _inv(T: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _offers_read_next(headset: Any) -> bool:
    """Whether the headset's own class has ``read_next``. Looked up on the class: a wrapper that
    forwards unknown attributes to a link (the console merges key presses into ``read_latest``)
    would otherwise hand out the link's samples past its own ``read_latest``."""
    return callable(getattr(type(headset), "read_next", None))


class LiveSession:
    """One live collection session over ``devices`` (``hal.factory.Devices``; camera, robot and
    world may be None). clock: session time [ns] (default: the mock world's clock, else
    ``time.monotonic_ns``). events: the EventBus the UI subscribes to. capture: the episode
    being recorded, or None; finished: index rows of the episodes recorded so far.
    """

    def __init__(self, devices: Any, config: LiveConfig | None = None,
                 store: EpisodeStore | None = None, tracker: Tracker | None = None,
                 clock: Callable[[], int] | None = None) -> None:  # fmt: skip
        self.devices = devices
        self.config = config or LiveConfig()
        self.store = store or EpisodeStore(self.config.data_dir)
        self.root = self.store.root
        self.events = EventBus()
        self.tracker = tracker or make_tracker(self.config.modality, self.config.gripper_close_m,
                                               self.config.gripper_open_m,
                                               self.config.environment_margin_m,
                                               self.config.scene_prior, self._table_z())
        self.capture: EpisodeCapture | None = None
        self.finished: list[EpisodeRecord] = []
        self._edges = ControllerEdges()
        self._T_world_track: FloatArray | None = None
        self._T_track_base = self._initial_base()
        self._T_track_cam = self._initial_camera()
        self._T_wrist_tcp = self._initial_wrist_tcp()
        self._last_sample: HeadsetSample | None = None
        self._last_result: TrackResult | None = None
        self._frame: RgbdFrame | None = None
        self._ego: Any = None
        self._next_camera_ns = 0
        self._next_grid_ns = 0
        self._stale = False
        self._last_t_ns = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self.errors: list[str] = []
        self._clock_fn = clock

    # ---- set-up ----------------------------------------------------------------------------
    def _world_attr(self, name: str) -> Any:
        world = getattr(self.devices, "world", None)
        return None if world is None else getattr(world, name, None)

    def _table_z(self) -> float | None:
        """Table top z in the base frame [m]: configured, else the mock world's (its table top
        is z = 0 of its frame, the base stands level on it), else None."""
        if self.config.table_z_m is not None:
            return float(self.config.table_z_m)
        truth = self._world_attr("T_world_base")
        return None if truth is None else -float(np.asarray(truth)[2, 3])

    def _initial_base(self) -> FloatArray | None:
        if self.config.T_track_base is not None:
            return np.asarray(self.config.T_track_base, dtype=np.float64)
        stored = load_base(self.root, self.config.collection_set)
        if stored is not None:
            return stored
        truth = self._world_attr("T_world_base")
        return None if truth is None else np.asarray(truth, dtype=np.float64)

    def _initial_wrist_tcp(self) -> FloatArray:
        if self.config.T_wrist_tcp is not None:
            return np.asarray(self.config.T_wrist_tcp, dtype=np.float64)
        return self.tracker.default_wrist_tcp()

    def _initial_camera(self) -> FloatArray | None:
        if self.config.T_track_cam is not None:
            return np.asarray(self.config.T_track_cam, dtype=np.float64)
        truth = self._world_attr("T_world_cam")
        return None if truth is None else np.asarray(truth, dtype=np.float64)

    def _publish(self, kind: str, t_ns: int, **data: Any) -> None:
        self.events.publish(SessionEvent(int(t_ns), kind, data))

    @property
    def T_world_base(self) -> FloatArray | None:
        """Robot base in world [m] (None until the world frame is set)."""
        if self._T_world_track is None or self._T_track_base is None:
            return None
        return self._T_world_track @ self._T_track_base

    @property
    def T_world_cam(self) -> FloatArray | None:
        if self._T_world_track is None or self._T_track_cam is None:
            return None
        return self._T_world_track @ self._T_track_cam

    def calibration(self) -> Calibration:
        """The transforms episodes recorded now are stored with."""
        frame = self._frame
        return Calibration(
            T_world_base=self.T_world_base if self.T_world_base is not None else np.eye(4),
            T_world_cam=self.T_world_cam,
            intrinsics=None if frame is None else frame.intrinsics,
            depth_scale=0.001 if frame is None else frame.depth_scale,
            T_tool0_tcp=self.tracker.tcp(),
            T_wrist_tcp=self._T_wrist_tcp,
            T_track_world=None if self._T_world_track is None else _inv(self._T_world_track),
        )

    # ---- driving ---------------------------------------------------------------------------
    def tick(self) -> TickResult | None:
        """Advance a stepped mock world by ``sim_dt_s`` and process the newest headset sample."""
        world = getattr(self.devices, "world", None)
        if world is not None and not getattr(world.config, "realtime", False):
            world.step(self.config.sim_dt_s)
        return self.poll()

    def poll(self, wait_s: float = 0.0) -> TickResult | None:
        """Read the devices once and process what is new (real-time loops call this).

        wait_s: how long to wait for a new headset sample where the link can wait for one
        (``read_next``) [s]; the wait holds no lock, so controls stay responsive meanwhile."""
        sample = self._read_headset(wait_s)
        with self._lock:
            now = self._clock()
            if sample is None:
                self._read_camera(now)
                last = self._last_sample
                if last is None or now - last.t_ns > self.config.stale_s * 1e9:
                    return self._on_stale(now)
                return None
            return self.process(sample)

    def _read_headset(self, wait_s: float) -> HeadsetSample | None:
        """The newest headset sample not processed yet, or None. A link with ``read_next``
        hands out each sample once; ``read_latest`` repeats the newest until another comes, so
        repeats are dropped here. Both by ``t_ns`` (console receipt time, monotonic), not
        ``seq``: the headset restarts seq when its page reloads."""
        headset = self.devices.headset
        try:
            if _offers_read_next(headset):
                sample = headset.read_next(wait_s)
            else:
                sample = headset.read_latest(max_age_s=self.config.stale_s)
        except DeviceTimeoutError:
            return None
        last = self._last_sample
        if sample is None or (last is not None and sample.t_ns <= last.t_ns):
            return None
        return cast(HeadsetSample, sample)

    def start(self, period_s: float = 1.0 / 120.0) -> None:
        """Run ``poll`` in a background thread at up to 1/period_s Hz until ``stop``."""
        if self._thread is not None:
            raise RuntimeError("the live session is already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True,
                                        name="live-session")  # fmt: skip
        self._thread.start()

    def _run(self, period_s: float) -> None:
        # a link that can wait for its next sample paces the loop itself: each sample is then
        # processed as it arrives instead of up to a period late
        paced = _offers_read_next(self.devices.headset)
        while not self._stop.is_set():
            t = time.monotonic()
            failed = False
            try:
                self.poll(wait_s=period_s if paced else 0.0)
            except (DeviceError, ValueError) as exc:
                failed = True
                self.errors.append(str(exc))
                self._publish("error", self._clock(), message=str(exc))
            if failed or not paced:
                self._stop.wait(max(0.0, period_s - (time.monotonic() - t)))

    def stop(self) -> None:
        """Stop the thread (if running) and end a recording in progress."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self.stop_recording(reason="session stopped")

    def _clock(self) -> int:
        if self._clock_fn is not None:
            return int(self._clock_fn())
        world = getattr(self.devices, "world", None)
        t = getattr(world, "t_ns", None) if world is not None else None
        return int(t) if t is not None else time.monotonic_ns()

    # ---- one sample ------------------------------------------------------------------------
    def process(self, sample: HeadsetSample) -> TickResult:
        """Process one headset sample (see the module docstring); returns the feedback sent."""
        with self._lock:
            t = int(sample.t_ns)
            self._last_t_ns = max(self._last_t_ns, t)
            if self._stale:
                self._stale = False
                self._publish("link", t, healthy=True)
            if self._T_world_track is None:
                self._init_world(sample)
            self._last_sample = sample  # the hand the camera frame is masked with
            self._read_camera(self._clock())
            gestures = self._edges.update(sample.controller)
            self._apply_gestures(gestures, sample)
            result = self._track(sample, gestures)
            self._last_result = result
            ego = self.devices.headset.read_image()
            if ego is not None:
                self._ego = ego
            recorded = self._record(t, sample, result)
            feedback = self._feedback(result)
            self.devices.headset.send_feedback(feedback)
            return TickResult(t, feedback, recorded, False)

    def _init_world(self, sample: HeadsetSample) -> None:
        T_track_world = self.tracker.world_from_head(sample.T_head)
        self._T_world_track = _inv(T_track_world)
        if self._T_track_base is None:
            ahead = T_track_world.copy()
            ahead[:3, 3] += T_track_world[:3, 0] * 0.5 - np.array([0.0, 0.0, 0.4])
            self._T_track_base = ahead
        self._publish("calibration", sample.t_ns, what="world", T_track_world=T_track_world)

    def _apply_gestures(self, g: Gestures, sample: HeadsetSample) -> None:
        t = sample.t_ns
        if g.next_solution and self.config.modality == "robot":
            result = self.tracker.next_solution(t)
            if result is not None:
                self._publish("solution", t, index=result.solution_index, n=result.n_solutions)
                if self.capture is not None:
                    self.capture.recorder.event("/feasibility", t, {
                        "kind": "solution", "solution_index": result.solution_index,
                        "n_solutions": result.n_solutions})  # fmt: skip
        if g.jog is not None and self.capture is None and self._T_world_track is not None:
            self._jog(g, t)
        if g.start_recording:
            self.start_recording(t)
        if g.stop_recording:
            self.stop_recording(t, reason="operator pressed X")
        if self.capture is not None:
            c = sample.controller
            if g.start_recording or g.stop_recording or g.next_solution:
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
        self._T_track_base = _inv(self._T_world_track) @ T_wb
        save_base(self.root, self.config.collection_set, self._T_track_base)
        self.tracker.base_moved()
        self._publish("calibration", t_ns, what="base", T_world_base=T_wb)

    def _track(self, sample: HeadsetSample, g: Gestures) -> TrackResult:
        assert self._T_world_track is not None
        T_world_wrist = None
        if sample.hand_tracked and sample.T_wrist is not None:
            T_world_wrist = self._T_world_track @ sample.T_wrist
        hand = None
        if sample.hand_joints is not None:
            hand = sample.hand_joints @ self._T_world_track[:3, :3].T + self._T_world_track[:3, 3]
        T_world_base = self.T_world_base
        assert T_world_base is not None
        T_base_tcp = None
        if T_world_wrist is not None:
            T_base_tcp = _inv(T_world_base) @ T_world_wrist @ self._T_wrist_tcp
        finger = float("nan")
        if hand is not None and np.all(np.isfinite(hand[[THUMB_TIP, INDEX_TIP]])):
            finger = float(np.linalg.norm(hand[THUMB_TIP] - hand[INDEX_TIP]))
        before = self._last_result.state if self._last_result is not None else "tracking"
        result = self.tracker.step(T_base_tcp, sample.t_ns, finger, T_world_wrist, hand)
        if result.state != before:
            self._publish("state", sample.t_ns, from_state=before, to_state=result.state,
                          reason=result.reason)  # fmt: skip
        if self.capture is not None:
            for ev in result.events:
                self.capture.recorder.event("/feasibility", ev["t_ns"], {
                    k: v for k, v in ev.items() if k != "t_ns"})  # fmt: skip
        return result

    def _read_camera(self, now: int) -> None:
        camera = getattr(self.devices, "camera", None)
        if camera is None or now < self._next_camera_ns:
            return
        self._next_camera_ns = now + int(self.config.camera_period_s * 1e9)
        try:
            frame = camera.read_latest()
        except DeviceTimeoutError:
            return
        if self._frame is not None and frame.t_ns == self._frame.t_ns:
            return
        self._frame = frame
        self._refresh_environment(frame)

    def _refresh_environment(self, frame: RgbdFrame) -> None:
        T_world_cam, T_world_base = self.T_world_cam, self.T_world_base
        if T_world_cam is None or T_world_base is None or self.config.modality != "robot":
            return
        exclude, held = [], []
        s, r = self._last_sample, self._last_result
        if s is not None and s.hand_tracked and s.T_wrist is not None:
            assert self._T_world_track is not None
            T_track_base = _inv(self._T_world_track) @ T_world_base
            caps = operator_capsules(s.T_wrist, s.hand_joints, s.T_head)
            exclude = to_frame(_inv(T_track_base), caps)
            if r is not None and r.gripper_closed and r.T_base_tcp is not None:
                held = [held_capsule(r.T_base_tcp)]
        self.tracker.set_environment(frame, _inv(T_world_base) @ T_world_cam, exclude,
                                     self.config.voxel_m, held)  # fmt: skip

    def _on_stale(self, now: int) -> TickResult | None:
        if not self._stale:
            self._stale = True
            self._publish("link", now, healthy=False, reason="stale")
            events = self.tracker.force_stale(now)
            if self.capture is not None:
                for ev in events:
                    self.capture.recorder.event("/feasibility", ev["t_ns"], {
                        k: v for k, v in ev.items() if k != "t_ns"})  # fmt: skip
        recorded = self._record(now, None, None)
        feedback = {"state": "stale", "reason": "stale", "recording": self._recording_state()}
        with contextlib.suppress(DeviceError):  # the link may still carry feedback one way
            self.devices.headset.send_feedback(feedback)
        return TickResult(now, feedback, recorded, True)

    # ---- recording -------------------------------------------------------------------------
    def start_recording(self, t_ns: int | None = None) -> EpisodeCapture:
        """Begin an episode now (Y); a no-op returning the current one when already recording."""
        with self._lock:
            if self.capture is not None:
                return self.capture
            t = int(t_ns if t_ns is not None else self._clock())
            world = getattr(self.devices, "world", None)
            world_cfg = ({**dataclasses.asdict(world.config), "seed": int(world.seed)}
                         if world is not None else {})  # fmt: skip
            self.capture = EpisodeCapture.open(
                self.store, task=self.config.task, modality=self.config.modality,
                calibration=self.calibration(), t0_ns=t, operator=self.config.operator,
                collection_set=self.config.collection_set, rate_hz=self.config.rate_hz,
                world=world_cfg, devices=self._device_names(), config=self.config.recorder,
                on_event=lambda kind, data: self._publish(kind, self._last_t_ns, **data),
            )  # fmt: skip
            self._next_grid_ns = t
            self._publish("recording", t, action="started", id=self.capture.id)
            return self.capture

    def stop_recording(self, t_ns: int | None = None, reason: str = "stopped") -> EpisodeRecord | None:  # noqa: E501
        """End the episode in progress (X); returns its index row, None when not recording."""
        with self._lock:
            if self.capture is None:
                return None
            capture, self.capture = self.capture, None
            t = int(t_ns if t_ns is not None else self._last_t_ns)
            record = capture.stop(t, reason)
            self.finished.append(record)
            self._publish("recording", t, action="stopped", id=record.id, status=record.status,
                          frames=record.frames, error=record.error)  # fmt: skip
            return record

    def _device_names(self) -> dict[str, str]:
        out = {}
        for kind in ("headset", "camera", "robot"):
            dev = getattr(self.devices, kind, None)
            if dev is not None:
                out[kind] = type(dev).__name__
        return out

    def _recording_state(self) -> str:
        if self.capture is None:
            return "idle"
        return "paused" if self.capture.recorder.paused else "recording"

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
                self._publish("recording", t, action="paused", reason=cause)
            return False
        if cap.recorder.paused:
            cap.recorder.resume(t)
            self._publish("recording", t, action="resumed")
            self._next_grid_ns = t
        if t < self._next_grid_ns or sample is None or result is None:
            return False
        period = int(1e9 / cfg.rate_hz)
        self._next_grid_ns = max(self._next_grid_ns + period, t + period // 2)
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
        robot = getattr(self.devices, "robot", None)
        real_arm = self.config.modality in ("teleop", "rollout")
        if real_arm and robot is not None and robot.is_connected:
            state = robot.read_state()  # the real arm is what these modalities record
            joints = JointSample(state.t_ns, state.q, "robot")
            # closed = the command (fingers stopped on an object read half open)
            cmd = state.gripper if state.gripper_command is None else state.gripper_command
            gripper = GripperSample(state.t_ns, float(state.gripper), cmd < 0.5)
            poses["tcp"] = StampedPose(state.t_ns, state.T_base_tcp)
        # a headset link that renders the robot overlay offers read_overlay() -> image | None
        overlay = getattr(self.devices.headset, "read_overlay", None)
        return RecordSample(t, r.state, poses, self._frame, self._ego,
                            overlay() if callable(overlay) else None, hand, joints, gripper)

    def _feedback(self, r: TrackResult) -> dict[str, Any]:
        fb: dict[str, Any] = {
            "q": r.q if self.config.modality == "robot" else None,
            "state": r.state,
            "reason": r.reason,
            "solution_index": r.solution_index,
            "n_solutions": r.n_solutions,
            "recording": self._recording_state(),
            "gripper": r.gripper_opening,
        }
        if self._T_track_base is not None:
            fb["T_track_base"] = self._T_track_base
        return fb
