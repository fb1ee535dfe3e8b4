"""Training: process chosen episodes into a dataset, then train ACT in a child process."""

from __future__ import annotations

import time
from typing import ClassVar

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Footer, Header, Input, Label, ListItem, ListView, ProgressBar
from textual_plotext import PlotextPlot

from console.jobs import ChildJob, parse_progress, training_threads
from console.models import Severity, TrainingProgress
from console.runs import RunInfo, list_runs
from console.services import Services

PRESETS = ("cpu", "paper")


def eta_text(seconds: float | None) -> str:
    if seconds is None:
        return "—"
    minutes, s = divmod(int(seconds), 60)
    return f"{minutes}m{s:02d}s" if minutes else f"{s}s"


class TrainingScreen(Screen[None]):
    """Pick episodes, a preset and a step count; watch progress and loss; cancel; list runs."""

    CSS_PATH = "training.tcss"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("l", "launch", "Launch"),
        Binding("x", "cancel", "Cancel"),
        Binding("p", "preset", "Preset"),
        Binding("e", "focus_field('#episodes')", "Edit the episode choice", show=False),
        Binding("n", "focus_field('#steps')", "Edit the step count", show=False),
        Binding("r", "refresh_runs", "Runs"),
        Binding("escape", "focus_field('#runs')", "Back", show=False),
    ]

    class Progress(Message):
        def __init__(self, progress: TrainingProgress) -> None:
            super().__init__()
            self.progress = progress

    class Phase(Message):
        def __init__(self, text: str) -> None:
            super().__init__()
            self.text = text

    class Finished(Message):
        def __init__(self, text: str, severity: Severity = "information") -> None:
            super().__init__()
            self.text = text
            self.severity = severity

    class RunsListed(Message):
        def __init__(self, runs: list[RunInfo]) -> None:
            super().__init__()
            self.runs = runs

    def __init__(self, services: Services) -> None:
        super().__init__()
        self.services = services
        self.preset = PRESETS[0]
        self.job: ChildJob | None = None
        self.cancelled = False
        self.steps: list[int] = []
        self.losses: list[float] = []
        self.last: TrainingProgress | None = None

    def compose(self) -> ComposeResult:
        yield Header()
        with Horizontal(id="form"):
            yield Label("episodes", classes="key")
            yield Input(placeholder="all not failed (or label=success, ids…)", id="episodes")
            yield Label(f"preset {self.preset}", id="preset")
            yield Label("steps", classes="key")
            yield Input("200", id="steps", type="integer")
        yield Label("idle — l launches processing + training", id="phase")
        yield ProgressBar(id="progress", show_eta=False)
        with Horizontal(id="body"):
            yield PlotextPlot(id="loss")
            yield ListView(id="runs")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#runs").border_title = "Runs"
        plot = self.query_one(PlotextPlot)
        plot.plt.title("loss")
        plot.plt.xlabel("step")
        self.query_one("#runs").focus()
        self.action_refresh_runs()

    def on_screen_resume(self) -> None:
        marked = sorted(self.services.selected_episodes)
        if marked:
            self.query_one("#episodes", Input).value = ",".join(marked)

    # ---- workers ---------------------------------------------------------------------------
    @work(thread=True, exclusive=True, exit_on_error=False, group="training")
    def run_pipeline(self, query: str, preset: str, steps: int) -> None:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(self.services.clock()))
        dataset, run = f"ds-{stamp}", f"run-{stamp}"
        data = ["--data-dir", str(self.services.data_dir)]
        process = ["process", "--out", dataset, "--json", *data]
        if query:
            process += ["--episodes", query]
        self.post_message(self.Phase(f"processing episodes into {dataset}…"))
        if not self._run_job(process, f"processing {dataset}"):
            return
        self.post_message(self.Phase(f"training {run} ({preset}, {steps} steps)…"))
        every = str(max(1, steps // 100))
        train = ["train", "--dataset", dataset, "--out", run, "--preset", preset,
                 "--steps", str(steps), "--log-every", every,
                 "--threads", str(training_threads()), "--json", *data]  # fmt: skip
        if self._run_job(train, f"training {run}"):
            self.post_message(self.Finished(f"training {run} finished"))

    def _run_job(self, args: list[str], what: str) -> bool:
        job = ChildJob([*self.services.cli, *args])
        try:
            job.start()
        except OSError as exc:
            self.post_message(self.Finished(f"{what}: could not start: {exc}", "error"))
            return False
        self.job = job
        for line in job.lines():
            progress = parse_progress(line)
            if progress is not None:
                self.post_message(self.Progress(progress))
        rc = job.wait()
        if rc == 0:
            return True
        if self.cancelled:
            self.post_message(self.Finished(f"{what} cancelled", "warning"))
        else:
            self.post_message(self.Finished(f"{what} failed: {job.failure(rc)}", "error"))
        return False

    @work(thread=True, exclusive=True, exit_on_error=False, group="runs")
    def action_refresh_runs(self) -> None:
        try:
            self.post_message(self.RunsListed(list_runs(self.services.data_dir)))
        except OSError as exc:
            self.post_message(self.Finished(f"runs: {exc}", "error"))

    # ---- actions ---------------------------------------------------------------------------
    def action_launch(self) -> None:
        if self.job is not None and self.job.running:
            self.notify("a job is already running (x cancels it)", severity="warning")
            return
        raw = self.query_one("#steps", Input).value.strip()
        if not raw.isdigit() or int(raw) < 1:
            self.notify(f"steps must be a whole number >= 1, got {raw!r}", severity="error")
            return
        self.cancelled = False
        self.steps, self.losses, self.last = [], [], None
        self.query_one(ProgressBar).update(total=int(raw), progress=0)
        self.run_pipeline(self.query_one("#episodes", Input).value.strip(), self.preset, int(raw))

    def action_cancel(self) -> None:
        if self.job is None or not self.job.running:
            self.notify("nothing to cancel", severity="warning")
            return
        self.cancelled = True
        self.job.cancel()

    def action_preset(self) -> None:
        self.preset = PRESETS[(PRESETS.index(self.preset) + 1) % len(PRESETS)]
        self.query_one("#preset", Label).update(f"preset {self.preset}")

    def action_focus_field(self, selector: str) -> None:
        self.query_one(selector).focus()

    # ---- handlers --------------------------------------------------------------------------
    @on(Input.Submitted)
    def input_done(self) -> None:
        self.action_focus_field("#runs")

    @on(Phase)
    def phase(self, message: Phase) -> None:
        self.query_one("#phase", Label).update(message.text)

    @on(Progress)
    def progress(self, message: Progress) -> None:
        p = self.last = message.progress
        bar = self.query_one(ProgressBar)
        bar.update(total=p.total_steps or bar.total, progress=p.step)
        loss = "—" if p.loss is None else f"{p.loss:.4f}"
        self.query_one("#phase", Label).update(
            f"step {p.step}/{p.total_steps}  loss {loss}  ETA {eta_text(p.eta_s)}"
        )
        if p.loss is not None:
            self.steps.append(p.step)
            self.losses.append(p.loss)
            plot = self.query_one(PlotextPlot)
            plot.plt.clear_data()
            plot.plt.plot(self.steps, self.losses, marker="braille")
            plot.refresh()

    @on(Finished)
    def finished(self, message: Finished) -> None:
        self.notify(message.text, severity=message.severity)
        self.query_one("#phase", Label).update(message.text)
        self.action_refresh_runs()

    @on(RunsListed)
    def runs_listed(self, message: RunsListed) -> None:
        view = self.query_one("#runs", ListView)
        view.clear()
        view.extend(ListItem(Label(r.line)) for r in message.runs)
        if not message.runs:
            view.append(ListItem(Label("no runs yet")))

    def on_unmount(self) -> None:
        if self.job is not None:
            self.job.cancel()
