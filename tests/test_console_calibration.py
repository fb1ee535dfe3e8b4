"""Calibration screen: on the mock world with its truth hidden, the touch routine is run by the
mock operator from the keyboard, the fit stored on Save, and the live session then uses it."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from textual.pilot import Pilot
from textual.widgets import Static

from console.app import ArmimicApp
from console.calibration_backend import RoutineView
from console.live_backend import SessionLive
from console.screens.calibration import CalibrationScreen, board_diagram, instruction
from console.services import Services
from core.board import DEFAULT_BOARD, touch_points
from hal.config import HalConfig
from hal.mock.config import MockHeadsetConfig
from sessions import calibrations

pytestmark = pytest.mark.tui

FIXED_T = 1_800_000_000.0
#: The mock world with its camera pose hidden from the session, as real devices are.
HIDDEN = HalConfig(headset=MockHeadsetConfig(image_period_s=0),
                   world={"seed": 0, "reveal_calibration": False})  # fmt: skip


def make_app(tmp_path: Path) -> tuple[ArmimicApp, SessionLive]:
    live = SessionLive(HIDDEN, tmp_path, clock=lambda: FIXED_T, stepped=True)
    return ArmimicApp(Services(data_dir=tmp_path, live=live, clock=lambda: FIXED_T)), live


async def wait_for(pilot: Pilot[None], condition: Callable[[], bool], what: str,
                   tries: int = 1200) -> None:  # fmt: skip
    for _ in range(tries):
        if condition():
            return
        await pilot.pause(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def text_of(screen: CalibrationScreen, widget: str) -> str:
    return str(screen.query_one(widget, Static).content)


async def test_mock_operator_touch_routine_is_saved_and_used_by_the_live_session(
    tmp_path: Path,
) -> None:
    app, live = make_app(tmp_path)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            await wait_for(pilot, lambda: live.session is not None, "live session")
            assert live.session is not None and live.session.status().calibration is None
            await pilot.press("5")
            await pilot.pause()
            screen = app.screen
            assert isinstance(screen, CalibrationScreen)
            assert "none" in text_of(screen, "#stored")
            await pilot.press("m")
            await wait_for(pilot, lambda: screen.view is not None
                           and screen.view.stage in ("fitted", "failed"), "fit")  # fmt: skip
            view = screen.view
            assert view is not None and view.stage == "fitted", view and view.message
            assert view.result is not None and len(view.result.residuals_mm) == 5
            assert len(view.touches) == 5 and not view.refused
            assert "Fit: residual" in text_of(screen, "#instruction")
            assert calibrations.current(tmp_path, "track_cam") is None  # nothing before Save
            await pilot.press("s")
            await wait_for(pilot, lambda: screen.view is None, "saved")
            await pilot.pause(0.2)
            cal = calibrations.current(tmp_path, "track_cam")
            assert cal is not None and cal.method == "touch" and cal.points == 5
            assert cal.residual_mm == pytest.approx(view.result.residual_mm)
            status = live.session.status()
            assert status.calibration is not None and status.calibration.source == "stored"
            assert status.calibration.residual_mm == pytest.approx(cal.residual_mm)
            assert status.environment_off is None  # the depth collision check is on
            live.tick()  # the fresh session steps on
            await wait_for(pilot, lambda: "live session: touch" in text_of(screen, "#stored"),
                           "stored calibration shown")  # fmt: skip
    finally:
        live.close()


async def test_cancel_stores_nothing_and_resumes_the_session(tmp_path: Path) -> None:
    app, live = make_app(tmp_path)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            await wait_for(pilot, lambda: live.session is not None, "live session")
            first = live.session
            await pilot.press("5", "t")
            screen = app.screen
            assert isinstance(screen, CalibrationScreen)
            await wait_for(pilot, lambda: screen.view is not None
                           and screen.view.stage == "touch", "first ring")  # fmt: skip
            # the mock operator's own X (end of its take) may confirm a ring meanwhile
            assert re.fullmatch(r"Touch point \d of 5 \(ring \d, [a-z ]+\) with your right index "
                                r"fingertip, then press the left trigger",
                                text_of(screen, "#instruction"))  # fmt: skip
            await pilot.press("c")
            await wait_for(pilot, lambda: screen.view is None and live.session is not first,
                           "cancelled")  # fmt: skip
        assert calibrations.list_calibrations(tmp_path) == []
    finally:
        live.close()


def test_a_residual_above_the_limit_is_refused_with_no_save_key(tmp_path: Path) -> None:
    """A fit above MAX_RESIDUAL_MM shows why, and Save is not offered."""
    import numpy as np

    from sessions.calibrate import CalibrationResult

    bad = CalibrationResult("track_cam", "touch", np.eye(4), (30.0,) * 5, 30.0, 5)
    view = RoutineView("touch", "fitted", touch_points(DEFAULT_BOARD), result=bad, refused=True,
                       message=calibrations.refusal(bad.to_file()) or "")  # fmt: skip
    text = str(instruction(view, has_mock=True))
    assert "above the 15 mm limit" in text and "nothing" in text and "s save" not in text


def test_the_diagram_marks_done_and_next_rings() -> None:
    points = touch_points(DEFAULT_BOARD)
    art = board_diagram(points, done=1, next_index=1)
    lines = art.plain.splitlines()
    assert len(lines) == 9 and all(len(line) == 19 for line in lines)
    assert lines[1].strip("│ ░").startswith("1") and lines[1].rstrip("│ ").endswith("2")
    assert "3" in lines[-2] and "4" in lines[-2]  # the bottom rings
    styles = {art.plain[s.start:s.end]: str(s.style) for s in art.spans if s.end - s.start == 1}
    assert styles["1"] == "bold green" and styles["2"] == "bold black on yellow"


def test_calibration_snapshot_mid_routine(tmp_path: Path, snap_compare: Any) -> None:
    """Two rings touched by the mock operator on the stepped world, the third next."""
    app, live = make_app(tmp_path)

    async def mid_routine(pilot: Pilot[None]) -> None:
        await wait_for(pilot, lambda: live.session is not None, "live session")
        await pilot.press("5")
        await pilot.pause()
        screen = pilot.app.screen
        assert isinstance(screen, CalibrationScreen) and screen.calibrator is not None
        run = screen.calibrator.touch()
        run.begin()
        run.ask_mock_operator()
        while len(run.view.touches) < 2:
            run.step()
        screen.run = run
        screen.post_message(CalibrationScreen.Updated(run.view))
        await pilot.pause()
        await pilot.app.workers.wait_for_complete()
        pilot.app.clear_notifications()
        await pilot.pause()

    try:
        assert snap_compare(app, terminal_size=(80, 24), run_before=mid_routine)
    finally:
        live.close()
