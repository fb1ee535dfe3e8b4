"""Live screen: status frames render, keys reach the session, failures become notifications."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from rich.text import Text
from textual.widgets import RichLog

from console.app import ArmimicApp
from console.models import LinkHealth, LiveEvent, LiveStatus
from console.screens.live import LiveScreen
from console.services import EventSink, Services, StatusSink
from console.widgets.feasibility import FeasibilityIndicator
from console.widgets.session_panel import SessionPanel

pytestmark = pytest.mark.tui

FIXED_T = 1_800_000_000.0


class ScriptedLive:
    """A LiveBackend that plays given frames and records the commands it receives."""

    def __init__(self, frames: list[LiveStatus], fail_start: str | None = None) -> None:
        self.frames = frames
        self.fail_start = fail_start
        self.calls: list[tuple[str, tuple[float, ...]]] = []
        self.recording = False
        self.modality = "robot"
        self.sinks: tuple[StatusSink, EventSink] | None = None

    def start(self, on_status: StatusSink, on_event: EventSink) -> None:
        if self.fail_start:
            raise ConnectionError(self.fail_start)
        self.sinks = (on_status, on_event)
        for frame in self.frames:
            on_status(frame)
        on_event(LiveEvent(FIXED_T, "tracking → infeasible (environment_collision)", "information"))

    def close(self) -> None:
        self.calls.append(("close", ()))

    def start_recording(self) -> str:
        self.calls.append(("start_recording", ()))
        self.recording = True
        return "recording episode 1"

    def stop_recording(self) -> str:
        self.calls.append(("stop_recording", ()))
        self.recording = False
        return "episode 1 saved"

    def next_solution(self) -> None:
        self.calls.append(("next_solution", ()))

    def jog_base(self, dx: float, dy: float, dyaw: float) -> None:
        self.calls.append(("jog_base", (dx, dy, dyaw)))

    def set_modality(self, modality: str) -> str:
        self.calls.append(("set_modality", ()))
        self.modality = modality
        return f"{modality} modality: session restarted"


INFEASIBLE = LiveStatus(
    state="infeasible",
    reason="environment_collision",
    solution_index=1,
    n_solutions=8,
    q=(0.1, -1.4, 1.5, -1.6, -1.57, 0.0),
    clearance={"base": 0.3, "upper_arm": 0.12, "forearm": 0.004, "gripper": 0.0},
    gripper=0.7,
    link=LinkHealth(rate_hz=72.0, rtt_s=0.004, stale=False, connected=True),
    camera_fps=30.0,
    robot_status="mock: idle",
    episodes_in_set=2,
    base_xyz=(0.4, 0.0, 0.0),
)


def make_app(tmp_path: Path, live: ScriptedLive | None) -> ArmimicApp:
    return ArmimicApp(Services(data_dir=tmp_path, live=live, clock=lambda: FIXED_T))


async def test_status_frames_reach_the_indicator_and_keys_reach_the_session(
    tmp_path: Path,
) -> None:
    live = ScriptedLive([LiveStatus(state="tracking", n_solutions=8), INFEASIBLE])
    app = make_app(tmp_path, live)
    async with app.run_test(size=(80, 24)) as pilot:
        await app.workers.wait_for_complete()
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, LiveScreen)
        indicator = screen.query_one(FeasibilityIndicator)
        assert indicator.status.state == "infeasible"
        assert "environment collision" in str(indicator.render())
        assert "IK 2/8" in str(indicator.render())
        await pilot.press("n", "up", "comma", "r")
        await app.workers.wait_for_complete()
        await pilot.pause()
    names = [c[0] for c in live.calls]
    assert names[:4] == ["next_solution", "jog_base", "jog_base", "start_recording"]
    assert live.calls[1][1] == (0.01, 0.0, 0.0)
    assert live.calls[2][1][2] > 0


async def test_start_failure_is_a_notification_not_a_crash(tmp_path: Path) -> None:
    app = make_app(tmp_path, ScriptedLive([], fail_start="headset port 8765 in use"))
    async with app.run_test(size=(80, 24)) as pilot:
        await app.workers.wait_for_complete()
        await pilot.pause()
        messages = [n.message for n in app._notifications]
        assert any("headset port 8765 in use" in m for m in messages)
        assert app.is_running


def test_live_snapshot(tmp_path: Path, snap_compare) -> None:  # type: ignore[no-untyped-def]
    async def settle(pilot) -> None:  # type: ignore[no-untyped-def]
        await pilot.app.workers.wait_for_complete()
        await pilot.pause()
        pilot.app.clear_notifications()
        await pilot.pause()

    app = make_app(tmp_path, ScriptedLive([INFEASIBLE]))
    assert snap_compare(app, terminal_size=(80, 24), run_before=settle)


async def wait_until(pilot, condition, what: str, tries: int = 1200) -> None:  # type: ignore[no-untyped-def]
    """Await a condition the live session's threads make true (bounded, not a fixed sleep)."""
    for _ in range(tries):
        if condition():
            return
        await pilot.pause(0.05)
    log = [strip.text for strip in pilot.app.screen.query_one(RichLog).lines]
    raise AssertionError(f"timed out waiting for {what}; event log: {log}")


async def live_screen_streaming(pilot) -> LiveScreen:  # type: ignore[no-untyped-def]
    """The Live screen once real frames from the session arrive through the link."""
    screen = pilot.app.screen
    assert isinstance(screen, LiveScreen)
    await wait_until(pilot, lambda: screen.status.link.connected
                     and screen.status.state != "connecting", "live frames")  # fmt: skip
    return screen


def saved(screen: LiveScreen) -> int:
    """Episodes the console's r key saved, as its event log reports them."""
    return sum(" saved " in strip.text for strip in screen.query_one(RichLog).lines)


@pytest.mark.slow
async def test_mock_world_through_the_real_link_records_by_keyboard(data_dir: Path) -> None:
    """No config: the mock operator drives the real headset link through the simulator."""
    from console.services import build_services
    from sessions.store import EpisodeStore

    services = build_services(None)
    app = ArmimicApp(services)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            screen = await live_screen_streaming(pilot)
            # the mock operator presses Y/X too; what the keys did shows in the event log
            if screen.status.recording:
                await pilot.press("r")
                await wait_until(pilot, lambda: not screen.status.recording, "operator's take")
            before = saved(screen)
            await pilot.press("r")
            await wait_until(pilot, lambda: screen.status.recording, "recording")
            await wait_until(pilot, lambda: screen.status.elapsed_s > 1.0, "some frames")
            await pilot.press("r")
            await wait_until(pilot, lambda: saved(screen) > before, "saved episode")
            assert screen.status.q and screen.status.n_solutions >= 1
    finally:
        services.close()
    with EpisodeStore(data_dir) as store:
        records = store.episodes()
    assert records and all(r.status in ("ok", "recovered") for r in records)
    assert max(r.frames for r in records) > 0


@pytest.mark.slow
async def test_the_mock_world_base_beats_a_stored_one(data_dir: Path) -> None:
    """A base stored by an earlier session belongs to another set-up: the mock world's own is
    the calibration (the console recorded a stale one: 3 of 4 episodes did not replay)."""
    import numpy as np

    from console.live_backend import SessionLive
    from console.services import build_services
    from hal.mock.world import MockWorld, WorldConfig
    from sessions.base_calibration import save_base

    T_base = MockWorld(WorldConfig()).T_world_base.copy()
    T_base[:3, 3] += (0.01, -0.02, 0.0)
    save_base(data_dir, "default", T_base)
    services = build_services(None)
    app = ArmimicApp(services)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            await live_screen_streaming(pilot)
            live = services.live
            assert isinstance(live, SessionLive) and live.session is not None
            world = live.session.world
            assert world is not None
            session = live.session
            # the world frame is set by the first sample of a world (again after a restart)
            await wait_until(pilot, lambda: session.calibration().T_track_world is not None,
                             "the session's world frame")  # fmt: skip
            cal = session.calibration()
            assert cal.T_track_world is not None
            np.testing.assert_allclose(cal.T_track_world @ cal.T_world_base, world.T_world_base,
                                       atol=1e-9)  # fmt: skip
    finally:
        services.close()


def panel_lines(panel: SessionPanel) -> list[str]:
    return [line.plain for line in panel.render().renderables if isinstance(line, Text)]


async def test_a_recorder_failure_is_an_error_notification_and_the_panel_shows_the_rate(
    tmp_path: Path,
) -> None:
    """What SessionLive makes of a RecorderFailed reaches the operator as an error toast; while
    recording, the Session panel shows the achieved grid rate and the missed steps."""
    from console.live_backend import describe_event
    from sessions.events import RecorderFailed

    recording = dataclasses.replace(INFEASIBLE, recording=True, elapsed_s=12.0,
                                    achieved_rate_hz=9.4, missed_steps=3)  # fmt: skip
    live = ScriptedLive([recording])
    app = make_app(tmp_path, live)
    message = "disk full: recording ep.mcap stopped; its 40 samples written before are kept"
    async with app.run_test(size=(80, 24)) as pilot:
        await app.workers.wait_for_complete()
        await pilot.pause()
        panel = app.screen.query_one(SessionPanel)
        assert "rate      9.4 Hz  3 missed" in panel_lines(panel)
        assert live.sinks is not None
        text, severity = describe_event(RecorderFailed(0, message))
        live.sinks[1](LiveEvent(FIXED_T, text, severity))
        await pilot.pause()
        toasts = [(n.message, n.severity) for n in app._notifications]
        assert (f"recorder error: {message}", "error") in toasts
        log = "".join(strip.text for strip in app.screen.query_one(RichLog).lines)
        assert message.replace(" ", "") in log.replace(" ", "")  # the log wraps it
        live.sinks[0](dataclasses.replace(recording, recording=False))
        await pilot.pause()
        assert not any("missed" in ln for ln in panel_lines(panel))


async def test_the_modality_key_restarts_the_session_in_teleop_and_the_mock_arm_follows_the_hand(
    tmp_path: Path,
) -> None:
    """m switches robot → teleop on the stepped mock world: the hand drives the mock robot
    (its measured joints move) and the episode recorded then is a teleop one."""
    import numpy as np

    from console.live_backend import SessionLive
    from hal.config import HalConfig
    from hal.mock.config import MockHeadsetConfig
    from sessions.store import EpisodeStore

    hal = HalConfig(headset=MockHeadsetConfig(image_period_s=0),
                    world={"seed": 0, "width": 320, "height": 240})  # fmt: skip
    live = SessionLive(hal, tmp_path, clock=lambda: FIXED_T, stepped=True)
    app = ArmimicApp(Services(data_dir=tmp_path, live=live, clock=lambda: FIXED_T))
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            await wait_until(pilot, lambda: live.session is not None, "live session")
            screen = app.screen
            assert isinstance(screen, LiveScreen)
            assert str(screen.sub_title).startswith("robot modality (m: next)")
            await pilot.press("m")
            await wait_until(pilot, lambda: live.modality == "teleop"
                             and "teleop" in str(screen.sub_title), "teleop")  # fmt: skip
            session, robot = live.session, live.devices.robot if live.devices else None
            assert session is not None and session.config.modality == "teleop"
            assert session.teleop is not None and robot is not None
            q0 = robot.read_state().q.copy()
            for _ in range(150):
                live.tick()
            if not live.recording:
                await pilot.press("r")
                await wait_until(pilot, lambda: live.recording, "recording")
            await pilot.press("m")  # refused while recording
            await app.workers.wait_for_complete()
            assert live.modality == "teleop" and live.recording
            for _ in range(250):
                live.tick()
            q1 = robot.read_state().q.copy()
            await pilot.press("r")
            await wait_until(pilot, lambda: not live.recording, "saved")
            assert np.abs(q1 - q0).max() > 0.05, "the mock arm followed the hand"
            await pilot.press("m")  # teleop → hand while not recording
            await wait_until(pilot, lambda: live.modality == "hand", "hand")
    finally:
        live.close()
    with EpisodeStore(tmp_path) as store:
        records = store.episodes()
    assert records and {r.modality for r in records} == {"teleop"}
    assert max(r.frames for r in records) > 10
