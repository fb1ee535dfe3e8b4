"""MockHeadset: the HeadsetLink of the mock world (samples of its scripted operator)."""

from __future__ import annotations

import time

from hal.base import HeadsetLink
from hal.errors import DeviceTimeoutError
from hal.mock.config import MockHeadsetConfig
from hal.mock.world import MockWorld
from hal.types import EgocentricImage, Feedback, HeadsetSample


class MockHeadset(HeadsetLink):
    """Reads the shared world's operator; ``send_feedback`` reaches ``world.operator``.

    Ages are measured on the world clock (``world.t_ns``): in as-fast-as-possible mode nothing
    ages unless the world is stepped, so ``read_latest`` never waits there; in realtime mode it
    waits up to ``max_age_s`` for a fresh sample, like the real link.
    """

    def __init__(self, config: MockHeadsetConfig | None = None, world: MockWorld | None = None):
        super().__init__()
        self.config = config or MockHeadsetConfig()
        self.world = world or MockWorld()
        self._last_image: EgocentricImage | None = None
        self._generation = 0
        self.feedback_count = 0

    def _connect(self) -> None:
        self._last_image = None

    def _disconnect(self) -> None:
        pass

    def read_latest(self, max_age_s: float = 0.1) -> HeadsetSample:
        self._require_connected()
        deadline = time.monotonic() + max_age_s
        while True:
            sample = self.world.headset_sample()
            if (self.world.t_ns - sample.t_ns) * 1e-9 <= max_age_s:
                return sample
            if not self.world.running or time.monotonic() >= deadline:
                raise DeviceTimeoutError(
                    f"headset: no sample newer than {max_age_s:.3f} s "
                    f"(newest is {(self.world.t_ns - sample.t_ns) * 1e-9:.3f} s old)"
                )
            time.sleep(0.002)

    def read_image(self, max_age_s: float = 0.5) -> EgocentricImage | None:
        """A new egocentric frame once per ``image_period_s`` of world time, else the last one
        (None when images are disabled or the last is older than ``max_age_s``)."""
        self._require_connected()
        if self.config.image_period_s == 0:
            return None
        last = self._last_image
        if self._generation != self.world.generation:  # restarted: its clock starts again
            last, self._generation = None, self.world.generation
        if last is None or (self.world.t_ns - last.t_ns) * 1e-9 >= self.config.image_period_s:
            last = self._last_image = self.world.render_egocentric()
        if (self.world.t_ns - last.t_ns) * 1e-9 > max_age_s:
            return None
        return last

    def clock_ns(self) -> int:
        """The world clock [ns]: the mock operator's samples are stamped on it."""
        return self.world.t_ns

    def send_feedback(self, feedback: Feedback) -> None:
        self._require_connected()
        self.feedback_count += 1
        self.world.operator.on_feedback(feedback)

    @property
    def stale(self) -> bool:
        if not self.is_connected:
            return True
        return (
            self.world.t_ns - self.world.headset_sample().t_ns
        ) * 1e-9 > self.config.stale_after_s
