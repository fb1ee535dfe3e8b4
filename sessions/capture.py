"""One episode being captured: the index row, the recorder and the file, begun and finished
together.

Every recording goes through here — live robot/hand sessions, and the ``teleop`` and ``rollout``
hooks (``learning.deploy`` records a policy rollout with ``EpisodeCapture.open(..., modality=
"rollout")`` and ``submit``s ``RecordSample``s carrying the real robot's joint state).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import IO, Any

from hal.types import FloatArray
from sessions.episode import Calibration, EpisodeMeta, new_episode_id
from sessions.errors import DiskFullError
from sessions.recorder import EventCallback, Recorder, RecorderConfig, RecordSample
from sessions.store import EpisodeRecord, EpisodeStore


class EpisodeCapture:
    """An episode in progress. ``stop`` finishes the file and the index row."""

    def __init__(self, store: EpisodeStore, recorder: Recorder) -> None:
        self.store = store
        self.recorder = recorder
        self.record: EpisodeRecord | None = None

    @classmethod
    def open(
        cls,
        store: EpisodeStore,
        *,
        task: str,
        modality: str,
        calibration: Calibration,
        t0_ns: int,
        operator: str = "",
        collection_set: str = "",
        rate_hz: float = 10.0,
        world: dict[str, Any] | None = None,
        devices: dict[str, str] | None = None,
        config: RecorderConfig | None = None,
        on_event: EventCallback | None = None,
        opener: Callable[[Any], IO[bytes]] | None = None,
        no_environment: bool = False,
        camera_calibration: dict[str, Any] | None = None,
        camera_poses: Mapping[str, FloatArray] | None = None,
    ) -> EpisodeCapture:
        """Begin an episode. t0_ns: session monotonic time [ns] of its start; no_environment
        and camera_calibration: see ``EpisodeMeta``; camera_poses: see ``Recorder``."""
        wall = time.time_ns()
        meta = EpisodeMeta(
            id=new_episode_id(task, wall), task=task, modality=modality, operator=operator,
            collection_set=collection_set, start_wall_ns=wall, t0_ns=int(t0_ns),
            wall_offset_ns=wall - int(t0_ns), rate_hz=rate_hz, world=dict(world or {}),
            devices=dict(devices or {}), no_environment=no_environment,
            camera_calibration=dict(camera_calibration or {}),
        )  # fmt: skip
        path = store.begin(meta, calibration)
        try:
            recorder = Recorder(path, meta, calibration, config, on_event=on_event, opener=opener,
                                camera_poses=camera_poses)  # fmt: skip
        except BaseException:
            store.finish_failed_start(meta.id)
            raise
        return cls(store, recorder)

    @property
    def id(self) -> str:
        return self.recorder.meta.id

    def submit(self, sample: RecordSample) -> bool:
        return self.recorder.submit(sample)

    def stop(self, t_ns: int, end_reason: str = "stopped") -> EpisodeRecord:
        summary = self.recorder.stop(t_ns, end_reason)
        self.record = self.store.finish(self.id, summary)
        if isinstance(self.recorder.error, DiskFullError):  # saved and indexed: now say so
            raise self.recorder.error
        return self.record
