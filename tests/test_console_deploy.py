"""Deploy screen: dry run first, arming needs confirmation, space stops, telemetry shows."""

from __future__ import annotations

import os
import re
import threading
import time
from pathlib import Path
from typing import ClassVar

import pytest

from console.app import ArmimicApp
from console.screens.confirm import ConfirmModal
from console.screens.deploy import DeployScreen
from console.services import Services
from learning.deploy.realtime import EndReason, RunSummary
from learning.deploy.runner import DeployOutcome, DeployRequest, DeployTick, TickSink
from tests.deploy_fixtures import SMALL_WORLD_HAL, slow_host, tiny_checkpoint

pytestmark = pytest.mark.tui


class ScriptedRunner:
    """Ticks until stopped (like the control loop: STOP is honoured on the next tick)."""

    made: ClassVar[list[DeployRequest]] = []

    def __init__(self, request: DeployRequest, on_tick: TickSink) -> None:
        self.request, self.on_tick = request, on_tick
        self.stop_event = threading.Event()
        self.first_tick = threading.Event()
        ScriptedRunner.made.append(request)

    def run(self) -> DeployOutcome:
        tick = 0
        while not self.stop_event.is_set():
            tick += 1
            refusal = "speed: joint 2 too fast"
            self.on_tick(
                DeployTick(
                    tick=tick,
                    t_s=tick * 0.04,
                    period_ms=40.0,
                    q=(0.0,) * 6,
                    gripper=1.0,
                    refusals=1,
                    last_refusal=refusal,
                    success=None,
                )
            )
            self.first_tick.set()
            self.stop_event.wait(0.04)
        end = EndReason.STOP_REQUEST
        return DeployOutcome(RunSummary(tick, tick, 0, "stop_request: stop requested", end))

    def stop(self) -> None:
        self.stop_event.set()


@pytest.fixture
def app(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> ArmimicApp:
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    run = tmp_path / "runs" / "run-a"
    run.mkdir(parents=True)
    (run / "model.safetensors").write_bytes(b"")  # listed as a checkpoint; the runner is scripted
    os.utime(run, (1_800_000_000, 1_800_000_000))
    ScriptedRunner.made = []
    return ArmimicApp(Services(data_dir=tmp_path, deploy_runner=ScriptedRunner))


async def open_deploy(app: ArmimicApp, pilot) -> DeployScreen:  # type: ignore[no-untyped-def]
    await pilot.press("4")
    await pilot.pause()
    await app.workers.wait_for_complete()
    await pilot.pause()
    assert isinstance(app.screen, DeployScreen)
    return app.screen


async def test_dry_run_then_arm_with_confirmation_and_space_stops(app: ArmimicApp) -> None:
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_deploy(app, pilot)
        await pilot.press("o", "a")  # robot ur, arm before a dry run: refused
        await pilot.pause()
        assert ScriptedRunner.made == []
        await pilot.press("d")
        await pilot.pause()
        runner = screen.runner
        assert isinstance(runner, ScriptedRunner)
        assert runner.first_tick.wait(10)
        await pilot.press("space")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert runner.stop_event.is_set() and screen.runner is None
        assert screen.last is not None and screen.last.refusals == 1
        assert "run-a" in screen.dry_run_passed

        await pilot.press("a")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmModal)
        await pilot.press("n")  # declined: nothing moves
        await pilot.pause()
        assert [r.robot for r in ScriptedRunner.made] == ["mock"]
        await pilot.press("a", "y")
        await pilot.pause()
        assert [r.robot for r in ScriptedRunner.made] == ["mock", "ur"]
        await pilot.press("space")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert screen.runner is None


async def test_runner_failure_is_a_notification(tmp_path: Path) -> None:
    class Failing(ScriptedRunner):
        def run(self) -> DeployOutcome:
            raise ConnectionError("robot 192.168.1.10:30004 unreachable")

    (tmp_path / "runs" / "r").mkdir(parents=True)
    (tmp_path / "runs" / "r" / "model.safetensors").write_bytes(b"")
    app = ArmimicApp(Services(data_dir=tmp_path, deploy_runner=Failing))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_deploy(app, pilot)
        await pilot.press("d")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert any("unreachable" in n.message for n in app._notifications)
        assert app.is_running
        assert not screen.dry_run_passed


def test_deploy_snapshot(app: ArmimicApp, snap_compare) -> None:  # type: ignore[no-untyped-def]
    async def settle(pilot) -> None:  # type: ignore[no-untyped-def]
        await pilot.press("4")
        await pilot.pause()
        await pilot.app.workers.wait_for_complete()
        await pilot.pause()

    assert snap_compare(app, terminal_size=(80, 24), run_before=settle)


async def test_safety_stopped_dry_run_does_not_unlock_arming(tmp_path: Path) -> None:
    class SafetyStopped(ScriptedRunner):
        def run(self) -> DeployOutcome:
            detail = "stale: observation is 572 ms old"
            return DeployOutcome(RunSummary(1, 0, 0, detail, EndReason.SAFETY))

    (tmp_path / "runs" / "r").mkdir(parents=True)
    (tmp_path / "runs" / "r" / "model.safetensors").write_bytes(b"")
    ScriptedRunner.made = []
    app = ArmimicApp(Services(data_dir=tmp_path, deploy_runner=SafetyStopped))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_deploy(app, pilot)
        await pilot.press("d")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert not screen.dry_run_passed
        await pilot.press("o", "a")
        await pilot.pause()
        assert [r.robot for r in ScriptedRunner.made] == ["mock"]
        assert any("dry run not passed" in n.message for n in app._notifications)


async def test_dry_run_on_a_starved_host_passes_on_the_mock_clock(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real runner, a machine far too slow for 25 Hz (every render 250 ms, every chunk
    300 ms): the dry run runs on the mock world's clock, so nothing goes stale and arming
    unlocks (on the wall clock it ended "stale: observation is 2xx ms old" every time)."""
    run = tiny_checkpoint(tmp_path / "train")
    (tmp_path / "runs").mkdir()
    run.rename(tmp_path / "runs" / "tiny")
    hal = tmp_path / "hal.toml"
    hal.write_text(SMALL_WORLD_HAL)
    slow_host(monkeypatch)
    app = ArmimicApp(Services(data_dir=tmp_path, hal_path=str(hal)))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_deploy(app, pilot)
        await pilot.press("d")
        for _ in range(600):  # bounded: until 6 ticks ran, or the run ended
            await pilot.pause(0.05)
            last = screen.last
            if screen.runner is None or (last is not None and last.tick >= 6):
                break
        await pilot.press("space")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert screen.last is not None and screen.last.tick >= 6
        assert screen.last.refusals == 0
        ended = [n.message for n in app._notifications if n.message.startswith("tiny on mock")]
        assert ended and int(re.search(r"(\d+) commands", ended[-1]).group(1)) > 0, ended
        assert "tiny" in screen.dry_run_passed, ended
