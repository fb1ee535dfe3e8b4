"""Latest-wins hand-over between the server's event loop and the session's thread.

Holds only the newest sample (and whether anyone read it yet), the sample the next feedback
answers, the newest image, the open connections and the link's health counters, all under one
condition variable. ``C`` is the server's connection type; the store only keeps and compares it.
A sample replaced before anyone read it is handed back to the server (``put_sample``), which
answers it itself; nothing is queued.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

from hal.errors import DeviceTimeoutError
from hal.quest.health import HeadsetLinkHealth, HealthTracker
from hal.types import EgocentricImage, HeadsetSample

C = TypeVar("C")


class LatestStore(Generic[C]):
    """Thread-safe newest sample/image store. stale_ms: no sample for longer [ms] = stale.

    running: tells waiting readers to give up (the server stopped).
    """

    def __init__(self, stale_ms: float, running: Callable[[], bool]) -> None:
        self.stale_ns = int(stale_ms * 1e6)
        self._running = running
        self._cv = threading.Condition()
        self._health = HealthTracker(stale_ns=self.stale_ns)
        self._conns: set[C] = set()
        self._sample: HeadsetSample | None = None
        self._sample_conn: C | None = None
        self._unread = False
        self._answered: tuple[HeadsetSample, C] | None = None
        self._image: EgocentricImage | None = None

    # --- event-loop side ---------------------------------------------------------------------

    def put_sample(
        self, conn: C, sample: HeadsetSample, rtt_us: int | None, gap: int
    ) -> tuple[HeadsetSample, C] | None:
        """Make ``sample`` the newest. Returns the sample it superseded (replaced before anyone
        read it, counted) with its connection, else None."""
        with self._cv:
            superseded = None
            if self._unread and self._sample is not None and self._sample_conn is not None:
                self._health.counts["superseded"] += 1
                superseded = (self._sample, self._sample_conn)
            self._sample, self._sample_conn, self._unread = sample, conn, True
            self._health.on_sample(sample.t_ns, rtt_us, gap)
            self._cv.notify_all()
            return superseded

    def put_image(self, image: EgocentricImage) -> None:
        with self._cv:
            self._image = image
            self._health.on_image(image.t_ns)

    def camera_reported(self, status: str) -> None:
        """The headset's camera status from its newest sample (hal.quest.protocol.CAMERA_ON)."""
        with self._cv:
            self._health.camera = status

    def count(self, name: str) -> None:
        with self._cv:
            self._health.counts[name] += 1

    def reject(self, code: str, message: str) -> None:
        with self._cv:
            self._health.on_reject(code, message)

    def feedback_written(self, console_ns: int) -> None:
        with self._cv:
            self._health.on_feedback(console_ns)

    def opened(self, conn: C, channel: str) -> None:
        with self._cv:
            self._conns.add(conn)
            self._health.counts["connections"] += 1
            self._health.counts[f"{channel}_connections"] += 1

    def closed(self, conn: C) -> None:
        with self._cv:
            self._conns.discard(conn)

    def open_conns(self) -> list[C]:
        with self._cv:
            return list(self._conns)

    def wake(self) -> None:
        """Wake every waiting reader (they re-check ``running``)."""
        with self._cv:
            self._cv.notify_all()

    # --- reader side -------------------------------------------------------------------------

    def _take(self) -> HeadsetSample:
        assert self._sample is not None and self._sample_conn is not None
        self._unread = False
        self._answered = (self._sample, self._sample_conn)
        return self._sample

    def latest(self, max_age_s: float) -> HeadsetSample:
        """Newest sample no older than ``max_age_s`` [s], waiting up to that long for one."""
        max_age_ns = int(max_age_s * 1e9)
        deadline = time.monotonic_ns() + max_age_ns
        with self._cv:
            while True:
                now = time.monotonic_ns()
                s = self._sample
                if s is not None and now - s.t_ns <= max_age_ns:
                    return self._take()
                if now >= deadline or not self._running():
                    age = "none yet" if s is None else f"newest {(now - s.t_ns) / 1e6:.0f} ms old"
                    raise DeviceTimeoutError(
                        f"no headset sample newer than {max_age_s * 1e3:.0f} ms ({age})"
                    )
                self._cv.wait((deadline - now) / 1e9)

    def next(self, timeout_s: float) -> HeadsetSample | None:
        """The newest sample not yet read, waiting up to ``timeout_s`` [s]; None if none came."""
        with self._cv:
            if not self._unread:
                self._cv.wait_for(lambda: self._unread or not self._running(), timeout_s)
            return self._take() if self._unread else None

    def image(self, max_age_s: float) -> EgocentricImage | None:
        """Newest image no older than ``max_age_s`` [s], or None."""
        with self._cv:
            img = self._image
        if img is None or time.monotonic_ns() - img.t_ns > max_age_s * 1e9:
            return None
        return img

    def answered(self) -> tuple[HeadsetSample, C, bool] | None:
        """(sample, its connection, whether that connection is still open) that the next feedback
        answers: the last sample read, else the newest received; None before any sample."""
        with self._cv:
            pair = self._answered
            if pair is None and self._sample is not None and self._sample_conn is not None:
                pair = (self._sample, self._sample_conn)
            return None if pair is None else (pair[0], pair[1], pair[1] in self._conns)

    def newest_conn(self) -> C | None:
        """The connection of the newest sample, while it is open."""
        with self._cv:
            conn = self._sample_conn
            return conn if conn is not None and conn in self._conns else None

    def snapshot(
        self, pose_conns: int, image_conns: int, ping_s: float | None
    ) -> HeadsetLinkHealth:
        with self._cv:
            return self._health.snapshot(pose_conns, image_conns, ping_s)

    @property
    def stale(self) -> bool:
        """True when no sample arrived for longer than the stale threshold (or none ever)."""
        with self._cv:
            last = self._health.last_sample_ns
        return last is None or time.monotonic_ns() - last > self.stale_ns
