"""Link health: rate, round-trip time, jitter, counters and staleness of the headset link."""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass, field

import numpy as np

from hal.quest.protocol import CAMERA_ON

RATE_WINDOW_NS = 1_000_000_000
RTT_WINDOW = 256


@dataclass(frozen=True, slots=True)
class HeadsetLinkHealth:
    """A snapshot of the link. Times in ms, rates in Hz, counters since the server started.

    rate_hz / image_rate_hz: messages accepted over the last second. jitter_ms: standard deviation
    of the sample inter-arrival time over that second. rtt_ms_p50/p99: round trip sample → feedback
    as measured and reported by the headset (``rtt_us``), None when it reports none.
    console_ms_p50/p99: the console's share of it, sample received → its feedback written
    (server thread, session engine, back). ping_rtt_ms:
    the server's own WebSocket ping round trip. age_ms: since the last sample (None: none yet).
    rejected: messages answered with an ``error`` (by code in rejected_by_code). superseded:
    samples replaced by a newer one before anyone read them (latest wins); the server answers
    each with a ``superseded`` feedback. seq_gaps: samples the headset numbered but never
    delivered. feedback_sent: processed feedback written; feedback_dropped: feedback, processed or
    superseded, not written (connection gone or not reading). refused: connections closed in the
    handshake. camera: the headset's own camera status from its newest sample (``"on"``, or why it
    sends no images, e.g. ``"permission denied"``; None when it reports none). images_off: while a
    headset is connected and no image arrived in the last second, ``"no egocentric images"`` and
    the reason; None otherwise.
    """

    connected: bool
    pose_connections: int
    image_connections: int
    rate_hz: float
    image_rate_hz: float
    jitter_ms: float | None
    rtt_ms_p50: float | None
    rtt_ms_p99: float | None
    console_ms_p50: float | None
    console_ms_p99: float | None
    ping_rtt_ms: float | None
    age_ms: float | None
    stale: bool
    samples: int
    images: int
    rejected: int
    rejected_by_code: dict[str, int]
    superseded: int
    seq_gaps: int
    feedback_sent: int
    feedback_dropped: int
    connections: int
    reconnects: int
    refused: int
    last_error: str | None
    camera: str | None = None
    images_off: str | None = None

    def as_dict(self) -> dict[str, object]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    def line(self) -> str:
        """One human-readable status line."""

        def ms(v: float | None) -> str:
            return "-" if v is None else f"{v:.1f}"

        return (
            f"{'STALE' if self.stale else 'ok'} {self.rate_hz:.0f} Hz"
            f" img {self.image_rate_hz:.0f} Hz rtt p50 {ms(self.rtt_ms_p50)}"
            f" p99 {ms(self.rtt_ms_p99)} ms (console p99 {ms(self.console_ms_p99)})"
            f" ping {ms(self.ping_rtt_ms)}"
            f" jitter {ms(self.jitter_ms)} ms age {ms(self.age_ms)} ms samples {self.samples}"
            f" rejected {self.rejected} superseded {self.superseded} gaps {self.seq_gaps}"
            f" reconnects {self.reconnects} refused {self.refused}"
            + ("" if self.images_off is None else f" | {self.images_off}")
        )


@dataclass
class HealthTracker:
    """Mutable counters behind HeadsetLinkHealth; the server updates it under its own lock."""

    stale_ns: int
    arrivals: collections.deque[int] = field(default_factory=collections.deque)
    image_arrivals: collections.deque[int] = field(default_factory=collections.deque)
    rtt_us: collections.deque[int] = field(
        default_factory=lambda: collections.deque(maxlen=RTT_WINDOW)
    )
    console_ns: collections.deque[int] = field(
        default_factory=lambda: collections.deque(maxlen=RTT_WINDOW)
    )
    counts: collections.Counter[str] = field(default_factory=collections.Counter)
    rejected_by_code: collections.Counter[str] = field(default_factory=collections.Counter)
    last_sample_ns: int | None = None
    last_error: str | None = None
    camera: str | None = None

    def on_sample(self, t_ns: int, rtt_us: int | None, gap: int) -> None:
        self.counts["samples"] += 1
        self.counts["seq_gaps"] += max(gap, 0)
        self.last_sample_ns = t_ns
        self.arrivals.append(t_ns)
        _trim(self.arrivals, t_ns)
        if rtt_us is not None:
            self.rtt_us.append(rtt_us)

    def on_feedback(self, console_ns: int) -> None:
        """A feedback was written ``console_ns`` [ns] after its sample arrived."""
        self.counts["feedback_sent"] += 1
        self.console_ns.append(console_ns)

    def on_image(self, t_ns: int) -> None:
        self.counts["images"] += 1
        self.image_arrivals.append(t_ns)
        _trim(self.image_arrivals, t_ns)

    def on_reject(self, code: str, message: str) -> None:
        self.counts["rejected"] += 1
        self.rejected_by_code[code] += 1
        self.last_error = f"{code}: {message}"

    def snapshot(
        self, pose_conns: int, image_conns: int, ping_s: float | None
    ) -> HeadsetLinkHealth:
        now = time.monotonic_ns()
        _trim(self.arrivals, now)
        _trim(self.image_arrivals, now)
        intervals = np.diff(np.asarray(self.arrivals, dtype=np.float64)) / 1e6
        rtt = np.asarray(self.rtt_us, dtype=np.float64) / 1e3
        console = np.asarray(self.console_ns, dtype=np.float64) / 1e6
        age = None if self.last_sample_ns is None else (now - self.last_sample_ns) / 1e6
        c = self.counts
        image_rate_hz = len(self.image_arrivals) * 1e9 / RATE_WINDOW_NS
        return HeadsetLinkHealth(
            connected=pose_conns > 0,
            pose_connections=pose_conns,
            image_connections=image_conns,
            rate_hz=len(self.arrivals) * 1e9 / RATE_WINDOW_NS,
            image_rate_hz=image_rate_hz,
            jitter_ms=float(np.std(intervals)) if intervals.size >= 2 else None,
            rtt_ms_p50=float(np.percentile(rtt, 50)) if rtt.size else None,
            rtt_ms_p99=float(np.percentile(rtt, 99)) if rtt.size else None,
            console_ms_p50=float(np.percentile(console, 50)) if console.size else None,
            console_ms_p99=float(np.percentile(console, 99)) if console.size else None,
            ping_rtt_ms=None if ping_s is None else ping_s * 1e3,
            age_ms=age,
            stale=age is None or age * 1e6 > self.stale_ns,
            samples=c["samples"],
            images=c["images"],
            rejected=c["rejected"],
            rejected_by_code=dict(self.rejected_by_code),
            superseded=c["superseded"],
            seq_gaps=c["seq_gaps"],
            feedback_sent=c["feedback_sent"],
            feedback_dropped=c["feedback_dropped"],
            connections=c["connections"],
            reconnects=max(c["pose_connections"] - 1, 0),
            refused=c["refused"],
            last_error=self.last_error,
            camera=self.camera,
            images_off=None if pose_conns == 0 or image_rate_hz > 0 else self._images_off(),
        )

    def _images_off(self) -> str:
        """Why a connected headset's images are missing, as link health says it."""
        if self.camera is None:
            why = "the headset sends none and reports no camera status"
        elif self.camera == CAMERA_ON:
            why = "the headset's camera is on, but none arrived in the last second"
        else:
            why = self.camera
        return f"no egocentric images ({why})"


def _trim(arrivals: collections.deque[int], now: int) -> None:
    while arrivals and now - arrivals[0] > RATE_WINDOW_NS:
        arrivals.popleft()
