"""`armimic-console`: the operator's Textual console over the library layers.

The app is the one coordinator: it owns the services (handed to its constructor, so tests build it
over the mock backends) and switches between the Live, Episodes, Training, Deploy and
Calibration screens.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterable, Sequence
from typing import ClassVar

from textual import on
from textual.app import App, SystemCommand
from textual.binding import Binding, BindingType
from textual.notifications import Notification, Notify
from textual.screen import Screen

from console.screens.calibration import CalibrationScreen
from console.screens.deploy import DeployScreen
from console.screens.episodes import EpisodesScreen
from console.screens.help import HelpScreen, key_help
from console.screens.live import LiveScreen
from console.screens.training import TrainingScreen
from console.services import Services


class ArmimicApp(App[None]):
    """Live collection, episode review, training and deployment, by keyboard."""

    TITLE = "ARMimic"
    CSS_PATH = "app.tcss"
    #: The screens' keys are 1-5 (or F1-F5); the footer shows 1-4 as one group to leave room
    #: for each screen's own keys at 80 columns. `?` lists every key of the current screen.
    SCREENS_GROUP = Binding.Group("Screen", compact=True)
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("1,f1", "switch_mode('live')", "Live screen", group=SCREENS_GROUP),
        Binding("2,f2", "switch_mode('episodes')", "Episodes screen", group=SCREENS_GROUP),
        Binding("3,f3", "switch_mode('training')", "Training screen", group=SCREENS_GROUP),
        Binding("4,f4", "switch_mode('deploy')", "Deploy screen", group=SCREENS_GROUP),
        # not in the footer: "12345" would push Quit off the Live screen's at 80 columns
        Binding("5,f5", "switch_mode('calibration')", "Calibration screen", show=False),
        Binding("question_mark", "help", "Help"),
        Binding("q", "quit", "Quit"),
    ]

    def __init__(self, services: Services) -> None:
        super().__init__()
        self.services = services
        #: toasts on screen by (message, title, severity), with how often each was raised
        self._repeats: dict[tuple[str, str, str], tuple[Notification, int]] = {}
        self.sub_title = services.hal_source
        hint = None
        if services.preview is not None:
            hint = f"3D preview {services.preview.url} (over SSH: {services.preview.forward})"
        self.add_mode("live", lambda: LiveScreen(services.live, services.clock, hint))
        self.add_mode("episodes", lambda: EpisodesScreen(services))
        self.add_mode("training", lambda: TrainingScreen(services))
        self.add_mode("deploy", lambda: DeployScreen(services))
        self.add_mode("calibration", lambda: calibration_screen(services))

    def on_mount(self) -> None:
        self.switch_mode("live")

    @on(Notify)
    def fold_repeats(self, event: Notify) -> None:
        """A toast identical to one still shown replaces it with a count ("headset stale ×3"),
        so repeated warnings do not pile up over the panels. Runs before textual adds the toast."""
        new = event.notification
        key = (new.message, new.title, new.severity)
        shown = {n.identity for n in self._notifications}  # iterating drops expired toasts
        self._repeats = {k: v for k, v in self._repeats.items() if v[0].identity in shown}
        count = 1
        if key in self._repeats:
            previous, count = self._repeats[key]
            self._unnotify(previous, refresh=False)
            count += 1
            new.message = f"{new.message} ×{count}"
        self._repeats[key] = (new, count)

    def get_system_commands(self, screen: Screen[object]) -> Iterable[SystemCommand]:
        """Textual's commands, with its key panel replaced by the help screen."""
        for command in super().get_system_commands(screen):
            if command.title != "Keys":
                yield command
        yield SystemCommand("Keys", "Every key of this screen, with what it does", self.action_help)

    def action_help(self) -> None:
        if not isinstance(self.screen, HelpScreen):
            title = f"Keys of {self.current_mode.capitalize()}"
            self.push_screen(HelpScreen(title, key_help(self.screen)))


def calibration_screen(services: Services) -> CalibrationScreen:
    """The Calibration screen; its routines need the console's own live session."""
    from console.calibration_backend import Calibrator
    from console.live_backend import SessionLive

    live = services.live
    calibrator = Calibrator(live) if isinstance(live, SessionLive) else None
    return CalibrationScreen(services, calibrator, services.clock)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="armimic-console",
        description="ARMimic operator console. With no --hal config it runs on the mock world.",
    )
    parser.add_argument("--hal", default=None, help="HAL config (TOML); default: the mock world")
    parser.add_argument("--data-dir", default=None, help="data folder (default $ARMIMIC_DATA_DIR)")
    parser.add_argument("--no-live", action="store_true", help="review only: no live session")
    parser.add_argument("--preview", action="store_true", help="serve a meshcat 3D preview")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    from console.services import build_services

    args = parse_args(argv)
    if args.data_dir:
        os.environ["ARMIMIC_DATA_DIR"] = args.data_dir
    try:
        services = build_services(args.hal, live=not args.no_live, preview=args.preview)
    except (ValueError, ImportError, OSError) as exc:
        print(f"armimic-console: error: {exc}", file=sys.stderr)
        return 2
    try:
        ArmimicApp(services).run()
    finally:
        services.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
