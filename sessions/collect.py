"""Headless collection: record N episodes with a live session (the mock world's scripted
operator presses Y and X; with a real headset the operator does). ``armimic record`` and the TUI
call this."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from hal.config import load_hal_config
from hal.factory import Devices
from sessions.builder import live_config, session_devices
from sessions.episode import MODALITIES, check_choice
from sessions.errors import RecordingError, RecordingRefusedError
from sessions.live import LiveSession
from sessions.store import EpisodeRecord, EpisodeStore


@dataclass(frozen=True)
class CollectResult:
    """One collected episode; human_success: the mock world's task predicate at the end of the
    human demonstration (None without a mock world)."""

    record: EpisodeRecord
    human_success: bool | None
    wall_s: float


def record_episodes(
    task: str,
    n: int,
    *,
    hal_config: str | None = None,
    realtime: bool = False,
    modality: str = "robot",
    seed: int = 0,
    data_dir: str | None = None,
    operator: str = "",
    images: bool = True,
    max_episode_s: float = 120.0,
    no_environment: bool = False,
    progress: Callable[[int, CollectResult], None] | None = None,
) -> list[CollectResult]:
    """Record ``n`` episodes of ``task``; episode i uses world seed ``seed + i`` (mock world).

    images: record egocentric images (the mock renders them slowly; off for quick replay sets).
    Stepped (simulated-time) recording never drops samples; realtime recording may (counted).
    no_environment: record without the depth collision check; without it a ``robot`` session
    with no camera calibration raises ``RecordingRefusedError`` (nothing recorded).
    """
    check_choice("modality", modality, MODALITIES)
    if n < 1:
        raise ValueError(f"--episodes must be >= 1, got {n}")
    devices = session_devices(load_hal_config(hal_config), task=task, seed=seed,
                              realtime=realtime, images=images, modality=modality)  # fmt: skip
    store = EpisodeStore(data_dir)
    results: list[CollectResult] = []
    for dev in devices.present():
        dev.connect()
    try:
        for i in range(n):
            results.append(_one(devices, store, task, modality, seed + i, realtime, operator,
                                max_episode_s, no_environment))  # fmt: skip
            if progress is not None:
                progress(i, results[-1])
    finally:
        if devices.world is not None:
            devices.world.stop()
        for dev in devices.present():
            if dev.is_connected:
                dev.disconnect()
        store.close()
    return results


def reset_mock_episode(devices: Devices, seed: int) -> None:
    """Start episode ``seed`` on the shared mock world and reconnect its devices.

    ``MockWorld.reset`` restarts the world clock; the mock camera and headset notice the new
    ``generation`` and render afresh, and reconnecting starts every device (the robot's state
    included) as a real one would at the start of a set.
    """
    world = devices.world
    if world is None:
        raise ValueError("reset_mock_episode: the devices have no mock world")
    world.stop()
    world.reset(seed)
    for dev in devices.present():
        dev.disconnect()
        dev.connect()


def _one(devices: Devices, store: EpisodeStore, task: str, modality: str, seed: int,
         realtime: bool, operator: str, max_episode_s: float,
         no_environment: bool) -> CollectResult:  # fmt: skip
    world = devices.world
    if world is not None:
        reset_mock_episode(devices, seed)
    config = live_config(task=task, modality=modality, operator=operator,
                         data_dir=str(store.root), realtime=realtime,
                         max_episode_s=max_episode_s, no_environment=no_environment)  # fmt: skip
    session = LiveSession(devices, config, store=store)
    limit_s = max_episode_s + 30.0
    t0 = time.monotonic()
    if realtime:
        if world is not None:
            world.start()
        session.start()
        while (not session.finished and session.status().error is None
               and time.monotonic() - t0 < limit_s):  # fmt: skip
            time.sleep(0.05)
        session.stop()
    else:
        deadline = session.clock() + int(limit_s * 1e9)
        while not session.finished and not session.errors and session.clock() < deadline:
            session.tick()
            if world is not None and world.operator.done and session.capture is None:
                break
    session.stop_recording(reason="collection ended")
    if not session.finished:
        refusal = session.recording_refusal()
        if refusal is not None:
            raise RecordingRefusedError(refusal)
        error = session.status().error
        if error is not None:
            raise RecordingError(error)
        raise RuntimeError(f"no episode was recorded within {limit_s:.0f} s "
                           "(did the operator press Y?)")  # fmt: skip
    record = session.finished[0]
    if record.status == "error":  # saved and indexed; the real-time loop went on without it
        raise RecordingError(record.error or f"episode {record.id}: the recorder failed")
    human = None
    if world is not None:  # the mock knows the demo's outcome: label it as an operator would
        human = bool(world.success())
        record = store.label(record.id, "success" if human else "failed")
    return CollectResult(record, human, time.monotonic() - t0)
