"""HelpScreen (`?`): every key of the screen underneath, one line per action, with what it does."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import PurePath
from typing import ClassVar

from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen, Screen
from textual.widgets import DataTable, Label


@dataclass(frozen=True)
class KeyHelp:
    """One action: the keys that run it (as the footer shows them) and what it does."""

    keys: str
    description: str


#: (key, action) of the bindings every textual screen and app has (focus, copy, ctrl+q): listed
#: after the console's own.
TEXTUAL_DEFAULTS = frozenset(
    (key, b.action)
    for b in (*Screen.BINDINGS, *App.BINDINGS)
    if isinstance(b, Binding)
    for key in b.key.split(",")
)


def key_help(screen: Screen[object]) -> list[KeyHelp]:
    """The bindings of ``screen``, then of the app, then textual's defaults, shown in the footer
    or not, one entry per action (keys sharing an action are listed together, the console's key
    first); the focused widget's own keys are left out. Keys a screen offers only at some
    stage (its ``check_action`` hides them now, e.g. Calibration's Save) are listed too."""
    app = screen.app
    mine = [(b, node) for node, b, _enabled, _tip in screen.active_bindings.values()
            if node in (screen, app) and not b.system]  # fmt: skip
    listed = {b.action for b, _node in mine}
    mine += [(b, screen) for b in Binding.make_bindings(type(screen).BINDINGS)
             if b.action not in listed and not b.system]  # fmt: skip
    mine.sort(key=lambda bn: ((bn[0].key, bn[0].action) in TEXTUAL_DEFAULTS, bn[1] is app))
    by_action: dict[str, tuple[list[str], str]] = {}
    for binding, _node in mine:
        tip = f" ({binding.tooltip})" if binding.tooltip else ""
        text = binding.description + tip
        keys, _ = by_action.setdefault(binding.action, ([], text))
        shown = app.get_key_display(binding)
        if shown not in keys:
            keys.append(shown)
    return [KeyHelp(" ".join(keys), text) for keys, text in by_action.values()]


class HelpScreen(ModalScreen[None]):
    """The keys of one screen; `?` or escape closes it."""

    CSS_PATH: ClassVar[list[str | PurePath]] = ["modal.tcss", "help.tcss"]
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape,question_mark", "dismiss", "Close"),
    ]

    def __init__(self, title: str, keys: list[KeyHelp]) -> None:
        super().__init__()
        self.title_text = title
        self.keys = keys

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog"):
            yield Label(self.title_text, classes="question")
            yield DataTable(id="keys", show_header=False, cursor_type="none", zebra_stripes=True)
            yield Label("? or escape closes this", classes="hint")

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        table.add_columns("key", "does")
        table.add_rows([(k.keys, k.description) for k in self.keys])
        table.focus()
