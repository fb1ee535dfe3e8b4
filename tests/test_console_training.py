"""Training screen: the child-process pipeline (process, then train), progress, loss, cancel.

The ``armimic`` CLI is replaced by a small script speaking the same JSON progress lines, so the
test exercises the real child-process handling without spending minutes training.
"""

from __future__ import annotations

import json
import os
import sys
import textwrap
import time
from pathlib import Path

import pytest
from textual.widgets import Input, ProgressBar

from console.app import ArmimicApp
from console.jobs import JOB_NICENESS, parse_progress, training_threads
from console.screens.training import TrainingScreen
from console.services import Services

pytestmark = pytest.mark.tui

FAKE_CLI = textwrap.dedent(
    """
    import json, sys, time
    args = sys.argv[1:]
    if args[0] == "process":
        print(json.dumps({"dataset": args[args.index("--out") + 1], "episodes": 2}))
        sys.exit(0)
    steps = int(args[args.index("--steps") + 1])
    record = __import__("os").environ.get("FAKE_RECORD")
    if record:  # what the child was given: its priority and its torch threads
        threads = int(args[args.index("--threads") + 1])
        open(record, "w").write(json.dumps({"nice": __import__("os").nice(0), "threads": threads}))
    for step in range(1, steps + 1):
        print(json.dumps({"step": step, "total_steps": steps, "loss": 1.0 / step,
                          "lr": 5e-5, "eta_s": float(steps - step)}), flush=True)
        if "--block" in args or __import__("os").environ.get("FAKE_BLOCK"):
            time.sleep(600)
    if __import__("os").environ.get("FAKE_FAIL"):
        print("RuntimeError: dataset has no episodes", file=sys.stderr)
        sys.exit(1)
    print(json.dumps({"steps_done": steps, "run": "x"}))
    """
)


def make_app(tmp_path: Path) -> ArmimicApp:
    script = tmp_path / "fake_cli.py"
    script.write_text(FAKE_CLI)
    cli = [sys.executable, str(script)]
    return ArmimicApp(Services(data_dir=tmp_path, cli=cli, clock=lambda: 1_800_000_000.0))


async def open_training(app: ArmimicApp, pilot) -> TrainingScreen:  # type: ignore[no-untyped-def]
    await pilot.press("3")
    await pilot.pause()
    assert isinstance(app.screen, TrainingScreen)
    return app.screen


def test_progress_lines_parse() -> None:
    p = parse_progress('{"step": 5, "total_steps": 50, "loss": 0.5, "eta_s": 12.0}')
    assert p is not None and (p.step, p.total_steps, p.loss, p.eta_s) == (5, 50, 0.5, 12.0)
    assert parse_progress("step 5/50 loss 0.5") is None
    assert parse_progress('{"steps_done": 50}') is None


async def test_launch_shows_progress_and_loss(tmp_path: Path) -> None:
    app = make_app(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_training(app, pilot)
        await pilot.press("n", "backspace", "backspace", "backspace", "1", "2", "enter")
        assert screen.query_one("#steps", Input).value == "12"
        await pilot.press("p", "p")  # cycle the preset and back
        assert screen.preset == "cpu"
        await pilot.press("l")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert screen.losses == [1.0 / s for s in range(1, 13)]
        assert screen.query_one(ProgressBar).progress == 12
        assert any("finished" in n.message for n in app._notifications)


async def test_training_runs_niced_and_leaves_a_core_to_the_live_loop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    record = tmp_path / "child.json"
    monkeypatch.setenv("FAKE_RECORD", str(record))
    app = make_app(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_training(app, pilot)
        screen.query_one("#steps", Input).value = "2"
        await pilot.press("l")
        await app.workers.wait_for_complete()
        await pilot.pause()
    child = json.loads(record.read_text())
    assert child["nice"] == min(19, os.nice(0) + JOB_NICENESS)
    assert child["threads"] == training_threads() == max(1, (os.cpu_count() or 1) - 1)
    assert training_threads(1) == 1 and training_threads(16) == 15


async def test_failure_names_the_cause(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_FAIL", "1")
    app = make_app(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_training(app, pilot)
        screen.query_one("#steps", Input).value = "3"
        await pilot.press("l")
        await app.workers.wait_for_complete()
        await pilot.pause()
        errors = [n.message for n in app._notifications if n.severity == "error"]
        assert any("dataset has no episodes" in m for m in errors)


async def test_cancel_stops_the_child(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FAKE_BLOCK", "1")
    app = make_app(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_training(app, pilot)
        await pilot.press("l")
        for _ in range(500):  # wait for the first progress line (a condition, not a duration)
            if screen.last is not None:
                break
            await pilot.pause(0.01)
        assert screen.last is not None
        await pilot.press("x")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert screen.job is not None and not screen.job.running
        assert any("cancelled" in n.message for n in app._notifications)


async def test_bad_steps_is_refused(tmp_path: Path) -> None:
    app = make_app(tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_training(app, pilot)
        screen.query_one("#steps", Input).value = "0"
        await pilot.press("l")
        await pilot.pause()
        assert screen.job is None
        assert any("steps must be" in n.message for n in app._notifications)


def test_training_snapshot(tmp_path: Path, snap_compare, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()

    async def settle(pilot) -> None:  # type: ignore[no-untyped-def]
        await pilot.press("3")
        await pilot.pause()
        pilot.app.screen.query_one("#steps", Input).value = "30"
        await pilot.press("l")
        await pilot.app.workers.wait_for_complete()
        await pilot.pause()
        pilot.app.clear_notifications()
        await pilot.pause()

    assert snap_compare(make_app(tmp_path), terminal_size=(80, 24), run_before=settle)
