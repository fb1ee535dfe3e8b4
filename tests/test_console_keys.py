"""Keys at 80×24: every screen's footer fits, `?` lists every key of the current screen (with the
jog directions), the palette's key list names each action once; repeated toasts fold into one."""

from __future__ import annotations

from pathlib import Path

import pytest
from textual.binding import Binding
from textual.screen import Screen
from textual.widgets import DataTable, Footer
from textual.widgets._footer import FooterKey, FooterLabel

from console.app import ArmimicApp
from console.screens.calibration import CalibrationScreen
from console.screens.deploy import DeployScreen
from console.screens.episodes import EpisodesScreen
from console.screens.help import HelpScreen
from console.screens.live import LiveScreen
from console.screens.training import TrainingScreen
from console.services import Services

pytestmark = pytest.mark.tui

SCREENS: dict[str, type[Screen[None]]] = {
    "1": LiveScreen, "2": EpisodesScreen, "3": TrainingScreen, "4": DeployScreen,
    "5": CalibrationScreen,
}  # fmt: skip


def declared(cls: type[object]) -> list[Binding]:
    return [b for b in cls.BINDINGS if isinstance(b, Binding)]  # type: ignore[attr-defined]


def help_rows(app: ArmimicApp) -> list[tuple[str, str]]:
    table = app.screen.query_one("#keys", DataTable)
    return [tuple(str(c) for c in table.get_row_at(i)) for i in range(table.row_count)]  # type: ignore[misc]


@pytest.mark.parametrize("key", list(SCREENS))
async def test_footer_fits_and_help_lists_every_key(tmp_path: Path, key: str) -> None:
    app = ArmimicApp(Services(data_dir=tmp_path))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press(key)
        await pilot.pause()
        screen = app.screen
        assert isinstance(screen, SCREENS[key])
        footer = screen.query_one(Footer)
        palette = next(k for k in footer.query(FooterKey) if k.action == "command_palette")
        items = [w for w in footer.query("FooterKey, FooterLabel") if w is not palette]
        assert items and all(w.region.right <= palette.region.x for w in items), [
            (getattr(w, "key_display", ""), str(w.region)) for w in items
            if w.region.right > palette.region.x
        ]
        shown = {k.key_display for k in items if isinstance(k, FooterKey)}
        assert {"4", "q", "?"} <= shown  # Deploy and Quit are on every footer, with Help
        assert any(isinstance(w, FooterLabel) and str(w.render()) == "Screen" for w in items)

        await pilot.press("question_mark")
        await pilot.pause()
        assert isinstance(app.screen, HelpScreen)
        rows = help_rows(app)
        texts = [text for _keys, text in rows]
        assert len(texts) == len(set(texts)), texts  # each action once, none repeated
        for binding in declared(SCREENS[key]) + declared(ArmimicApp):
            assert any(text.startswith(binding.description) for text in texts), binding
        keys = " ".join(k for k, _text in rows)
        assert "4" in keys and "f4" in keys and "q" in keys

        await pilot.press("question_mark")
        await pilot.pause()
        assert isinstance(app.screen, SCREENS[key])


async def test_help_gives_the_jog_directions(tmp_path: Path) -> None:
    app = ArmimicApp(Services(data_dir=tmp_path))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("question_mark")
        await pilot.pause()
        rows = dict(help_rows(app))
        assert rows["↑"].startswith("Jog base forward (+x")
        assert rows["↓"].startswith("Jog base back (-x")
        assert rows["←"].startswith("Jog base left (+y")
        assert rows["→"].startswith("Jog base right (-y")
        assert rows[","].startswith("Yaw base left") and rows["."].startswith("Yaw base right")
        await pilot.press("escape")
        await pilot.pause()
        assert isinstance(app.screen, LiveScreen)


async def test_palette_keys_opens_the_help(tmp_path: Path) -> None:
    app = ArmimicApp(Services(data_dir=tmp_path))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("ctrl+p")
        await pilot.pause()
        await pilot.press(*"keys")
        await pilot.pause(0.3)
        await pilot.press("enter")
        await pilot.pause(0.3)
        assert isinstance(app.screen, HelpScreen)
        texts = [text for _keys, text in help_rows(app)]
        assert sum(t.startswith("Jog base") for t in texts) == 4
        assert len(texts) == len(set(texts))


async def test_identical_toasts_fold_into_one_with_a_count(tmp_path: Path) -> None:
    app = ArmimicApp(Services(data_dir=tmp_path))
    async with app.run_test(size=(80, 24)) as pilot:
        for _ in range(3):
            app.notify("headset stale", severity="warning")
        app.notify("headset stale")  # another severity is another toast
        app.notify("saved ep-1")
        await pilot.pause()
        messages = sorted(n.message for n in app._notifications)
        assert messages == ["headset stale", "headset stale ×3", "saved ep-1"]
        app.notify("headset stale", severity="warning")
        await pilot.pause()
        assert "headset stale ×4" in [n.message for n in app._notifications]
        assert len(app._notifications) == 3
