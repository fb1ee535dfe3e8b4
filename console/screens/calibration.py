"""Calibration: the stored calibrations, the live camera source, and the camera routines.

The camera touch routine step by step (which ring is next, on a drawing of the printed sheet;
each touch's residual as it comes; the fit with per-point residuals, then Save / Redo /
Cancel) and the board method (one key). A routine pauses the live session; nothing is stored
until Save, after which a fresh live session takes the new calibration
(``console.calibration_backend``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import ClassVar

from rich.text import Text
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Footer, Header, Static

from console.calibration_backend import (
    BOARD_VIEWS,
    BoardRun,
    Calibrator,
    LiveSource,
    RoutineView,
    StoredRow,
    TouchRun,
    stored_rows,
)
from console.services import Services
from core.board import DEFAULT_BOARD, BoardSpec, TouchPoint, texture_origin_m
from core.rigid_fit import CalibrationError
from sessions import calibrations

#: The drawing of the sheet: columns x rows inside its frame (a cell is about twice as tall as
#: it is wide: the 200 x 260 mm sheet is drawn 17 x 7 to fit 80 x 24 with the rest).
DIAGRAM_COLS, DIAGRAM_ROWS = 17, 7
#: How often the stored calibrations and the live source are read again [s].
REFRESH_S = 1.0

IDLE_TEXT = (
    "t  touch routine: the board lies on the table in the camera's view; you touch its 5 "
    "numbered rings with your right index fingertip, pressing the left controller's trigger "
    "(or X) on each.\n"
    "b  board method: the board seen by the camera and by the headset's own camera.\n"
    "A routine pauses the live session; nothing is stored until you press s (save)."
)


def board_diagram(points: Sequence[TouchPoint], done: int, next_index: int | None,
                  spec: BoardSpec = DEFAULT_BOARD) -> Text:  # fmt: skip
    """The printed sheet seen from above, its rings at their places: done ones green, the next
    one highlighted, the others dim; the chessboard shaded."""
    x0, y0 = texture_origin_m(spec)
    w_m, h_m = spec.size_m

    def cell(x: float, y: float) -> tuple[int, int]:
        col = round((x - x0) / w_m * (DIAGRAM_COLS - 1))
        row = round((y - y0) / h_m * (DIAGRAM_ROWS - 1))
        return min(max(row, 0), DIAGRAM_ROWS - 1), min(max(col, 0), DIAGRAM_COLS - 1)

    grid = [[" "] * DIAGRAM_COLS for _ in range(DIAGRAM_ROWS)]
    (r0, c0), (r1, c1) = cell(0.0, 0.0), cell(spec.squares_x * spec.square_m,
                                              spec.squares_y * spec.square_m)  # fmt: skip
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            grid[r][c] = "░"
    styles: dict[tuple[int, int], str] = {}
    for i, p in enumerate(points):
        rc = cell(float(p.p_board[0]), float(p.p_board[1]))
        grid[rc[0]][rc[1]] = p.name[-1]
        styles[rc] = ("bold green" if i < done else
                      "bold black on yellow" if i == next_index else "dim")  # fmt: skip
    out = Text("┌" + "─" * DIAGRAM_COLS + "┐\n")
    for r, row in enumerate(grid):
        out.append("│")
        for c, ch in enumerate(row):
            out.append(ch, style=styles.get((r, c), "dim" if ch == "░" else ""))
        out.append("│\n")
    out.append("└" + "─" * DIAGRAM_COLS + "┘")
    return out


def instruction(view: RoutineView | None, has_mock: bool) -> Text:
    """The big line: what to do now."""
    if view is None:
        mock = "  m  the mock operator does the touch routine." if has_mock else ""
        return Text("Press t to calibrate the camera by touch, b by the board." + mock,
                    style="bold")  # fmt: skip
    nxt = view.next_point
    if view.stage == "camera":
        return Text("Looking for the board in the external camera…", style="bold")
    if nxt is not None:
        n = len(view.touches) + 1
        who = "The mock operator touches" if view.mock else "Touch"
        tail = "" if view.mock else " with your right index fingertip, then press the left trigger"
        return Text(f"{who} point {n} of {len(view.points)} ({nxt.label}){tail}",
                    style="bold reverse")  # fmt: skip
    if view.stage == "looking":
        return Text(f"Look at the board from 40-50 cm, moving your head a little between looks: "
                    f"view {view.views} of {BOARD_VIEWS}", style="bold reverse")  # fmt: skip
    if view.stage == "fitted" and view.result is not None and not view.refused:
        return Text(f"Fit: residual {view.result.residual_mm:.1f} mm over {view.result.points} "
                    "points.  s save  r redo  c cancel", style="bold green")  # fmt: skip
    return Text(f"{view.message}\nr redo  c cancel (nothing is stored)", style="bold red")


def touch_lines(view: RoutineView) -> Text:
    """Each ring with its touch's residual as it came, or after the fit its fit residual."""
    out = Text()
    fitted = view.result.residuals_mm if view.result is not None and view.method == "touch" else ()
    for i, p in enumerate(view.points):
        out.append(f"{p.label:22}")
        if i < len(fitted):
            out.append(f"✓ {fitted[i]:5.1f} mm\n", style="green")
        elif i < len(view.touches):
            check = view.touches[i].check_mm
            out.append("✓" + ("" if check is None else f" {check:5.1f} mm") + "\n", style="green")
        elif i == len(view.touches) and view.stage == "touch":
            out.append("← next\n", style="bold yellow")
        else:
            out.append("\n")
    if view.method == "board":
        out.append(f"headset views of the board: {view.views} of {BOARD_VIEWS}\n")
    if view.result is not None:
        limit = calibrations.MAX_RESIDUAL_MM[view.result.kind]
        style = "bold red" if view.refused else "bold green"
        out.append(f"residual {view.result.residual_mm:.1f} mm (limit {limit:.0f} mm)",
                   style=style)  # fmt: skip
    return out


def stored_text(rows: Sequence[StoredRow], source: LiveSource | None) -> Text:
    """One line per kind (problems in red), then the live session's camera source: green when
    measured, yellow when the simulated world's own, red when there is none or it drifted."""
    out = Text()
    for row in rows:
        out.append(row.text() + "\n", style="red" if row.problems else "")
        for problem in row.problems:
            out.append(f"  {problem}\n", style="bold red")
    if source is None:
        out.append("live session: none (review mode)", style="yellow")
        return out
    style = "green" if source.source in ("stored", "board", "config") else "yellow"
    if source.source is None or source.drift is not None:
        style = "bold red"
    out.append(f"live session: {source.text.removeprefix('calibration: ')}", style=style)
    return out


class CalibrationScreen(Screen[None]):
    """Stored calibrations and the live source over the routine in progress (module docstring)."""

    CSS_PATH = "calibration.tcss"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("t", "touch", "Touch", tooltip="camera touch routine: you touch the rings"),
        Binding("m", "mock_touch", "Mock touch",
                tooltip="the mock operator does the touch routine"),
        Binding("b", "board", "Board", tooltip="camera board method, with headset images"),
        Binding("backspace", "undo", "Undo touch", tooltip="touch the last ring again"),
        Binding("f", "fit_now", "Fit now", tooltip="fit the rings touched so far, 4 or more"),
        Binding("s", "save", "Save", tooltip="store the fit as the current calibration"),
        Binding("r", "redo", "Redo", tooltip="run the same routine again"),
        Binding("c,escape", "cancel", "Cancel", tooltip="stop; nothing is stored"),
    ]

    class Updated(Message):
        """A routine's new view (from its worker)."""

        def __init__(self, view: RoutineView) -> None:
            super().__init__()
            self.view = view

    class Done(Message):
        """A command finished or failed; ``text`` says what happened."""

        def __init__(self, text: str, error: bool = False) -> None:
            super().__init__()
            self.text = text
            self.error = error

    def __init__(self, services: Services, calibrator: Calibrator | None,
                 clock: Callable[[], float] = time.time) -> None:  # fmt: skip
        super().__init__()
        self.services = services
        self.calibrator = calibrator
        self.clock = clock
        self.run: TouchRun | BoardRun | None = None
        self.view: RoutineView | None = None
        self._stop = threading.Event()

    def compose(self) -> ComposeResult:
        yield Header()
        yield Static(id="stored")
        with Vertical(id="routine"):
            yield Static(id="instruction")
            with Horizontal(id="work"):
                yield Static(id="diagram")
                yield Static(id="touches")
            yield Static(id="message")
        yield Footer()

    def on_mount(self) -> None:
        camera = "camera" if self.calibrator is None else self.calibrator.camera
        self.query_one("#stored").border_title = f"Calibrations of camera {camera!r}"
        self.query_one("#routine").border_title = "Camera routine"
        self.show_view(self.view)
        self.refresh_stored()
        self.set_interval(REFRESH_S, self.refresh_stored)

    # ---- what is stored and used -----------------------------------------------------------
    @work(thread=True, exclusive=True, exit_on_error=False, group="calibration-stored")
    def refresh_stored(self) -> None:
        root = self.services.data_dir
        rows = stored_rows(root, "camera" if self.calibrator is None else self.calibrator.camera,
                           self.clock())  # fmt: skip
        source = None if self.calibrator is None else self.calibrator.source()
        self.app.call_from_thread(self._show_stored, rows, source)

    def _show_stored(self, rows: tuple[StoredRow, ...], source: LiveSource | None) -> None:
        self.query_one("#stored", Static).update(stored_text(rows, source))

    # ---- the routine -----------------------------------------------------------------------
    def show_view(self, view: RoutineView | None) -> None:
        has_mock = self.calibrator is not None and self.calibrator.has_mock_operator
        self.query_one("#instruction", Static).update(instruction(view, has_mock))
        diagram = self.query_one("#diagram", Static)
        touches = self.query_one("#touches", Static)
        message = self.query_one("#message", Static)
        if view is None:
            diagram.update(board_diagram([], 0, None))
            touches.update(Text(IDLE_TEXT))
            message.update("")
        else:
            nxt = len(view.touches) if view.next_point is not None else None
            diagram.update(board_diagram(view.points, len(view.touches), nxt))
            touches.update(touch_lines(view))
            message.update(Text(view.message, style="bold red" if view.refused else "italic"))
        self.refresh_bindings()

    @on(Updated)
    def on_updated(self, message: Updated) -> None:
        if self.run is None:  # cancelled or saved meanwhile
            return
        self.view = message.view
        self.show_view(message.view)

    @on(Done)
    def on_done(self, message: Done) -> None:
        self.notify(message.text, severity="error" if message.error else "information")
        self.refresh_stored()

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        """Only the keys that apply now are shown (and work)."""
        stage = None if self.view is None else self.view.stage
        running = stage in ("camera", "touch", "looking")
        mock = self.calibrator is not None and self.calibrator.has_mock_operator
        match action:
            case "touch" | "board":
                return stage is None
            case "mock_touch":
                return mock and (stage is None or (stage == "touch" and not self.view_mock))
            case "undo" | "fit_now":
                return stage == "touch" and bool(self.view and self.view.touches)
            case "save":
                return stage == "fitted" and self.view is not None and not self.view.refused
            case "redo":
                return stage in ("fitted", "failed")
            case "cancel":
                return running or stage in ("fitted", "failed")
        return True

    @property
    def view_mock(self) -> bool:
        return self.view is not None and self.view.mock

    def _require(self) -> Calibrator | None:
        if self.calibrator is None:
            self.notify("no live session here: start armimic-console with the devices",
                        severity="warning")  # fmt: skip
        return self.calibrator

    def action_touch(self) -> None:
        if self._require() is not None:
            self.start_routine("touch", mock=False)

    def action_mock_touch(self) -> None:
        if self.view is not None and isinstance(self.run, TouchRun):
            self.ask_mock(self.run)
        elif self._require() is not None:
            self.start_routine("touch", mock=True)

    def action_board(self) -> None:
        if self._require() is not None:
            self.start_routine("board", mock=False)

    def action_redo(self) -> None:
        self._stop.set()
        if self.view is not None:
            self.start_routine(self.view.method, mock=self.view.mock)

    def action_undo(self) -> None:
        if isinstance(self.run, TouchRun):
            self.on_updated(self.Updated(self.run.undo()))

    def action_fit_now(self) -> None:
        if isinstance(self.run, TouchRun):
            self._stop.set()
            self.on_updated(self.Updated(self.run.finish_early()))

    def action_save(self) -> None:
        if self.run is not None:
            self.save(self.run)

    def action_cancel(self) -> None:
        self._stop.set()
        self.end_routine()

    @work(thread=True, exclusive=True, exit_on_error=False, group="calibration-ask")
    def ask_mock(self, run: TouchRun) -> None:
        try:
            self.post_message(self.Updated(run.ask_mock_operator()))
        except CalibrationError as exc:
            self.post_message(self.Done(str(exc), error=True))

    @work(thread=True, exclusive=True, exit_on_error=False, group="calibration-run")
    def start_routine(self, method: str, mock: bool) -> None:
        """Pause the live session and run a routine until it ends or is cancelled."""
        assert self.calibrator is not None
        self._stop = stop = threading.Event()
        try:
            run = self.calibrator.touch() if method == "touch" else self.calibrator.board()
        except (CalibrationError, RuntimeError) as exc:
            self.post_message(self.Done(f"calibration: {exc}", error=True))
            return
        self.run = run
        post = lambda v: self.post_message(self.Updated(v))  # noqa: E731
        post(run.view)
        if isinstance(run, BoardRun):
            post(run.run(post, stop.is_set))
            return
        try:
            post(run.begin())
        except CalibrationError as exc:  # the board not in the camera's view
            post(run.fail(f"{exc}: nothing stored"))
            return
        if mock:
            post(run.ask_mock_operator())
        while not stop.is_set() and run.view.stage == "touch":
            view = run.step()
            if view is not None:
                post(view)

    @work(thread=True, exclusive=True, exit_on_error=False, group="calibration-end")
    def save(self, run: TouchRun | BoardRun) -> None:
        assert self.calibrator is not None
        try:
            path = self.calibrator.save(run)
        except CalibrationError as exc:
            self.post_message(self.Done(str(exc), error=True))
            return
        self.run = None
        self.app.call_from_thread(self._cleared)
        self.post_message(self.Done(f"stored {path.name}; the live session uses it"))

    @work(thread=True, exclusive=True, exit_on_error=False, group="calibration-end")
    def end_routine(self) -> None:
        if self.run is None or self.calibrator is None:
            return
        self.calibrator.cancel()
        self.run = None
        self.app.call_from_thread(self._cleared)
        self.post_message(self.Done("calibration cancelled: nothing stored"))

    def _cleared(self) -> None:
        self.view = None
        self.show_view(None)
