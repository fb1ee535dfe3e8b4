"""Live: what the operator's session is doing right now, and the controller's keys."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import ClassVar

from rich.text import Text
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Footer, Header, RichLog

from console.models import LIVE_MODALITIES, LiveEvent, LiveStatus, Severity
from console.services import LiveBackend
from console.widgets.clearance import ClearancePanel
from console.widgets.feasibility import FeasibilityIndicator
from console.widgets.joints import JointPanel
from console.widgets.session_panel import SessionPanel
from console.widgets.status_view import StatusView

#: One jog key press moves the base this much [m] / [rad].
JOG_STEP_M = 0.01
JOG_STEP_RAD = 0.0175


class LiveScreen(Screen[None]):
    """The big feasibility indicator over joints, clearances, session health and the event log."""

    CSS_PATH = "live.tcss"
    JOG = Binding.Group("Jog", compact=True)
    YAW = Binding.Group("Yaw", compact=True)
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("r", "toggle_recording", "Record", tooltip="start / stop recording an episode"),
        Binding("n", "next_solution", "Next IK", tooltip="next arm configuration, same hand pose"),
        # off the footer (it is full at 80 columns): the header names the modality and the key
        Binding("m", "next_modality", "Modality", show=False,
                tooltip="restart the session as robot → teleop → hand (not while recording)"),
        Binding("up", "jog(1, 0, 0)", "Jog base forward (+x, 1 cm)", priority=True, group=JOG),
        Binding("down", "jog(-1, 0, 0)", "Jog base back (-x, 1 cm)", priority=True, group=JOG),
        Binding("left", "jog(0, 1, 0)", "Jog base left (+y, 1 cm)", priority=True, group=JOG),
        Binding("right", "jog(0, -1, 0)", "Jog base right (-y, 1 cm)", priority=True, group=JOG),
        Binding("comma", "jog(0, 0, 1)", "Yaw base left (+1°, about z)", group=YAW),
        Binding("full_stop", "jog(0, 0, -1)", "Yaw base right (-1°, about z)", group=YAW),
    ]

    class StatusUpdated(Message):
        """The session's latest frame; only the newest waiting one is kept."""

        def __init__(self, status: LiveStatus) -> None:
            super().__init__()
            self.status = status

        def can_replace(self, message: Message) -> bool:
            return isinstance(message, LiveScreen.StatusUpdated)

    class EventLogged(Message):
        def __init__(self, event: LiveEvent) -> None:
            super().__init__()
            self.event = event

    class CommandDone(Message):
        """A command finished (or failed); ``text`` says what happened."""

        def __init__(self, text: str, severity: Severity = "information") -> None:
            super().__init__()
            self.text = text
            self.severity = severity

    def __init__(self, live: LiveBackend | None, clock: Callable[[], float] = time.time,
                 hint: str | None = None) -> None:  # fmt: skip
        super().__init__()
        self.live = live
        self.hint = hint
        self.clock = clock
        self.status = LiveStatus(state="connecting")
        self._commands: queue.Queue[tuple[str, tuple[float | str, ...]]] = queue.Queue()
        self._command_lock = threading.Lock()

    def compose(self) -> ComposeResult:
        yield Header()
        yield FeasibilityIndicator(id="indicator")
        with Horizontal(id="panels"):
            with Vertical(id="left"):
                yield JointPanel(id="joints")
                yield ClearancePanel(id="clearance")
            with Vertical(id="right"):
                yield SessionPanel(id="session")
                yield RichLog(id="events", max_lines=500, markup=False, wrap=True, min_width=20)
        yield Footer()

    def _show_modality(self) -> None:
        """The session's modality in the header (``m`` switches it)."""
        if self.live is not None:
            self.sub_title = f"{self.live.modality} modality (m: next) · {self.app.sub_title}"

    def on_mount(self) -> None:
        self._show_modality()
        self.query_one("#joints").border_title = "Joints"
        self.query_one("#clearance").border_title = "Clearance"
        self.query_one("#session").border_title = "Session"
        events = self.query_one("#events", RichLog)
        events.border_title = "Events"
        events.can_focus = False  # arrows jog the base here; the log must not take them
        if self.hint:
            self._log(LiveEvent(self.clock(), self.hint))
        if self.live is None:
            self._log(LiveEvent(self.clock(), "no live session (review mode)", "warning"))
        else:
            self.start_session()

    @work(thread=True, exclusive=True, exit_on_error=False, group="live-start")
    def start_session(self) -> None:
        assert self.live is not None
        try:
            self.live.start(
                lambda s: self.post_message(self.StatusUpdated(s)),
                lambda e: self.post_message(self.EventLogged(e)),
            )
        except Exception as exc:  # any layer's failure becomes a notification, not a crash
            self.post_message(self.CommandDone(f"live session failed to start: {exc}", "error"))
            return
        self.post_message(self.CommandDone("live session started"))

    @work(thread=True, exit_on_error=False, group="live-cmd")
    def drain_commands(self) -> None:
        """Run queued commands one at a time, in the order the keys were pressed."""
        assert self.live is not None
        with self._command_lock:
            while True:
                try:
                    name, args = self._commands.get_nowait()
                except queue.Empty:
                    return
                self._run_one(name, args)

    def _run_one(self, name: str, args: tuple[float | str, ...]) -> None:
        assert self.live is not None
        try:
            result = getattr(self.live, name)(*args)
        except Exception as exc:  # any layer's failure becomes a notification, not a crash
            self.post_message(self.CommandDone(f"{name.replace('_', ' ')}: {exc}", "error"))
            return
        if isinstance(result, str):
            self.post_message(self.CommandDone(result))

    def run_command(self, name: str, *args: float | str) -> None:
        self._commands.put((name, args))
        self.drain_commands()

    def action_toggle_recording(self) -> None:
        if self._require_live():
            self.run_command("stop_recording" if self.status.recording else "start_recording")

    def action_next_solution(self) -> None:
        if self._require_live():
            self.run_command("next_solution")

    def action_next_modality(self) -> None:
        if not self._require_live():
            return
        assert self.live is not None  # it refuses while recording: that becomes a notification
        modes, now = LIVE_MODALITIES, self.live.modality
        after = modes[(modes.index(now) + 1) % len(modes)] if now in modes else modes[0]
        self.run_command("set_modality", after)

    def action_jog(self, x: int, y: int, yaw: int) -> None:
        if self._require_live():
            self.run_command("jog_base", x * JOG_STEP_M, y * JOG_STEP_M, yaw * JOG_STEP_RAD)

    def _require_live(self) -> bool:
        if self.live is None:
            self.notify("no live session: start armimic-console with devices", severity="warning")
        return self.live is not None

    @on(StatusUpdated)
    def show_status(self, message: StatusUpdated) -> None:
        self.status = message.status
        for view in self.query(StatusView):
            view.status = message.status

    @on(EventLogged)
    def show_event(self, message: EventLogged) -> None:
        self._log(message.event)
        if message.event.severity != "information":
            self.notify(message.event.text, severity=message.event.severity)

    @on(CommandDone)
    def show_result(self, message: CommandDone) -> None:
        self._show_modality()
        self._log(LiveEvent(self.clock(), message.text, message.severity))
        self.notify(message.text, severity=message.severity)

    def _log(self, event: LiveEvent) -> None:
        stamp = time.strftime("%H:%M:%S", time.localtime(event.t_s))
        style = {"error": "red", "warning": "yellow"}.get(event.severity, "")
        self.query_one(RichLog).write(Text(f"{stamp} {event.text}", style=style))
