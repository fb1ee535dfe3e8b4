"""QuestHeadsetLink: the HeadsetLink device over the protocol-v1 server (hal.quest.server)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from hal.base import HeadsetLink
from hal.quest.config import QuestConfig
from hal.quest.health import HeadsetLinkHealth
from hal.quest.server import HeadsetServer
from hal.quest.static import ModelProvider
from hal.types import EgocentricImage, Feedback, HeadsetSample, LinkStatus

#: The WebXR page's build, served by default when it was built (``npm run build``).
WEBXR_DIST = Path(__file__).resolve().parent / "webxr" / "dist"


def _robot_model() -> Any:
    from hal.quest.model_json import robot_model_json  # late: builds from core.robot

    return robot_model_json()


class QuestHeadsetLink(HeadsetLink):
    """Headset link device: ``connect()`` starts the server, ``disconnect()`` stops it.

    ``is_connected`` says the server runs; ``health().connected`` says a headset is attached.
    By default it serves the built WebXR page and ``/model.json`` (``hal.quest.model_json``).
    Samples are in the headset's ``track`` frame (z up, docs/protocol.md); t_ns is console
    monotonic receive time.
    """

    name = "headset (quest)"

    def __init__(
        self, config: QuestConfig | None = None, *, model: ModelProvider | None = None, **_: Any
    ) -> None:
        super().__init__()
        config = config or QuestConfig()
        if config.static_dir is None and WEBXR_DIST.is_dir():
            config = dataclasses.replace(config, static_dir=str(WEBXR_DIST))
        self.config = config
        self.server = HeadsetServer(config, model=model or _robot_model)

    def _connect(self) -> None:
        self.server.start()

    def _disconnect(self) -> None:
        self.server.stop()

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def page_url(self) -> str:
        return self.server.page_url

    @property
    def token(self) -> str:
        return self.server.token

    def read_latest(self, max_age_s: float = 0.1) -> HeadsetSample:
        self._require_connected()
        return self.server.read_latest(max_age_s)

    def read_next(self, timeout_s: float = 0.1) -> HeadsetSample | None:
        """The newest sample not yet read, waiting up to ``timeout_s`` [s]; None if none came."""
        self._require_connected()
        return self.server.read_next(timeout_s)

    def read_image(self, max_age_s: float = 0.5) -> EgocentricImage | None:
        self._require_connected()
        return self.server.read_image(max_age_s)

    def send_feedback(self, feedback: Feedback) -> None:
        """Answer the last sample read (encoded by ``hal.quest.feedback``)."""
        self._require_connected()
        self.server.send_feedback(feedback)

    @property
    def stale(self) -> bool:
        return not self.is_connected or self.server.stale

    def health(self) -> HeadsetLinkHealth:
        """Everything the server measures (rates, round trips, counters)."""
        return self.server.health()

    def link_status(self) -> LinkStatus:
        h = self.server.health()
        rtt_ms = h.rtt_ms_p50 if h.rtt_ms_p50 is not None else h.ping_rtt_ms
        return LinkStatus(connected=h.connected, stale=self.stale, rate_hz=h.rate_hz,
                          rtt_s=None if rtt_ms is None else rtt_ms / 1000)  # fmt: skip
