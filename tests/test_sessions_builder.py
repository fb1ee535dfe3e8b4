"""One session builder for the CLI and the console: the same scripted stream gives the same
feasibility events and the same calibration per episode, whether each episode gets a fresh
session (``armimic record``) or one session follows the world restarting under it (console)."""

from __future__ import annotations

from pathlib import Path

from hal.config import load_hal_config
from sessions.builder import live_config, session_devices
from sessions.collect import record_episodes, reset_mock_episode
from sessions.events import WorldRestarted
from sessions.live import LiveSession
from sessions.store import EpisodeRecord, EpisodeStore

SMALL = '[hal.world]\nwidth = 96\nheight = 72\n'


def console_episodes(hal: str, data: Path, seed: int, n: int) -> tuple[list[EpisodeRecord], int]:
    """The console's way: one session, built as the console builds it, the mock world restarting
    with the next seed whenever the operator's take ends."""
    devices = session_devices(load_hal_config(hal), task="pickplace", seed=seed, images=False)
    for dev in devices.present():
        dev.connect()
    world = devices.world
    assert world is not None
    store = EpisodeStore(data)
    session = LiveSession(devices, live_config(task="pickplace", data_dir=str(data)), store=store)
    restarts = session.events.subscribe()
    try:
        while len(session.finished) < n:
            session.tick()
            if world.operator.done and session.capture is None:
                reset_mock_episode(devices, world.seed + 1)
    finally:
        session.stop()
        for dev in devices.present():
            dev.disconnect()
    events = [restarts.get() for _ in range(restarts.qsize())]
    return [store.get(r.id) for r in session.finished], sum(isinstance(e, WorldRestarted)
                                                           for e in events)  # fmt: skip


def test_console_and_cli_sessions_agree_episode_by_episode(tmp_path: Path) -> None:
    hal = tmp_path / "hal.toml"
    hal.write_text(SMALL)
    cli = [r.record for r in record_episodes("pickplace", 2, hal_config=str(hal), seed=5,
                                             images=False, data_dir=str(tmp_path / "cli"))]
    console, restarts = console_episodes(str(hal), tmp_path / "console", 5, 2)
    assert restarts >= 1
    for a, b in zip(cli, console, strict=True):
        assert a.calibration_hash == b.calibration_hash  # the world it was recorded in
        assert (a.pauses, a.infeasible_events, a.frames) == (b.pauses, b.infeasible_events,
                                                             b.frames)  # fmt: skip
    assert cli[0].calibration_hash != cli[1].calibration_hash  # each seed its own base
