"""The backends the console app is built over, handed to its constructor.

``build_services`` makes them from a HAL config (None = the mock world, its operator driving the
real headset link through the headset simulator); tests build them over the mock backends in a
temporary data folder. Nothing here imports textual: the app calls these from worker threads.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from console.models import LiveEvent, LiveStatus
from learning.deploy.runner import Deployment, DeployRequest, TickSink, deployment

if TYPE_CHECKING:
    from console.preview import MeshcatPreview
    from sessions.store import EpisodeStore

StatusSink = Callable[[LiveStatus], object]
EventSink = Callable[[LiveEvent], object]


class LiveBackend(Protocol):
    """A live collection session as the console drives it. Calls block: run them in workers."""

    def start(self, on_status: StatusSink, on_event: EventSink) -> None:
        """Connect the devices and start the session; status/events arrive from its thread."""

    def close(self) -> None:
        """Stop recording (keeping what was recorded), the session and the devices."""

    def start_recording(self) -> str:
        """Start an episode; returns what to tell the operator."""

    def stop_recording(self) -> str:
        """End the episode and index it; returns what to tell the operator."""

    @property
    def recording(self) -> bool: ...

    def next_solution(self) -> None:
        """Show the next IK solution for the same end-effector pose."""

    def jog_base(self, dx: float, dy: float, dyaw: float) -> None:
        """Move the robot base in the world [m, m, rad] (calibration at the start of a set)."""

    #: what the session collects: robot | teleop | hand
    modality: str

    def set_modality(self, modality: str) -> str:
        """Restart the session in ``modality`` (refused while recording); returns what to tell
        the operator."""


@dataclass
class Services:
    """Everything the console app needs; screens get it from the app (attributes down)."""

    data_dir: Path
    live: LiveBackend | None = None
    hal_source: str = "<defaults: mock world>"
    clock: Callable[[], float] = time.time
    #: how to run the ``armimic`` CLI as a child process (training, processing, deployment)
    cli: list[str] = field(default_factory=lambda: [sys.executable, "-m", "console.cli"])
    #: makes the runner of one deployment (tests hand in a scripted one)
    deploy_runner: Callable[[DeployRequest, TickSink], Deployment] = deployment
    hal_path: str | None = None
    #: episode ids marked in Episodes (m); Training offers them as its episode choice
    selected_episodes: set[str] = field(default_factory=set)
    #: the meshcat 3D preview (``--preview``), with its URL and the SSH port-forward to use
    preview: MeshcatPreview | None = None
    _store: EpisodeStore | None = field(default=None, init=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def store(self) -> EpisodeStore:
        """The episode index of the data folder, opened on first use (blocking: from workers)."""
        with self._lock:
            if self._store is None:
                from sessions.store import EpisodeStore

                self._store = EpisodeStore(self.data_dir)
            return self._store

    def close(self) -> None:
        if self.preview is not None:
            self.preview.close()
        if self.live is not None:
            self.live.close()
        if self._store is not None:
            self._store.close()


def build_services(hal_path: str | None, live: bool = True, preview: bool = False) -> Services:
    """Services over the devices a HAL config selects (None: the mock world)."""
    from hal.config import load_hal_config
    from sessions.paths import data_dir

    root = data_dir()
    hal_config = load_hal_config(hal_path)
    backend = None
    if live:
        from console.live_backend import SessionLive

        backend = SessionLive(hal_config, root)
    viewer = None
    if preview and backend is not None:
        from console.preview import MeshcatPreview

        viewer = MeshcatPreview(backend.preview_scene)
        viewer.start()
    return Services(data_dir=root, live=backend, hal_source=hal_config.source, hal_path=hal_path,
                    preview=viewer)  # fmt: skip
