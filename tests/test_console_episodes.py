"""Episodes screen over a real episode store: list, filter, label, notes, trash/restore, replay."""

from __future__ import annotations

import json
import time
import types
from collections.abc import Callable
from pathlib import Path

import pytest
from polling import wait_until
from test_sessions_helpers import record_episode
from textual.coordinate import Coordinate
from textual.pilot import Pilot
from textual.widgets import DataTable, Input, Label, Static

from console.app import ArmimicApp
from console.cli import main
from console.episode_rows import short_ids
from console.models import MOCK_OPERATOR
from console.screens.confirm import ConfirmModal
from console.screens.episodes import EpisodesScreen
from console.screens.prompt import PromptModal
from console.services import Services
from sessions.store import EpisodeRecord, EpisodeStore

pytestmark = pytest.mark.tui


@pytest.fixture
def store_with_episodes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Three short episodes with fixed wall-clock times and id suffixes (stable snapshot); the
    middle one taken by the mock operator."""
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    clock = iter(1_800_000_000_000_000_000 + i * 60_000_000_000 for i in range(100))
    fake_time = types.SimpleNamespace(time_ns=lambda: next(clock))
    monkeypatch.setattr("sessions.capture.time", fake_time)
    suffixes = iter(f"{i:04x}" for i in range(1, 100))
    fake_secrets = types.SimpleNamespace(token_hex=lambda n: next(suffixes))
    monkeypatch.setattr("sessions.episode.secrets", fake_secrets)
    with EpisodeStore(tmp_path) as store:
        record_episode(store, n=20, task="pickplace")
        record_episode(store, n=30, task="stack", pause=(10, 15), operator=MOCK_OPERATOR)
        record_episode(store, n=12, task="pickplace", modality="hand")
    return tmp_path


async def open_episodes(app: ArmimicApp, pilot: Pilot[None]) -> EpisodesScreen:
    await pilot.press("2")
    await pilot.pause()
    await app.workers.wait_for_complete()
    await pilot.pause()
    assert isinstance(app.screen, EpisodesScreen)
    return app.screen


async def test_label_notes_delete_restore(store_with_episodes: Path) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        table = screen.query_one(DataTable)
        assert table.row_count == 3
        first = screen.shown[0].id
        await pilot.press("g")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert app.services.store().get(first).label == "success"

        await pilot.press("e")
        await pilot.pause()
        assert isinstance(app.screen, PromptModal)
        await pilot.press(*"ok grip", "enter")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert app.services.store().get(first).notes == "ok grip"

        await pilot.press("d")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmModal)
        await pilot.press("y")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert app.services.store().get(first).trashed
        assert table.row_count == 2

        await pilot.press("x")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert [r.id for r in screen.shown] == [first]
        await pilot.press("d")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert not app.services.store().get(first).trashed


async def test_filter_and_sort(store_with_episodes: Path) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        await pilot.press("slash", *"stack")
        await pilot.pause()
        assert screen.query_one("#filter", Input).value == "stack"
        assert [r.task for r in screen.shown] == ["stack"]
        await pilot.press("escape")
        screen.query_one("#filter", Input).value = "modality=hand"
        await pilot.pause()
        assert [r.modality for r in screen.shown] == ["hand"]
        screen.query_one("#filter", Input).value = ""
        await pilot.pause()
        await pilot.press("s")  # sort by task
        await pilot.pause()
        tasks = [r.task for r in screen.shown]
        assert tasks == sorted(tasks, reverse=True)


async def test_cancelled_delete_keeps_the_episode(store_with_episodes: Path) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        first = screen.shown[0].id
        await pilot.press("d", "n")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert not app.services.store().get(first).trashed


async def test_replay_reports_its_result(store_with_episodes: Path) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        await open_episodes(app, pilot)
        await pilot.press("p")
        await app.workers.wait_for_complete()
        await pilot.pause()
        texts = [n.message for n in app._notifications]
        assert any((t.startswith("replay ") and "on mock" in t) or "replay " in t for t in texts)


def test_episodes_snapshot(store_with_episodes: Path, snap_compare: Callable[..., bool]) -> None:
    async def settle(pilot: Pilot[None]) -> None:
        await pilot.press("2")
        await pilot.pause()
        await pilot.app.workers.wait_for_complete()
        await pilot.pause()

    app = ArmimicApp(Services(data_dir=store_with_episodes))
    assert snap_compare(app, terminal_size=(80, 24), run_before=settle)


async def test_marked_episodes_become_the_training_choice(store_with_episodes: Path) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        first, second = screen.shown[0].id, screen.shown[1].id
        await pilot.press("m", "down", "m", "m")  # mark, mark, unmark the second
        await pilot.pause()
        assert app.services.selected_episodes == {first}
        await pilot.press("3")
        await pilot.pause()
        assert app.screen.query_one("#episodes", Input).value == first
        assert second not in app.screen.query_one("#episodes", Input).value


async def settled(app: ArmimicApp, pilot: Pilot[None], *keys: str) -> None:
    await pilot.press(*keys)
    await pilot.pause()
    await app.workers.wait_for_complete()
    await pilot.pause()


def assert_preview_shows(screen: EpisodesScreen, record: EpisodeRecord) -> None:
    assert screen.preview is not None and screen.preview.episode_id == record.id
    assert str(screen.query_one("#frame", Label).render()).startswith(f"[ ] 1/{record.frames} ")
    assert record.id in str(screen.query_one("#meta", Static).render())


async def test_preview_follows_the_selection_after_labelling(store_with_episodes: Path) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        first, a, b = screen.shown
        assert_preview_shows(screen, first)
        await settled(app, pilot, "down")  # select A (not the top row)
        assert_preview_shows(screen, a)
        await settled(app, pilot, "g")  # label it: the table reloads, the cursor stays on A
        assert app.services.store().get(a.id).label == "success"
        assert screen.shown[1].id == a.id
        assert_preview_shows(screen, a)
        await settled(app, pilot, "down")  # move to B
        assert_preview_shows(screen, b)


def table_ids(screen: EpisodesScreen) -> list[str]:
    """The id column as rendered, without the training mark."""
    table = screen.query_one(DataTable)
    return [str(table.get_cell_at(Coordinate(i, 0))).lstrip(" ▸") for i in range(table.row_count)]


def cli_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict[str, object]:
    assert main([*args, "--json"]) == 0, capsys.readouterr().err
    out: dict[str, object] = json.loads(capsys.readouterr().out)
    return out


async def test_ids_shown_in_the_table_work_in_the_cli(
    store_with_episodes: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        shown = table_ids(screen)
        full = [r.id for r in screen.shown]
    assert shown == ["0003", "0002", "0001"]
    d = ("--data-dir", str(store_with_episodes))
    for short, episode_id in zip(shown, full, strict=True):
        assert cli_json(capsys, "episodes", "show", short, *d)["id"] == episode_id
        labelled = cli_json(capsys, "episodes", "label", short, "failed", *d)
        assert labelled["id"] == episode_id and labelled["label"] == "failed"


async def test_shared_suffixes_show_longer_ids_that_still_resolve(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    same_suffix = types.SimpleNamespace(token_hex=lambda n: "7f2d")
    monkeypatch.setattr("sessions.episode.secrets", same_suffix)
    clock = iter(1_800_000_000_000_000_000 + i * 60_000_000_000 for i in range(100))
    monkeypatch.setattr("sessions.capture.time", types.SimpleNamespace(time_ns=lambda: next(clock)))
    with EpisodeStore(tmp_path) as store:
        records = [record_episode(store, n=3, task=t) for t in ("pickplace", "stack", "pickplace")]
        store.delete(records[2].id)  # the trash counts too: the CLI resolves over both
    app = ArmimicApp(Services(data_dir=tmp_path))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        shown = dict(zip((r.id for r in screen.shown), table_ids(screen), strict=True))
    assert shown == {records[0].id: records[0].id, records[1].id: "stack-7f2d"}
    d = ("--data-dir", str(tmp_path))
    for episode_id, short in shown.items():
        assert cli_json(capsys, "episodes", "show", short, *d)["id"] == episode_id
    assert main(["episodes", "show", "7f2d", *d]) == 2
    assert "is ambiguous" in capsys.readouterr().err


def test_short_ids_are_never_an_id_prefix() -> None:
    ids = ["20270115T080000-pickplace-2027", "20270115T080100-stack-0b1c"]
    assert short_ids(ids) == {ids[0]: "pickplace-2027", ids[1]: "0b1c"}
    assert short_ids([ids[0]]) == {ids[0]: "pickplace-2027"}


async def test_the_mock_operators_takes_are_marked(store_with_episodes: Path) -> None:
    app = ArmimicApp(Services(data_dir=store_with_episodes))
    async with app.run_test(size=(80, 24)) as pilot:
        screen = await open_episodes(app, pilot)
        table = screen.query_one(DataTable)
        by = [str(table.get_cell_at(Coordinate(i, 3))) for i in range(table.row_count)]
        assert [r.task for r in screen.shown] == ["pickplace", "stack", "pickplace"]
        assert by == ["·", "mock", "·"]
        await settled(app, pilot, "down")
        assert "by mock operator" in str(screen.query_one("#meta", Static).render())
        screen.query_one("#filter", Input).value = "mock"
        await pilot.pause()
        assert [r.task for r in screen.shown] == ["stack"]


@pytest.mark.slow
def test_the_console_session_stores_who_took_each_episode(data_dir: Path) -> None:
    """On the mock world the simulated operator takes episodes by itself (Y): those carry its
    name; one the user starts with r carries none."""
    from console.live_backend import SessionLive
    from hal.config import load_hal_config

    live = SessionLive(load_hal_config(None), data_dir)
    try:
        live.start(lambda status: None, lambda event: None)
        assert live.session is not None
        store = live.session.store

        def operators() -> list[str]:
            return [r.operator for r in store.episodes() if r.status != "recording"]

        assert wait_until(lambda: MOCK_OPERATOR in operators(), attempts=12_000), operators()
        assert wait_until(lambda: not live.recording, attempts=6_000)
        live.start_recording()
        assert live.session is not None and live.session.capture is not None
        mine = live.session.capture.id
        assert wait_until(lambda: live.status().elapsed_s > 1.0, attempts=3_000)
        live.stop_recording()
    finally:
        live.close()
    with EpisodeStore(data_dir) as index:
        assert index.get(mine).operator == ""
        assert all(r.operator == MOCK_OPERATOR for r in index.episodes() if r.id != mine)
