"""Live session: auto-pause on infeasible / stale spans, controller gestures, events (synthetic
headset; the mock-world run end to end is in test_sessions_cli)."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np
import pytest

from hal.base import HeadsetLink, RevealedPoses
from hal.errors import DeviceTimeoutError
from hal.factory import Devices
from hal.mock.hand import T_WRIST_PINCH
from hal.types import ControllerState, Feedback, HeadsetSample
from sessions import schema
from sessions.align import AlignConfig, read_aligned
from sessions.calibrations import current
from sessions.events import (
    BaseMoved,
    EventBus,
    LinkChanged,
    RecordingPaused,
    RecordingResumed,
    RecordingStarted,
    RecordingStopped,
    SessionEvent,
    SolutionChanged,
    StateChanged,
    WorldFrameSet,
)
from sessions.live import LiveConfig, LiveSession
from sessions.mcapfile import iter_decoded
from sessions.recorder import RecorderConfig

if TYPE_CHECKING:
    from hal.mock.world import MockWorld

DT = 1_000_000_000 // 72  # headset period [ns]
T_TRACK_BASE = np.eye(4)
T_TRACK_BASE[:3, 3] = (0.5, 0.0, -0.4)
R_DOWN = np.diag([1.0, -1.0, -1.0])


def tcp(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_DOWN, (x, y, z)
    return T


class FakeHeadset(HeadsetLink):
    """A headset that plays scripted samples; ``None`` in the script means the link is silent."""

    def __init__(self) -> None:
        super().__init__()
        self.next: HeadsetSample | None = None
        self.feedback: list[Feedback] = []
        self.connect()

    def _connect(self) -> None:
        pass

    def _disconnect(self) -> None:
        pass

    @property
    def stale(self) -> bool:
        return self.next is None

    def read_latest(self, max_age_s: float = 0.1) -> HeadsetSample:
        if self.next is None:
            raise DeviceTimeoutError("headset: silent")
        return self.next

    def read_image(self, max_age_s: float = 0.5):
        return None

    def send_feedback(self, feedback: Feedback) -> None:
        self.feedback.append(feedback)


class Script:
    """Drives a LiveSession with synthetic samples on a synthetic clock."""

    def __init__(self, tmp_path, modality: str = "robot", stale_s: float = 0.15,
                 T_track_cam: np.ndarray | None = None) -> None:  # fmt: skip
        self.t = 1_000_000_000
        self.seq = 0
        self.headset = FakeHeadset()
        self.session = LiveSession(Devices(self.headset), LiveConfig(
            modality=modality, data_dir=str(tmp_path), T_track_base=T_TRACK_BASE,
            T_track_cam=T_track_cam, stale_s=stale_s,
            recorder=RecorderConfig(block_when_full=True, fsync=False)),
            clock=lambda: self.t)  # fmt: skip
        self.events = self.session.events.subscribe()

    def sample(self, T_base_tcp: np.ndarray | None, **controller) -> HeadsetSample:
        self.seq += 1
        wrist = None
        if T_base_tcp is not None:
            wrist = T_TRACK_BASE @ T_base_tcp @ np.linalg.inv(T_WRIST_PINCH)
        joints = None
        if wrist is not None:
            joints = np.full((25, 3), np.nan)
            joints[4] = (T_TRACK_BASE @ T_base_tcp)[:3, 3] + (0, 0.03, 0)   # thumb tip
            joints[9] = (T_TRACK_BASE @ T_base_tcp)[:3, 3] - (0, 0.03, 0)   # index tip: 6 cm
        return HeadsetSample(self.seq, self.t, self.t, np.eye(4), wrist, joints,
                             1.0 if wrist is not None else 0.0, ControllerState(**controller))

    def run(self, seconds: float, T_base_tcp: np.ndarray | None, silent: bool = False,
            **controller) -> None:  # fmt: skip
        for _ in range(int(seconds * 72)):
            self.t += DT
            self.headset.next = None if silent else self.sample(T_base_tcp, **controller)
            self.session.poll()

    def drain(self) -> list[SessionEvent]:
        out = []
        while not self.events.empty():
            out.append(self.events.get())
        return out


def sample_times(path) -> list[int]:
    return [m.log_time_ns for m in iter_decoded(path, {schema.SAMPLE})]


def test_infeasible_span_records_nothing_and_is_listed_as_a_pause(tmp_path):
    s = Script(tmp_path)
    home = tcp(0.30, 0.10, 0.20)
    s.run(0.5, home)
    s.run(0.05, home, y=True)                  # Y: start
    s.run(1.0, home)
    t_bad = s.t
    s.run(1.0, tcp(1.50, 0.10, 0.20))           # out of reach
    s.run(0.3, tcp(0.30, 0.10, 0.20))           # back to the held pose: realigned
    t_back = s.t
    s.run(1.0, home)
    s.run(0.05, home, x=True)                  # X: stop
    (rec,) = s.session.finished
    assert len(rec.pauses) == 1 and rec.pauses[0][2] == "infeasible:unreachable"
    times = np.array(sample_times(tmp_path / rec.file))
    inside = times[(times > t_bad) & (times < t_back - 0.3e9)]
    assert inside.size == 0
    assert (times < t_bad).sum() >= 9 and (times > t_back).sum() >= 9
    events = s.drain()
    kinds = {type(e) for e in events}
    assert {RecordingPaused, RecordingResumed} <= kinds
    to = {e.to_state for e in events if isinstance(e, StateChanged)}
    assert {"infeasible", "tracking"} <= to
    assert rec.infeasible_events == 1
    ep = read_aligned(tmp_path / rec.file, AlignConfig(images=False))
    assert len(ep.segments) == 2 and ep.pauses[0][2] == "infeasible:unreachable"
    assert np.isfinite(ep.q).all()
    states = {f.state for f in s.headset.feedback}
    assert {"tracking", "infeasible"} <= states


def test_stale_link_span_records_nothing_and_is_listed_as_a_pause(tmp_path):
    s = Script(tmp_path)
    home = tcp(0.30, 0.10, 0.20)
    s.run(0.2, home, y=True)
    s.run(1.0, home)
    t_quiet = s.t
    s.run(1.0, None, silent=True)
    t_loud = s.t
    s.run(1.5, home)
    s.session.stop_recording()
    (rec,) = s.session.finished
    assert [p[2] for p in rec.pauses] == ["stale"]
    times = np.array(sample_times(tmp_path / rec.file))
    assert times[(times > t_quiet + 0.15e9) & (times < t_loud)].size == 0
    assert (times > t_loud).sum() >= 9
    link = [e.healthy for e in s.drain() if isinstance(e, LinkChanged)]
    assert link == [False, True]
    assert any(f.state == "stale" for f in s.headset.feedback)


def test_hand_lost_pauses_hand_only_recording(tmp_path):
    s = Script(tmp_path, modality="hand")
    home = tcp(0.30, 0.10, 0.20)
    s.run(0.2, home, y=True)
    s.run(1.0, home)
    s.run(0.5, None)   # samples keep coming, the hand is not tracked
    s.run(1.0, home)
    rec = s.session.stop_recording()
    assert rec is not None and [p[2] for p in rec.pauses] == ["hand_lost"]
    ep = read_aligned(tmp_path / rec.file, AlignConfig(images=False))
    assert np.isnan(ep.q).all()                    # hand-only: no joints
    assert np.isfinite(ep.T_world_wrist).all() and ep.modality == "hand"
    assert all(f.q is None for f in s.headset.feedback)


def test_trigger_cycles_solutions_and_grip_joystick_moves_the_base(tmp_path):
    T_track_cam = np.eye(4)
    T_track_cam[:3, 3] = (1.0, 0.2, 0.3)
    s = Script(tmp_path, T_track_cam=T_track_cam)
    home = tcp(0.30, 0.10, 0.20)
    s.run(0.3, home)
    first = s.headset.feedback[-1].solution_index
    s.run(0.05, home, trigger=1.0)
    s.run(0.1, home)
    assert s.headset.feedback[-1].solution_index != first
    assert s.headset.feedback[-1].n_solutions >= 2
    before = s.session.T_world_base.copy()
    s.run(0.5, home, grip=1.0, joystick=(0.0, 1.0))   # forward for 0.5 s at 0.1 m/s
    moved = s.session.T_world_base[:3, 3] - before[:3, 3]
    assert moved[0] == pytest.approx(0.05, abs=0.01) and abs(moved[1]) < 1e-9
    assert current(tmp_path, "cam_base") is None       # saved once the grip is let go
    s.run(0.05, home)
    stored = current(tmp_path, "cam_base")              # relative to the camera
    assert stored is not None and stored.method == "joystick"
    np.testing.assert_allclose(T_track_cam @ stored.T, s.session._T_track_base, atol=1e-9)
    kinds = {type(e) for e in s.drain()}
    assert {SolutionChanged, BaseMoved} <= kinds


def test_event_bus_fans_out_and_never_blocks():
    bus = EventBus()
    q = bus.subscribe(maxsize=5)
    seen = []
    bus.add_callback(seen.append)
    threads = [threading.Thread(target=lambda: [bus.publish(SessionEvent(i)) for i in
                                                range(100)]) for _ in range(4)]  # fmt: skip
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(seen) == 400 and q.qsize() == 5 and bus.lost == 395


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="unknown modality 'vr'"):
        LiveConfig(modality="vr")
    with pytest.raises(ValueError, match="rate_hz"):
        LiveConfig(rate_hz=0)
    with pytest.raises(ValueError, match="T_track_base"):
        LiveConfig(T_track_base=np.eye(3))


def test_teleop_records_the_real_arm_through_the_same_recorder(tmp_path):
    from hal.types import RobotMode, RobotState, SafetyMode

    s = Script(tmp_path, modality="teleop")
    q_real = np.linspace(0.1, 0.6, 6)
    robot = SimpleNamespace(is_connected=True, read_state=lambda: RobotState(
        s.t, q_real, np.zeros(6), tcp(0.3, 0.1, 0.2), 0.2, RobotMode.RUNNING,
        SafetyMode.NORMAL))  # fmt: skip
    s.session.devices = dataclasses.replace(s.session.devices, robot=robot)
    s.run(0.2, tcp(0.30, 0.10, 0.20), y=True)
    s.run(1.0, tcp(0.30, 0.10, 0.20))
    rec = s.session.stop_recording()
    assert rec is not None and rec.modality == "teleop"
    ep = read_aligned(tmp_path / rec.file, AlignConfig(images=False))
    np.testing.assert_allclose(ep.q, np.repeat(q_real[None], ep.n_steps, axis=0))
    assert ep.gripper_closed.all()


def test_real_time_thread_with_a_realtime_mock_world(tmp_path):
    from hal.config import config_from_dict, load_hal_config
    from hal.factory import build_devices

    hc = load_hal_config(None)
    hc.world = {"seed": 4, "width": 96, "height": 72, "realtime": True}
    hc.headset = config_from_dict("headset", {"image_period_s": 0})
    dev = build_devices(hc)
    for d in (dev.headset, dev.camera, dev.robot):
        d.connect()
    session = LiveSession(dev, LiveConfig(data_dir=str(tmp_path)))
    events = session.events.subscribe()
    dev.world.start()
    try:
        session.start()
        session.start_recording()
        deadline = dev.world.t_ns + 1_500_000_000
        while dev.world.t_ns < deadline:
            threading.Event().wait(0.05)
        with pytest.raises(RuntimeError, match="already running"):
            session.start()
    finally:
        session.stop()
        dev.world.stop()
    assert dev.headset.feedback_count > 20 and not session.errors
    (rec,) = session.finished
    assert rec.frames >= 5 and rec.status == "ok"
    kinds = set()
    while not events.empty():
        kinds.add(type(events.get()))
    assert {WorldFrameSet, RecordingStarted, RecordingStopped} <= kinds


class NextHeadset(FakeHeadset):
    """A link that hands out each sample once itself (``hal.quest``'s ``read_next``)."""

    def __init__(self) -> None:
        super().__init__()
        self.queue: list[HeadsetSample] = []
        self.waits: list[float] = []

    def read_next(self, timeout_s: float = 0.1) -> HeadsetSample | None:
        self.waits.append(timeout_s)
        return self.queue.pop(0) if self.queue else None

    def read_latest(self, max_age_s: float = 0.1) -> HeadsetSample:
        raise AssertionError("read_latest polled although the link offers read_next")


def test_a_repeated_sample_is_processed_once_and_a_restarted_seq_is_not_a_repeat(tmp_path):
    s = Script(tmp_path)
    home = tcp(0.30, 0.10, 0.20)
    s.headset.next = s.sample(home)
    assert s.session.poll() is not None
    s.t += DT // 2
    assert s.session.poll() is None  # read_latest hands out the same sample again
    assert len(s.headset.feedback) == 1
    s.t += DT
    s.seq = 0  # the headset page reloaded: seq starts over, time goes on
    s.headset.next = s.sample(home)
    assert s.session.poll() is not None and len(s.headset.feedback) == 2


def test_a_link_that_overrides_read_next_paces_the_session(tmp_path):
    s = Script(tmp_path)
    link = NextHeadset()
    s.session.devices = Devices(link)
    home = tcp(0.30, 0.10, 0.20)
    first = s.sample(home)
    s.t += DT
    link.queue = [first, s.sample(home)]
    assert s.session.poll(wait_s=0.01).t_ns == first.t_ns
    assert s.session.poll().t_ns == s.t
    assert s.session.poll() is None
    assert len(link.feedback) == 2 and link.waits[0] == 0.01
    s.t += int(0.2e9)  # silent past stale_s
    assert s.session.poll().stale and link.feedback[-1].state == "stale"


class FakeWorld:
    """The SimWorld protocol with a given base pose (no simulation)."""

    def __init__(self, T_world_base: np.ndarray) -> None:
        self.revealed: RevealedPoses | None = RevealedPoses(T_world_base, np.eye(4))
        self.generation, self.seed, self.t_ns, self.realtime = 1, 0, 0, True

    def step(self, dt_s: float) -> None:
        pass

    def describe(self) -> dict[str, object]:
        return {"seed": self.seed}


def test_the_table_plane_comes_from_the_config_or_the_mock_world(tmp_path):
    def monitor_table(devices, **cfg):  # type: ignore[no-untyped-def]
        s = LiveSession(devices, LiveConfig(data_dir=str(tmp_path), **cfg))
        return s.tracker.monitor.config.table_z

    headset = FakeHeadset()
    assert monitor_table(Devices(headset)) is None  # no calibration of a table: no plane
    assert monitor_table(Devices(headset), table_z_m=-0.02) == -0.02
    T = np.eye(4)
    T[2, 3] = 0.03  # the mock's base stands on its table top (z = 0) ... here 3 cm above it
    assert monitor_table(Devices(headset, world=FakeWorld(T))) == pytest.approx(-0.03)
    hidden = FakeWorld(T)
    hidden.revealed = None  # reveal_calibration = false: the world keeps its base pose to itself
    assert monitor_table(Devices(headset, world=hidden)) is None


def test_keyboard_presses_are_injected_into_the_processed_samples(tmp_path):
    s = Script(tmp_path)
    home = tcp(0.30, 0.10, 0.20)
    s.run(0.3, home)
    first = s.headset.feedback[-1].solution_index
    s.session.inject_controller(ControllerState(trigger=1.0))
    s.run(0.1, home)
    assert s.headset.feedback[-1].solution_index != first
    before = s.session.T_world_base.copy()
    s.session.inject_controller(ControllerState(grip=1.0, joystick=(0.0, 1.0)), samples=36)
    s.run(1.0, home)  # 36 samples of 1/72 s forward at 0.1 m/s: 5 cm
    moved = s.session.T_world_base[:3, 3] - before[:3, 3]
    assert moved[0] == pytest.approx(0.05, abs=1e-6)


def test_status_is_a_snapshot_of_state_track_feedback_and_recording(tmp_path):
    s = Script(tmp_path)
    assert s.session.status().state == "connecting" and s.session.status().track is None
    home = tcp(0.30, 0.10, 0.20)
    s.run(0.2, home, y=True)
    s.run(1.0, home)
    st = s.session.status()
    assert st.state == "tracking" and st.track is not None and st.track.q is not None
    assert st.feedback == s.headset.feedback[-1] and st.recording is not None
    assert st.recording.frames >= 9 and st.recording.missed_steps == 0
    s.run(0.3, None, silent=True)
    assert s.session.status().state == "stale" and s.session.status().recording.paused


def test_grid_steps_with_no_sample_are_counted_as_drops(tmp_path):
    """A loop that falls behind must not silently re-anchor the 10 Hz grid (issue 14)."""
    s = Script(tmp_path, stale_s=1.0)
    home = tcp(0.30, 0.10, 0.20)
    s.run(0.2, home, y=True)
    s.run(1.0, home)
    for _ in range(8):  # a starved loop: one sample every 250 ms (2.5 grid periods)
        s.t += 250_000_000
        s.headset.next = s.sample(home)
        s.session.poll()
    st = s.session.status().recording
    assert st is not None and st.missed_steps >= 8 and st.achieved_rate_hz < 9.0
    rec = s.session.stop_recording()
    stopped = [e for e in s.drain() if isinstance(e, RecordingStopped)]
    assert rec is not None and rec.drops == stopped[0].missed_steps == st.missed_steps


@pytest.fixture
def tiny_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A data folder on its own 2 MiB tmpfs (needs root), episodes allowed to start on it."""
    import subprocess

    mnt = tmp_path / "disk"
    mnt.mkdir()
    out = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                         capture_output=True, text=True)  # fmt: skip
    if out.returncode != 0:
        pytest.fail(f"cannot mount a 2 MiB tmpfs at {mnt} (needs root): {out.stderr.strip()}")
    monkeypatch.setenv("ARMIMIC_MIN_FREE_MB", "0")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def realtime_mock_devices(seed: int = 0) -> Devices:
    from hal.config import HalConfig, MockHeadsetConfig
    from sessions.builder import session_devices

    hc = HalConfig(headset=MockHeadsetConfig(image_period_s=0), world={"seed": seed})
    return session_devices(hc, realtime=True)


def wait_world_s(world: MockWorld, seconds: float,
                 until: Callable[[], bool] = lambda: False) -> None:  # fmt: skip
    """Wait ``seconds`` of the real-time mock world's clock, or until ``until()``."""
    deadline = world.t_ns + int(seconds * 1e9)
    while world.t_ns < deadline and not until():
        threading.Event().wait(0.02)


def test_a_full_disk_stops_the_recording_not_the_real_time_loop(tiny_disk: Path) -> None:
    """The recorder's writer hits ENOSPC: one RecorderFailed says what was kept, the episode's
    row is ``error`` (and it is listed as stopped), and the loop goes on answering samples."""
    from hal.mock.headset import MockHeadset
    from sessions.builder import live_config
    from sessions.events import RecorderFailed

    dev = realtime_mock_devices()
    headset, world = dev.headset, dev.world
    assert isinstance(headset, MockHeadset) and world is not None
    for d in dev.present():
        d.connect()
    session = LiveSession(dev, live_config(task="pickplace", data_dir=str(tiny_disk),
                                           realtime=True))  # fmt: skip
    events = session.events.subscribe()
    world.start()
    try:
        session.start()  # the mock operator's Y starts its one take of this world
        wait_world_s(world, 60.0, until=lambda: session.status().error is not None)
        failed_at, t_failed = headset.feedback_count, session.status().t_ns
        wait_world_s(world, 1.0)  # the loop keeps going after the failure
        st = session.status()
        assert st.running and st.recording is None and st.state != "stale"
        assert headset.feedback_count >= failed_at + 5 and st.t_ns > t_failed
    finally:
        session.stop()
        world.stop()
    seen: list[SessionEvent] = []
    while not events.empty():
        seen.append(events.get())
    (episode,) = [e.episode_id for e in seen if isinstance(e, RecordingStarted)]
    failures = [e for e in seen if isinstance(e, RecorderFailed)]
    assert len(failures) == 1, [f.message for f in failures]
    message = failures[0].message
    assert message.startswith("disk full: recording ") and episode in message
    assert "samples written before are kept" in message
    assert session.errors == [message] and st.error == message
    row = session.store.get(episode)
    assert row.status == "error" and row.error.startswith(message)
    stopped = [e for e in seen if isinstance(e, RecordingStopped)]
    assert [(e.episode_id, e.status) for e in stopped] == [(episode, "error")]
    assert [r.id for r in session.finished] == [episode]


def test_armimic_record_realtime_returns_with_the_disk_full_message(tiny_disk: Path) -> None:
    """``armimic record --realtime`` ends its wait when the recorder fails (it used to wait out
    max_episode_s + 30 s): a one-hour limit here would hang the test if it did not."""
    from sessions.collect import record_episodes
    from sessions.errors import RecordingError

    with pytest.raises(RecordingError, match=r"^disk full: recording .* samples written before "
                                              r"are kept"):  # fmt: skip
        record_episodes("pickplace", 1, realtime=True, data_dir=str(tiny_disk), images=False,
                        max_episode_s=3600.0)  # fmt: skip
    from sessions.store import EpisodeStore

    with EpisodeStore(tiny_disk) as store:
        (row,) = store.episodes()
    assert row.status == "error" and row.error.startswith("disk full")
