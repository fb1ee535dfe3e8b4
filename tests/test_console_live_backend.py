"""The console's live backend without a UI: its plain functions on hand-made snapshots and events,
and ``SessionLive`` over a stepped mock world, built by ``sessions.builder`` as ``armimic record``
builds its session."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from console.live_backend import SessionLive, describe_event, live_status
from console.models import MOCK_OPERATOR, LiveEvent, LiveStatus
from hal.config import HalConfig, MockHeadsetConfig
from hal.types import Feedback, FeedbackState, LinkStatus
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
from sessions.live import RecordingStatus, SessionStatus
from sessions.store import EpisodeStore
from sessions.tracking import TrackResult

T_WB = np.eye(4)
T_WB[:3, 3] = (0.5, -0.1, -0.8)

#: One event of every kind, with what the event log must say about it.
EVENTS: list[tuple[SessionEvent, str, str]] = [
    (StateChanged(1, "tracking", "infeasible", "self_collision"),
     "tracking → infeasible (self_collision)", "information"),
    (SolutionChanged(1, 2, 8), "IK solution 3/8", "information"),
    (WorldFrameSet(1, np.eye(4)), "calibration: world updated", "information"),
    (BaseMoved(1, T_WB), "calibration: base updated", "information"),
    (WorldRestarted(1, 7), "world restarted (seed 7): its calibration is in use", "information"),
    (LinkChanged(1, healthy=False), "headset link stale", "warning"),
    (LinkChanged(1, healthy=True), "headset link ok", "information"),
    (RecordingStarted(1, "ep-1"), "recording started ep-1", "information"),
    (RecordingPaused(1, "ep-1", "stale"), "recording paused stale", "information"),
    (RecordingResumed(1, "ep-1"), "recording resumed", "information"),
    (RecordingStopped(1, "ep-1", "ok", 40, 4.0, 0, 10.0, None), "episode ep-1 ok (40 frames)",
     "information"),
    (RecordingStopped(1, "ep-2", "error", 3, 0.3, 1, None, "disk full: kept 3"),
     "episode ep-2 error (3 frames): disk full: kept 3", "error"),
    (RecorderFailed(1, "disk full: kept 3"), "recorder error: disk full: kept 3", "error"),
    (SessionFailed(1, "camera timed out"), "error: camera timed out", "error"),
    (SamplesDropped(1, 12), "recorder dropped 12 samples", "warning"),
    (RecordingRefused(1, "cannot record: run `armimic calibrate camera`"),
     "cannot record: run `armimic calibrate camera`", "error"),
    (CameraAnchored(1, "board", 3.04), "calibration: camera re-anchored from the board (3.0 mm)",
     "information"),
    (CalibrationDrift(1, 14.2, 0.8),
     "calibration drift: the board puts the camera 14 mm / 0.8 deg away; recalibrate", "warning"),
]  # fmt: skip


@pytest.mark.parametrize(("event", "text", "severity"), EVENTS,
                         ids=[f"{type(e).__name__}{i}" for i, (e, _, _) in enumerate(EVENTS)])
def test_describe_event(event: SessionEvent, text: str, severity: str) -> None:
    assert describe_event(event) == (text, severity)


def test_every_event_class_is_described() -> None:
    """A new event class without a line of its own would show as its class name."""
    # by name: a slots dataclass leaves its pre-slots twin among the subclasses
    kinds = {c.__name__ for c in SessionEvent.__subclasses__()}
    assert kinds == {type(e).__name__ for e, _, _ in EVENTS}
    for event, _, _ in EVENTS:
        assert describe_event(event)[0] != type(event).__name__


def snapshot(**changes: object) -> SessionStatus:
    fields: dict[str, object] = dict(
        t_ns=5, state="tracking", reason=None, track=None, feedback=None,
        link=LinkStatus(connected=True, stale=False, rate_hz=72.0, rtt_s=0.003), recording=None,
        T_world_base=T_WB, T_world_cam=None, episodes=0, error=None, frame=None,
        camera_frames=0, running=True,
    )  # fmt: skip
    fields.update(changes)
    return SessionStatus(**fields)  # type: ignore[arg-type]


def frame_of(st: SessionStatus) -> LiveStatus:
    return live_status(st, camera_fps=29.5, robot_status="MockRobot: idle", episodes_in_set=3,
                       task="stack")  # fmt: skip


def test_live_status_of_a_tracking_snapshot() -> None:
    q = np.array([0.1, -1.2, 1.3, -1.6, -1.5, 0.2])
    track = TrackResult("infeasible", "environment_collision", False, q=q, solution_index=1,
                        n_solutions=4, clearance={"forearm": 0.004},
                        realign_distance=0.03)  # fmt: skip
    fb = Feedback(state=FeedbackState.INFEASIBLE, gripper=0.4)
    frame = frame_of(snapshot(state="infeasible", track=track, feedback=fb))
    assert (frame.state, frame.reason) == ("infeasible", "environment_collision")
    assert frame.q == pytest.approx(tuple(q)) and frame.clearance == {"forearm": 0.004}
    assert (frame.solution_index, frame.n_solutions, frame.realign_distance) == (1, 4, 0.03)
    assert frame.gripper == 0.4 and frame.camera_fps == 29.5 and frame.task == "stack"
    assert frame.base_xyz == pytest.approx((0.5, -0.1, -0.8)) and frame.base_yaw == 0.0
    assert (frame.link.rate_hz, frame.link.rtt_s, frame.link.connected) == (72.0, 0.003, True)
    assert not frame.recording and frame.achieved_rate_hz is None and frame.missed_steps == 0


def test_live_status_while_stale_and_recording() -> None:
    """Stale: the state is the link's, no joint angles are shown as if live; a recording in
    progress carries its elapsed time, achieved rate and missed grid steps."""
    track = TrackResult("tracking", None, True, q=np.zeros(6), n_solutions=8)
    rec = RecordingStatus("ep-1", paused=True, elapsed_s=12.5, frames=118, missed_steps=7,
                          achieved_rate_hz=9.44)  # fmt: skip
    link = LinkStatus(connected=True, stale=True)
    frame = frame_of(snapshot(state="stale", reason="stale", track=track, recording=rec,
                              link=link, T_world_base=None))  # fmt: skip
    assert (frame.state, frame.reason, frame.q, frame.n_solutions) == ("stale", "stale", (), 0)
    assert frame.recording and frame.recording_paused and frame.elapsed_s == 12.5
    assert frame.achieved_rate_hz == 9.44 and frame.missed_steps == 7
    assert frame.link.stale and frame.link.rate_hz == 0.0 and frame.base_xyz == (0, 0, 0)


# ---- SessionLive over a stepped mock world ---------------------------------------------------


class Sinks:
    def __init__(self) -> None:
        self.frames: list[LiveStatus] = []
        self.events: list[LiveEvent] = []

    def texts(self) -> list[str]:
        return [e.text for e in self.events]


Stepped = tuple[SessionLive, Sinks]


@pytest.fixture
def stepped(tmp_path: Path) -> Iterator[Stepped]:
    """A started SessionLive on a small, image-free stepped mock world, its world frame set."""
    hal = HalConfig(headset=MockHeadsetConfig(image_period_s=0),
                    world={"seed": 0, "width": 160, "height": 120})  # fmt: skip
    live = SessionLive(hal, tmp_path, clock=lambda: 1.0, stepped=True)
    sinks = Sinks()
    live.start(sinks.frames.append, sinks.events.append)
    try:
        tick_until(live, lambda f: f.state == "tracking" and f.n_solutions > 1, "tracking")
        yield live, sinks
    finally:
        live.close()


def tick_until(live: SessionLive, done: Callable[[LiveStatus], bool], what: str,
               ticks: int = 400) -> LiveStatus:  # fmt: skip
    """Step the session until a frame satisfies ``done`` (at most ``ticks`` steps)."""
    for _ in range(ticks):
        frame = live.tick()
        if done(frame):
            return frame
    raise AssertionError(f"no {what} within {ticks} session steps (last frame: {frame})")


def test_stepped_session_reports_frames_and_the_world_frame(stepped: Stepped) -> None:
    live, sinks = stepped
    frame = sinks.frames[-1]
    assert frame == live.status()
    assert frame.link.connected and not frame.link.stale and len(frame.q) == 6
    assert frame.robot_status.startswith("MockRobot: ") and frame.task == "pickplace"
    assert sinks.texts()[0] == "calibration: world updated"
    assert live.session is not None and live.session.config.operator == MOCK_OPERATOR
    with pytest.raises(RuntimeError, match="stepped"):
        SessionLive(HalConfig(), Path("."), stepped=False).tick()


def test_next_solution_cycles_the_ik_branch(stepped: Stepped) -> None:
    live, sinks = stepped
    before = live.status()
    live.next_solution()
    after = live.tick()
    assert after.solution_index == (before.solution_index + 1) % before.n_solutions
    assert sinks.texts()[-1].startswith(f"IK solution {after.solution_index + 1}/")


def test_jog_moves_the_base_by_the_gesture_and_logs_once(stepped: Stepped) -> None:
    live, sinks = stepped
    assert live.session is not None
    x0, y0, z0 = live.status().base_xyz
    live.jog_base(0.01, 0.0, 0.0)  # forward: JOG_SAMPLES samples at full stick
    for _ in range(SessionLive.JOG_SAMPLES + 2):
        live.tick()
    x1, y1, z1 = live.status().base_xyz
    cfg = live.session.config
    assert x1 - x0 == pytest.approx(SessionLive.JOG_SAMPLES * cfg.jog_speed * cfg.sim_dt_s)
    assert (y1, z1) == pytest.approx((y0, z0))
    assert sinks.texts().count("calibration: base updated") == 1
    live.jog_base(0.0, 0.0, 0.0175)  # yaw left
    for _ in range(SessionLive.JOG_SAMPLES + 2):
        live.tick()
    assert live.status().base_yaw > 0.0


def test_record_and_stop_through_the_session(stepped: Stepped, tmp_path: Path) -> None:
    live, sinks = stepped
    set_before = live.status().episodes_in_set
    said = live.start_recording()
    assert live.recording and said.startswith("recording ")
    episode = said.removeprefix("recording ")
    with pytest.raises(RuntimeError, match="only between recordings"):
        live.jog_base(0.01, 0.0, 0.0)
    frame = tick_until(live, lambda f: f.achieved_rate_hz is not None, "an achieved rate")
    assert frame.recording and frame.elapsed_s >= 0.9  # ten grid steps of 0.1 s, the first at 0
    assert frame.achieved_rate_hz == pytest.approx(10.0) and frame.missed_steps == 0
    saved = live.stop_recording()
    assert saved.startswith(f"saved {episode}: ") and not live.recording
    assert live.stop_recording() == "not recording"
    texts = sinks.texts()
    assert f"recording started {episode}" in texts
    assert any(t.startswith(f"episode {episode} ok (") for t in texts)
    after = live.tick()
    assert not after.recording and after.episodes_in_set == set_before + 1
    with EpisodeStore(tmp_path) as store:
        row = store.get(episode)
    assert row.status == "ok" and row.frames > 0 and row.operator == ""  # the user's, not mock's


def test_close_disconnects_every_device(stepped: Stepped) -> None:
    live, _ = stepped
    live.start_recording()
    live.tick()
    live.close()
    assert live.devices is not None
    assert not any(d.is_connected for d in live.devices.present())
    assert live.session is not None and live.session.capture is None
    assert live.session.finished[-1].status == "ok"
