"""Episodes: review, label, annotate, trash/restore and replay what was recorded."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Header, Input, Label, Static
from textual.worker import get_current_worker

from console import episode_rows
from console.episode_preview import EpisodePreview, load_preview
from console.models import Severity
from console.screens.confirm import ConfirmModal
from console.screens.prompt import PromptModal
from console.services import Services
from console.widgets.thumbnail import Thumbnail
from sessions.store import EpisodeRecord, EpisodeStore


class EpisodesScreen(Screen[None]):
    """A sortable, filterable table over the episode index, with the selected one's details."""

    CSS_PATH = "episodes.tcss"
    LABEL = Binding.Group("Label", compact=True)
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("slash", "focus_filter", "Filter"),
        Binding("g", "label('success')", "Label success", group=LABEL),
        Binding("f", "label('failed')", "Label failed", group=LABEL),
        Binding("p", "replay", "Replay"),
        Binding("m", "mark", "Mark"),
        Binding("d,delete", "delete", "Move to trash (in the trash: restore)", show=False),
        Binding("e", "notes", "Edit notes", show=False),
        Binding("t", "tags", "Edit tags (a b -c)", show=False),
        Binding("s", "sort", "Sort by the next column", show=False),
        Binding("x", "toggle_trash", "Show the trash / the episodes", show=False),
        Binding("left_square_bracket", "scrub(-1)", "Preview 5 frames back", show=False),
        Binding("right_square_bracket", "scrub(1)", "Preview 5 frames on", show=False),
        Binding("escape", "focus_table", "Back to the table", show=False),
    ]

    class Loaded(Message):
        """The listed episodes, and the short id the table shows for each."""

        def __init__(self, records: list[EpisodeRecord], short_ids: dict[str, str]) -> None:
            super().__init__()
            self.records = records
            self.short_ids = short_ids

    class Opened(Message):
        def __init__(self, preview: EpisodePreview) -> None:
            super().__init__()
            self.preview = preview

    class Done(Message):
        """An operation finished; reload when it changed the index."""

        def __init__(
            self, text: str, severity: Severity = "information", reload: bool = True
        ) -> None:
            super().__init__()
            self.text = text
            self.severity = severity
            self.reload = reload

    def __init__(self, services: Services) -> None:
        super().__init__()
        self.services = services
        self.records: list[EpisodeRecord] = []
        self.short_ids: dict[str, str] = {}
        self.shown: list[EpisodeRecord] = []
        self.sort_column = 0
        self.reverse = True
        self.trash = False
        #: the last preview loaded, and the id of the episode the preview must show (the selected
        #: one): a load that finishes after the selection moved on is not shown
        self.preview: EpisodePreview | None = None
        self.wanted: str | None = None
        self.frame = 0

    def compose(self) -> ComposeResult:
        yield Header()
        yield Input(placeholder="/ filter: words or key=value (label=success tag=x)", id="filter")
        yield DataTable(id="table", cursor_type="row", zebra_stripes=True)
        with Horizontal(id="detail"):
            yield Static("no episode selected", id="meta")
            with Vertical(classes="thumbs"):
                yield Thumbnail("external", id="ext")
                yield Label("", id="frame")
            yield Thumbnail("egocentric", id="ego")
        yield Footer()

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        for _key, heading in episode_rows.COLUMNS:
            table.add_column(heading, key=_key)
        table.focus()
        self.reload()

    def on_screen_resume(self) -> None:
        self.reload()

    # ---- workers ---------------------------------------------------------------------------
    @work(thread=True, exclusive=True, exit_on_error=False, group="episodes-load")
    def reload(self) -> None:
        try:
            store = self.services.store()
            records = store.episodes(trashed=self.trash)
            others = store.episodes(trashed=not self.trash)
        except Exception as exc:
            self.post_message(self.Done(f"episode index: {exc}", "error", reload=False))
            return
        short = episode_rows.short_ids([r.id for r in records + others])  # unique in the CLI too
        self.post_message(self.Loaded(records, short))

    @work(thread=True, exclusive=True, exit_on_error=False, group="episode-open")
    def open_episode(self, record: EpisodeRecord) -> None:
        try:
            path = self.services.store().file_path(record)
            preview = load_preview(record.id, path)
        except Exception as exc:
            self.post_message(self.Done(f"{record.id}: {exc}", "warning", reload=False))
            return
        if not get_current_worker().is_cancelled:
            self.post_message(self.Opened(preview))

    @work(thread=True, exit_on_error=False, group="episode-edit")
    def edit(self, verb: str, change: Callable[[EpisodeStore], Any]) -> None:
        try:
            record = change(self.services.store())
        except Exception as exc:
            self.post_message(self.Done(f"{verb}: {exc}", "error", reload=False))
            return
        self.post_message(self.Done(f"{record.id}: {verb}"))

    @work(thread=True, exclusive=True, exit_on_error=False, group="episode-replay")
    def replay(self, record: EpisodeRecord) -> None:
        from sessions.replay import replay_file

        try:
            result = replay_file(self.services.store().file_path(record), robot="mock")
        except Exception as exc:
            self.post_message(self.Done(f"replay {record.id}: {exc}", "error", reload=False))
            return
        verdict = {True: "SUCCESS", False: "FAILED", None: "unknown"}[result.success]
        text = f"replay {record.id} on mock: {verdict} ({result.steps} steps)"
        if result.error:
            text += f" — {result.error}"
        self.post_message(self.Done(text, "information" if result.success else "warning", False))

    # ---- actions ---------------------------------------------------------------------------
    def selected(self) -> EpisodeRecord | None:
        table = self.query_one(DataTable)
        if not self.shown or table.cursor_row < 0 or table.cursor_row >= len(self.shown):
            self.notify("no episode selected", severity="warning")
            return None
        return self.shown[table.cursor_row]

    def action_focus_filter(self) -> None:
        self.query_one("#filter", Input).focus()

    def action_focus_table(self) -> None:
        self.query_one(DataTable).focus()

    def action_sort(self) -> None:
        self.sort_column = (self.sort_column + 1) % len(episode_rows.COLUMNS)
        self.refill()

    def action_label(self, label: str) -> None:
        if (r := self.selected()) is not None:
            self.edit(f"labelled {label}", lambda s: s.label(r.id, label))

    def action_notes(self) -> None:
        if (r := self.selected()) is None:
            return

        def save(text: str | None) -> None:
            if text is not None:
                self.edit("notes saved", lambda s: s.note(r.id, text))

        self.app.push_screen(PromptModal(f"Notes for {r.id}", r.notes), save)

    def action_tags(self) -> None:
        if (r := self.selected()) is None:
            return

        def save(text: str | None) -> None:
            if text is not None:
                add, remove = episode_rows.parse_tags(text)
                self.edit("tags saved", lambda s: s.tag(r.id, add=add, remove=remove))

        self.app.push_screen(PromptModal(f"Tags for {r.id} (a b -c)", ""), save)

    def action_delete(self) -> None:
        if (r := self.selected()) is None:
            return
        if self.trash:
            self.edit("restored", lambda s: s.restore(r.id))
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self.edit("moved to trash", lambda s: s.delete(r.id))

        self.app.push_screen(ConfirmModal(f"Move {r.id} to the trash?", "Delete"), answer)

    def action_mark(self) -> None:
        if (r := self.selected()) is None:
            return
        marks = self.services.selected_episodes
        marks.symmetric_difference_update({r.id})
        self.notify(f"{len(marks)} episode(s) marked for training")
        self.refill()

    def action_toggle_trash(self) -> None:
        self.trash = not self.trash
        self.sub_title = "trash (d restores)" if self.trash else ""
        self.reload()

    def action_replay(self) -> None:
        if (r := self.selected()) is not None:
            self.notify(f"replaying {r.id} on the mock robot…")
            self.replay(r)

    def action_scrub(self, step: int) -> None:
        if self.preview is not None and self.preview.episode_id == self.wanted and self.preview.n:
            self.frame = max(0, min(self.preview.n - 1, self.frame + step * 5))
            self.show_frame()

    # ---- handlers --------------------------------------------------------------------------
    @on(Loaded)
    def loaded(self, message: Loaded) -> None:
        self.records = message.records
        self.short_ids = message.short_ids
        self.refill()

    @on(Input.Changed, "#filter")
    def filter_changed(self) -> None:
        self.refill()

    @on(Input.Submitted, "#filter")
    def filter_done(self) -> None:
        self.action_focus_table()

    @on(DataTable.HeaderSelected)
    def header_selected(self, event: DataTable.HeaderSelected) -> None:
        index = event.column_index
        self.reverse = not self.reverse if index == self.sort_column else False
        self.sort_column = index
        self.refill()

    @on(DataTable.RowHighlighted)
    def highlighted(self, event: DataTable.RowHighlighted) -> None:
        if not 0 <= event.cursor_row < len(self.shown):
            return
        record = self.shown[event.cursor_row]
        self.query_one("#meta", Static).update(episode_rows.details(record))
        if record.id != self.wanted:
            self.wanted = record.id
            self.frame = 0
            self.show_frame()
        if record.status == "recording":
            self.query_one("#frame", Label).update("being recorded: no preview yet")
        elif self.preview is None or self.preview.episode_id != record.id:
            self.query_one("#frame", Label).update("loading the preview…")
            self.open_episode(record)

    @on(Opened)
    def opened(self, message: Opened) -> None:
        if message.preview.episode_id == self.wanted:
            self.preview = message.preview
            self.frame = 0
            self.show_frame()

    @on(Done)
    def done(self, message: Done) -> None:
        self.notify(message.text, severity=message.severity)
        if message.reload:
            self.reload()

    def refill(self) -> None:
        table = self.query_one(DataTable)
        key = episode_rows.COLUMNS[self.sort_column][0]
        query = self.query_one("#filter", Input).value
        current = self.shown[table.cursor_row].id if self.shown and table.cursor_row >= 0 else None
        self.shown = episode_rows.select(self.records, query, key, self.reverse)
        table.clear()
        marks = self.services.selected_episodes
        for r in self.shown:
            id_cell, *rest = episode_rows.cells(r, self.short_ids[r.id])
            table.add_row(("▸" if r.id in marks else " ") + id_cell, *rest, key=r.id)
        ids = [r.id for r in self.shown]
        if current in ids:
            table.move_cursor(row=ids.index(current))
        if not self.shown:
            where = " in the trash" if self.trash else " yet: record one in Live (r)"
            self.query_one("#meta", Static).update("no episodes" + where)

    def show_frame(self) -> None:
        """The selected episode's frame ``self.frame``; blank thumbnails while it has none."""
        p = self.preview
        if p is None or p.episode_id != self.wanted or not p.n:
            self.query_one("#ext", Thumbnail).image = None
            self.query_one("#ego", Thumbnail).image = None
            self.query_one("#frame", Label).update("")
            return
        k = self.frame
        self.query_one("#ext", Thumbnail).image = None if p.ext is None else p.ext[k]
        self.query_one("#ego", Thumbnail).image = None if p.ego is None else p.ego[k]
        grip = p.gripper[k]
        grip_text = "" if grip != grip else f" g{grip:.1f}"
        self.query_one("#frame", Label).update(f"[ ] {k + 1}/{p.n} {p.state[k][:10]}{grip_text}")
