"""The console's live backend: a ``sessions.live.LiveSession`` built by ``sessions.builder``, the
same way ``armimic record`` builds it (no textual here).

The console's keys act as a second left controller (``LiveSession.inject_controller``), so "next
IK solution" and "jog the base" take exactly the path the headset controller's trigger and
grip+joystick take (recorded, published, saved). Recording start/stop call the session directly.
A status thread turns ``LiveSession.status()`` snapshots into :class:`LiveStatus` frames at
``status_hz``; session events become :class:`LiveEvent` lines.

With the mock headset selected, the mock operator drives the real headset link
(``sessions.builder.SimulatedLink``): the world restarts with the next seed when the operator's
take ends, and the session takes the new world's calibration for the next episodes.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from console.models import (
    LIVE_MODALITIES,
    MOCK_OPERATOR,
    LinkHealth,
    LiveEvent,
    LiveStatus,
    Severity,
)
from console.preview import PreviewScene
from console.services import EventSink, StatusSink
from hal.base import Device
from hal.config import HalConfig
from hal.factory import Devices
from hal.mock.config import MockHeadsetConfig
from hal.types import ControllerState, FloatArray, RgbdFrame
from sessions.builder import SimulatedLink, live_config, session_devices
from sessions.episode import check_choice
from sessions.events import (
    BaseMoved,
    CalibrationDrift,
    CameraAnchored,
    LinkChanged,
    RecorderFailed,
    RecordingPaused,
    RecordingRefused,
    RecordingResumed,
    RecordingStarted,
    RecordingStopped,
    SamplesDropped,
    SessionEvent,
    SessionFailed,
    SolutionChanged,
    StateChanged,
    WorldFrameSet,
    WorldRestarted,
)
from sessions.live import LiveSession, SessionStatus
from sessions.store import EpisodeStore


def describe_event(ev: SessionEvent) -> tuple[str, Severity]:
    """Text and severity of a session event for the event log."""
    match ev:
        case StateChanged():
            reason = f" ({ev.reason})" if ev.reason else ""
            return f"{ev.from_state} → {ev.to_state}{reason}", "information"
        case SolutionChanged():
            return f"IK solution {ev.index + 1}/{ev.n}", "information"
        case BaseMoved():
            return "calibration: base updated", "information"
        case WorldFrameSet():
            return "calibration: world updated", "information"
        case WorldRestarted():
            return f"world restarted (seed {ev.seed}): its calibration is in use", "information"
        case LinkChanged():
            return ("headset link ok", "information") if ev.healthy else ("headset link stale",
                                                                         "warning")  # fmt: skip
        case RecordingStarted():
            return f"recording started {ev.episode_id}", "information"
        case RecordingPaused():
            return f"recording paused {ev.reason}", "information"
        case RecordingResumed():
            return "recording resumed", "information"
        case RecordingStopped():
            err = f": {ev.error}" if ev.error else ""
            severity: Severity = "error" if ev.status == "error" else "information"
            return f"episode {ev.episode_id} {ev.status} ({ev.frames} frames){err}", severity
        case RecorderFailed():
            return f"recorder error: {ev.message}", "error"
        case SessionFailed():
            return f"error: {ev.message}", "error"
        case SamplesDropped():
            return f"recorder dropped {ev.total} samples", "warning"
        case RecordingRefused():
            return ev.message, "error"
        case CameraAnchored():
            res = "" if ev.residual_mm is None else f" ({ev.residual_mm:.1f} mm)"
            return f"calibration: camera re-anchored from the {ev.source}{res}", "information"
        case CalibrationDrift():
            return (f"calibration drift: the board puts the camera {ev.distance_mm:.0f} mm / "
                    f"{ev.angle_deg:.1f} deg away; recalibrate", "warning")  # fmt: skip
    return type(ev).__name__, "information"


def cloud_in_world(frame: RgbdFrame, T_world_cam: FloatArray,
                   stride: int = 8) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Every ``stride``-th depth pixel as a world point [m] with its colour in [0, 1]."""
    depth = frame.depth[::stride, ::stride].astype(np.float64) * frame.depth_scale
    K = frame.intrinsics
    v, u = np.mgrid[0:frame.depth.shape[0]:stride, 0:frame.depth.shape[1]:stride]
    ok = depth > 0
    z = depth[ok]
    cam = np.stack([(u[ok] - K.cx) * z / K.fx, (v[ok] - K.cy) * z / K.fy, z], axis=1)
    colors = frame.color[::stride, ::stride][ok].astype(np.float64) / 255.0
    return cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3], colors


def yaw_of(T: FloatArray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


class CameraRate:
    """Camera frames per second from the session's distinct-frame counter (status thread)."""

    def __init__(self, window: int = 30) -> None:
        self._marks: list[tuple[float, int]] = []
        self.window = window

    def update(self, frames: int, now_s: float) -> float:
        marks = self._marks
        if not marks or frames != marks[-1][1]:
            marks.append((now_s, frames))
            del marks[:-self.window]
        (t0, n0), (t1, n1) = marks[0], marks[-1]
        if len(marks) < 2 or now_s - t1 > 2.0 or t1 <= t0:
            return 0.0
        return (n1 - n0) / (t1 - t0)


def live_status(st: SessionStatus, *, camera_fps: float, robot_status: str,
                episodes_in_set: int, task: str) -> LiveStatus:  # fmt: skip
    """The console's frame of a session snapshot."""
    T_wb, r, fb, rec = st.T_world_base, st.track, st.feedback, st.recording
    rtt = st.link.rtt_s
    gripper = fb.gripper if fb is not None else None
    common: dict[str, Any] = dict(
        gripper=gripper, camera_fps=camera_fps, robot_status=robot_status,
        link=LinkHealth(st.link.rate_hz or 0.0, rtt, st.link.stale, st.link.connected),
        recording=rec is not None, recording_paused=rec is not None and rec.paused,
        elapsed_s=0.0 if rec is None else rec.elapsed_s, episodes_in_set=episodes_in_set,
        achieved_rate_hz=None if rec is None else rec.achieved_rate_hz,
        missed_steps=0 if rec is None else rec.missed_steps,
        task=task, base_yaw=0.0 if T_wb is None else yaw_of(T_wb),
        calibration=("NONE: press 5 to calibrate" if st.calibration is None
                     else st.calibration_text),
        environment_off=st.environment_off,
        calibration_alert=st.calibration is None or st.drift is not None,
        base_xyz=(0.0, 0.0, 0.0) if T_wb is None else (float(T_wb[0, 3]), float(T_wb[1, 3]),
                                                       float(T_wb[2, 3])),
    )  # fmt: skip
    if r is None or r.q is None or st.state == "stale":
        return LiveStatus(state=st.state, reason=st.reason, **common)
    return LiveStatus(
        state=r.state, reason=r.reason, realign_distance=r.realign_distance,
        solution_index=r.solution_index or 0, n_solutions=r.n_solutions,
        q=tuple(float(v) for v in r.q), clearance=dict(r.clearance),
        **common,
    )  # fmt: skip


class SessionLive:
    """LiveBackend over a LiveSession built from a HAL config (see the module docstring).

    stepped: build the mock world stepped and read the MockHeadset directly (as ``armimic
    record`` does) instead of real-time threads over the simulated link: ``start`` then starts
    no thread and each ``tick`` advances the world one session step and reports its frame.
    modality: what the session collects (``LIVE_MODALITIES``); ``set_modality`` restarts it in
    another.
    """

    #: Samples a jog key holds the grip: one press moves ~1 cm / ~1 degree at full stick.
    JOG_SAMPLES = 7

    def __init__(self, hal_config: HalConfig, data_dir: Path, status_hz: float = 15.0,
                 clock: Callable[[], float] = time.time, *,
                 stepped: bool = False, modality: str = "robot") -> None:  # fmt: skip
        check_choice("modality", modality, LIVE_MODALITIES)
        self.modality = modality
        self.hal_config = hal_config
        self.data_dir = data_dir
        self.status_hz = status_hz
        self.clock = clock
        self.stepped = stepped
        self.session: LiveSession | None = None
        self.simulated: SimulatedLink | None = None
        self.devices: Devices | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._on_status: StatusSink | None = None
        self._on_event: EventSink | None = None
        self._paused = False
        self._set_count = 0
        self._last_event_text = ""
        self._camera_rate = CameraRate()

    # ---- lifecycle -------------------------------------------------------------------------
    def start(self, on_status: StatusSink, on_event: EventSink) -> None:
        """Build and connect the devices and the session, then (unless stepped) run the
        session, the simulated operator and the status thread."""
        devices = session_devices(self.hal_config, modality=self.modality)
        world = devices.world
        mock_operator = world is not None and isinstance(self.hal_config.headset,
                                                         MockHeadsetConfig)  # fmt: skip
        if self.stepped and world is None:
            raise ValueError("SessionLive(stepped=True) needs the mock world (no HAL config)")
        if mock_operator and not self.stepped:
            self.simulated = SimulatedLink(devices)
            devices = self.simulated.devices
        self.devices = devices
        for dev in devices.present():
            if not dev.is_connected:
                self._connect(dev, dev is devices.robot, on_event)
        task = world.task if world is not None else "pickplace"
        operator = MOCK_OPERATOR if mock_operator else ""  # its own takes (Y)
        config = live_config(task=task, modality=self.modality, operator=operator,
                             data_dir=str(self.data_dir), realtime=not self.stepped)  # fmt: skip
        self.session = LiveSession(devices, config, store=EpisodeStore(self.data_dir))
        self._set_count = sum(r.collection_set == config.collection_set
                              for r in self.session.store.episodes(task=task))  # fmt: skip
        self.session.events.add_callback(lambda ev: self._on_session_event(ev, on_event))
        self._on_status, self._on_event = on_status, on_event
        if self.stepped:
            return
        self.session.start()
        if self.simulated is not None:
            self.simulated.start()
        self._thread = threading.Thread(target=self._status_loop, args=(on_status, on_event),
                                        name="console-status", daemon=True)  # fmt: skip
        self._thread.start()

    def tick(self) -> LiveStatus:
        """Stepped mode: advance the world by one session step (``LiveSession.tick``), send the
        frame to ``on_status`` and return it."""
        if not self.stepped:
            raise RuntimeError("SessionLive.tick drives a stepped session; this one runs itself")
        self._session().tick()
        frame = self.status()
        assert self._on_status is not None  # set by start, before any session exists
        self._on_status(frame)
        return frame

    def _connect(self, dev: Device, optional: bool, on_event: EventSink) -> None:
        try:
            dev.connect()
        except Exception as exc:
            if not optional:  # collection needs no robot; show its status instead
                raise
            on_event(LiveEvent(self.clock(), f"robot not connected: {exc}", "warning"))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.simulated is not None:
            self.simulated.stop()
        if self.session is not None:
            self.session.stop()
            self.session.store.close()
        for dev in self.devices.present() if self.devices is not None else []:
            if dev.is_connected:
                dev.disconnect()

    # ---- commands --------------------------------------------------------------------------
    @property
    def recording(self) -> bool:
        return self.session is not None and self.session.capture is not None

    def start_recording(self) -> str:
        capture = self._session().start_recording(operator="")  # the user's, not the mock's
        return f"recording {capture.id}"

    def stop_recording(self) -> str:
        record = self._session().stop_recording(reason="stopped from the console")
        if record is None:
            return "not recording"
        if record.status == "error":
            raise RuntimeError(f"episode {record.id} failed: {record.error}")
        return f"saved {record.id}: {record.frames} frames, {record.duration_s:.1f} s"

    def next_solution(self) -> None:
        self._session().inject_controller(ControllerState(trigger=1.0))

    def set_modality(self, modality: str) -> str:
        """Restart the session in ``modality`` on freshly built devices (the mock world takes
        that modality's mode: in ``teleop`` the hand drives the mock robot); refused while
        recording."""
        check_choice("modality", modality, LIVE_MODALITIES)
        if self.recording:
            raise RuntimeError("stop recording before switching modality (r)")
        on_status, on_event = self._on_status, self._on_event
        if on_status is None or on_event is None:
            raise RuntimeError("the live session has not started")
        self.close()
        self._stop.clear()
        self._thread = self.simulated = None
        self.modality = modality
        self.start(on_status, on_event)
        return f"{modality} modality: session restarted"

    def jog_base(self, dx: float, dy: float, dyaw: float) -> None:
        """dx forward / dy left [m], dyaw [rad]: the controller's grip + joystick gesture."""
        if self.recording:
            raise RuntimeError("the base moves only between recordings (stop recording first)")
        # session: base += (joy_y, -joy_x) forward/left; yaw = -joy_x while trigger is held too
        if dyaw:
            state = ControllerState(grip=1.0, trigger=1.0, joystick=(-float(np.sign(dyaw)), 0.0))
        else:
            state = ControllerState(grip=1.0, joystick=(-float(np.sign(dy)), float(np.sign(dx))))
        self._session().inject_controller(state, self.JOG_SAMPLES)

    # ---- calibration (the console's Calibration screen) -----------------------------------
    def pause(self) -> Devices:
        """Stop the session's loop so that a calibration routine reads the headset alone
        (refused while recording); returns the connected devices. ``resume`` goes on."""
        session = self._session()
        if self.recording:
            raise RuntimeError("stop recording before calibrating (r)")
        self._paused = True
        session.stop()
        assert self.devices is not None  # set by start, before the session
        return self.devices

    def resume(self) -> None:
        """A fresh LiveSession on the same devices and settings, started (unless stepped): it
        takes the newest stored calibration, as a new session would."""
        old, on_event = self._session(), self._on_event
        assert on_event is not None  # set by start, before the session
        session = LiveSession(old.devices, old.config, store=old.store)
        session.events.add_callback(lambda ev: self._on_session_event(ev, on_event))
        self.session = session
        if not self.stepped:
            session.start()
        self._paused = False

    def _session(self) -> LiveSession:
        if self.session is None:
            raise RuntimeError("the live session has not started")
        return self.session

    # ---- status ----------------------------------------------------------------------------
    def _on_session_event(self, ev: SessionEvent, on_event: EventSink) -> None:
        if isinstance(ev, RecordingStopped):
            self._set_count += 1
        text, severity = describe_event(ev)
        if text == self._last_event_text and isinstance(ev, BaseMoved):
            return  # a jog publishes once per sample; one line per gesture is enough
        self._last_event_text = text
        on_event(LiveEvent(self.clock(), text, severity))

    def _status_loop(self, on_status: StatusSink, on_event: EventSink) -> None:
        reported: set[str] = set()
        while not self._stop.wait(1.0 / self.status_hz):
            try:
                on_status(self.status())
            except Exception as exc:  # a device gone mid-read: say so in the next frame
                on_status(LiveStatus(state="stale", reason=str(exc)))
            for problem in self._dead_threads():
                if problem not in reported:
                    reported.add(problem)
                    on_event(LiveEvent(self.clock(), problem, "error"))

    def _dead_threads(self) -> list[str]:
        """The session's thread or the headset simulator ended, and why."""
        out = []
        s = self._session()
        if not s.status().running and not self._stop.is_set() and not self._paused:
            cause = s.errors[-1] if s.errors else "its thread ended"
            out.append(f"live session stopped polling the devices: {cause}")
        sim = self.simulated.simulator if self.simulated is not None else None
        if sim is not None and sim.error is not None:
            out.append(f"headset simulator stopped: {sim.error}")
        return out

    def status(self) -> LiveStatus:
        s = self._session()
        st = s.status()
        fps = self._camera_rate.update(st.camera_frames, time.monotonic())
        return live_status(st, camera_fps=fps, robot_status=self._robot_status(),
                           episodes_in_set=self._set_count, task=s.config.task)  # fmt: skip

    def preview_scene(self) -> PreviewScene | None:
        """The robot, the point cloud and the hand in the session's world (for the 3D preview)."""
        if self.session is None:
            return None
        st = self.session.status()
        r, T_wb = st.track, st.T_world_base
        if r is None or r.q is None or T_wb is None:
            return None
        points = colors = None
        if st.frame is not None and st.T_world_cam is not None:
            points, colors = cloud_in_world(st.frame, st.T_world_cam)
        return PreviewScene(np.asarray(r.q), r.state == "tracking", T_wb, points, colors,
                            r.hand_world)  # fmt: skip

    def _robot_status(self) -> str:
        robot = self.devices.robot if self.devices is not None else None
        if robot is None:
            return "no robot"
        if not robot.is_connected:
            return f"{type(robot).__name__}: not connected"
        st = robot.read_state()
        return f"{type(robot).__name__}: {st.robot_mode.value}, {st.safety_mode.value}"
