"""Deploy: run a checkpoint on the mock robot (dry run), then, confirmed, on the real UR3e."""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Footer, Header, Label, ListItem, ListView, Static

from console.models import Severity
from console.runs import RunInfo, list_runs
from console.screens.confirm import ConfirmModal
from console.services import Services
from learning.deploy.runner import Deployment, DeployRequest, DeployTick

ROBOTS = ("mock", "ur")


class DeployScreen(Screen[None]):
    """Checkpoint list, robot choice, dry run / arm, STOP (space) and live telemetry."""

    CSS_PATH = "deploy.tcss"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("space", "stop", "STOP", priority=True),
        Binding("d", "dry_run", "Dry run", tooltip="run the checkpoint on the mock robot"),
        Binding("a", "arm", "Arm", tooltip="run it on the chosen robot, after a confirmation"),
        Binding("o", "robot", "Robot", tooltip="choose the robot: mock / UR"),
        Binding("r", "refresh", "Refresh checkpoints", show=False),
    ]

    class Telemetry(Message):
        """One control tick; only the newest waiting one is kept (25 Hz)."""

        def __init__(self, telemetry: DeployTick) -> None:
            super().__init__()
            self.telemetry = telemetry

        def can_replace(self, message: Message) -> bool:
            return isinstance(message, DeployScreen.Telemetry)

    class Ended(Message):
        def __init__(self, request: DeployRequest, text: str, ok: bool) -> None:
            super().__init__()
            self.request = request
            self.text = text
            self.ok = ok

    class RunsListed(Message):
        def __init__(self, runs: list[RunInfo]) -> None:
            super().__init__()
            self.runs = runs

    def __init__(self, services: Services) -> None:
        super().__init__()
        self.services = services
        self.robot = "mock"
        self.runs: list[RunInfo] = []
        self.runner: Deployment | None = None
        self.dry_run_passed: set[str] = set()
        self.last: DeployTick | None = None

    def compose(self) -> ComposeResult:
        yield Header()
        with Horizontal(id="top"):
            yield ListView(id="checkpoints")
            with Vertical(id="side"):
                yield Label("", id="robot")
                yield Label("idle", id="state")
                yield Static("", id="telemetry")
        yield Label("space = STOP at any time · d dry run on mock · a arm the real robot",
                    id="help")  # fmt: skip
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#checkpoints").border_title = "Checkpoints"
        self.query_one("#telemetry").border_title = "Telemetry"
        self.show_robot()
        self.query_one("#checkpoints").focus()
        self.action_refresh()

    # ---- workers ---------------------------------------------------------------------------
    @work(thread=True, exclusive=True, exit_on_error=False, group="deploy-runs")
    def action_refresh(self) -> None:
        try:
            runs = [r for r in list_runs(self.services.data_dir) if r.checkpoint]
        except OSError as exc:
            self.app.call_from_thread(self.notify, f"runs: {exc}", severity="error")
            return
        self.post_message(self.RunsListed(runs))

    @work(thread=True, exclusive=True, exit_on_error=False, group="deploy")
    def deploy(self, request: DeployRequest) -> None:
        assert self.runner is not None
        try:
            outcome = self.runner.run()
        except Exception as exc:  # device lost, bad checkpoint, safety: the cause, not a crash
            self.post_message(self.Ended(request, f"deploy failed: {exc}", ok=False))
            return
        self.post_message(self.Ended(request, outcome.text, ok=outcome.clean))

    # ---- actions ---------------------------------------------------------------------------
    def selected(self) -> RunInfo | None:
        index = self.query_one("#checkpoints", ListView).index
        if index is None or not 0 <= index < len(self.runs):
            self.notify("no checkpoint selected (train one in Training)", severity="warning")
            return None
        return self.runs[index]

    def start(self, robot: str) -> None:
        run = self.selected()
        if run is None:
            return
        if self.runner is not None:
            self.notify("a deployment is running: space stops it", severity="warning")
            return
        request = DeployRequest(run.path, robot, self.services.hal_path, duration_s=30.0)
        self.runner = self.services.deploy_runner(
            request, lambda t: self.post_message(self.Telemetry(t))
        )
        self.query_one("#state", Label).update(Text(f"RUNNING on {robot}", style="bold red"))
        self.deploy(request)

    def action_dry_run(self) -> None:
        self.start("mock")

    def action_arm(self) -> None:
        if self.robot == "mock":
            self.notify("robot is mock: press o to choose the UR, or d for a dry run")
            return
        run = self.selected()
        if run is None:
            return
        if run.name not in self.dry_run_passed:
            self.notify(f"dry-run {run.name} on the mock robot first (d)", severity="warning")
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self.start("ur")

        question = f"ARM the real UR3e with {run.name}? It will move. Space stops it."
        self.app.push_screen(ConfirmModal(question, "Arm"), answer)

    def action_stop(self) -> None:
        if self.runner is None:
            self.notify("nothing is running")
            return
        self.runner.stop()
        self.query_one("#state", Label).update(Text("STOP requested", style="bold yellow"))

    def action_robot(self) -> None:
        self.robot = ROBOTS[(ROBOTS.index(self.robot) + 1) % len(ROBOTS)]
        self.show_robot()

    def show_robot(self) -> None:
        self.query_one("#robot", Label).update(f"robot: {self.robot}  (o changes)")

    # ---- handlers --------------------------------------------------------------------------
    @on(RunsListed)
    def runs_listed(self, message: RunsListed) -> None:
        self.runs = message.runs
        view = self.query_one("#checkpoints", ListView)
        view.clear()
        view.extend(ListItem(Label(r.line)) for r in self.runs)
        if self.runs:
            view.index = 0
        else:
            view.append(ListItem(Label("no checkpoints yet: train one in Training (3)")))

    @on(Telemetry)
    def telemetry(self, message: Telemetry) -> None:
        t = self.last = message.telemetry
        q = " ".join(f"{v:+.2f}" for v in t.q) if t.q else "holding"
        lines = [
            f"tick {t.tick}  t {t.t_s:5.1f} s  period {t.period_ms or 0:5.1f} ms",
            f"q {q}",
            f"gripper {'—' if t.gripper is None else f'{t.gripper:.2f}'}",
            f"safety refusals {t.refusals}" + (f": {t.last_refusal}" if t.last_refusal else ""),
            f"task success {'—' if t.success is None else t.success}",
        ]
        self.query_one("#telemetry", Static).update("\n".join(lines))

    @on(Ended)
    def ended(self, message: Ended) -> None:
        self.runner = None
        r = message.request
        if message.ok and r.robot == "mock":
            self.dry_run_passed.add(r.checkpoint.name)
        severity: Severity = "information" if message.ok else "error"
        if not message.ok and r.robot == "mock":
            message.text += " — dry run not passed"
        self.notify(f"{r.checkpoint.name} on {r.robot}: {message.text}", severity=severity)
        what = "dry run" if r.robot == "mock" else f"run on {r.robot}"
        verdict = ("passed" if r.robot == "mock" else "ended") if message.ok else "stopped"
        self.query_one("#state", Label).update(f"idle — last {what} {verdict}")

    def on_unmount(self) -> None:
        if self.runner is not None:
            self.runner.stop()
