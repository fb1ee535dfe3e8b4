"""HeadsetSimulator: a Python headset speaking protocol v1 from its own thread and event loop.

It plays a SampleSource at ``rate_hz`` on a ``pose`` connection and its JPEGs at
``image_rate_hz`` on a separate ``image`` connection, hands each processed feedback to the source,
and measures the round trip from each feedback's echo of the headset timestamp (``t`` is the
simulator's ``time.monotonic_ns``). It reports its last round trip in each sample (``rtt_us``),
as a real headset should. It reconnects by itself, waiting longer after each failed attempt
(``reconnect_delay_s``), when the link breaks, the server goes away, or the link stalls (samples
sent but nothing received for ``stall_s``). Samples go out on a fixed frame grid like a
headset's vsync: a frame missed in a stall is skipped, never sent in a burst. Replies marked
``superseded`` (the console never processed that sample) are counted and timed apart; they are
not round trips and are not handed to the source (they repeat old content). A server frame that
does not decode is counted (``errors["bad_server_frame"]``) and skipped.
"""

from __future__ import annotations

import asyncio
import contextlib
import ssl
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake

from hal.quest import protocol as p
from hal.quest.feedback import decode_feedback
from hal.quest.sources import SampleSource, as_source
from hal.quest.tls import client_context
from hal.types import EgocentricImage

#: First wait [s] before reconnecting; it doubles after each failed attempt up to the maximum.
RECONNECT_DELAY_S = 0.2
RECONNECT_MAX_S = 5.0
#: Samples sent but no frame received for this long [s]: the link has stalled; reconnect.
STALL_S = 5.0
DRAIN_S = 0.5
MAX_PENDING = 256
MAX_RTT_KEPT = 1_000_000


def next_frame_ns(deadline_ns: int, period_ns: int, now_ns: int) -> int:
    """The frame after ``deadline_ns`` on its grid (``deadline_ns + k * period_ns``) that is at
    least half a period after ``now_ns``: frames missed in a stall are skipped, so two samples
    never go out closer than half a period (a headset renders on vsync; it never bursts)."""
    nxt = deadline_ns + period_ns
    short = now_ns + period_ns // 2 - nxt
    if short > 0:
        nxt += -(-short // period_ns) * period_ns
    return nxt


def reconnect_delay_s(failures: int) -> float:
    """Wait [s] before the next connection attempt after ``failures`` failed ones in a row."""
    return min(RECONNECT_MAX_S, RECONNECT_DELAY_S * 2.0 ** max(failures - 1, 0))


class _StalledError(Exception):
    """Samples went out but nothing came back for ``stall_s``: drop the link and reconnect."""


class SimulatorRefusedError(RuntimeError):
    """The server refused the handshake (token, version); the simulator stops."""


@dataclass
class SimulatorStats:
    """What the simulator saw. feedback: samples answered with a processed feedback; rtt_ms:
    their round trips [ms] (sample sent → its feedback back). superseded: samples answered
    ``superseded`` (replaced before the console read them); superseded_rtt_ms: those replies'
    delays [ms]. lost: samples sent that never got any reply (sent = feedback + superseded +
    lost once drained). errors: error replies by code (``bad_server_frame``: frames that did
    not decode). connects: handshakes that succeeded; stalls: links dropped as stalled.
    """

    sent: int = 0
    images_sent: int = 0
    feedback: int = 0
    superseded: int = 0
    lost: int = 0
    connects: int = 0
    stalls: int = 0
    errors: Counter[str] = field(default_factory=Counter)
    rtt_ms: list[float] = field(default_factory=list)
    superseded_rtt_ms: list[float] = field(default_factory=list)
    done: str = ""

    def percentile(self, q: float) -> float | None:
        return float(np.percentile(self.rtt_ms, q)) if self.rtt_ms else None


class HeadsetSimulator:
    """A headset on a thread: ``start()``, ``wait()``/``stop()``, then read ``stats``.

    url: ws:// or wss:// link URL (``HeadsetServer.url``). token: pairing token. source: a
    SampleSource, MockWorld or callable (see hal.quest.sources). seconds: stop after this long
    (None: when the source ends). cafile: certificate to trust for wss. images: send JPEGs.
    dt_s: source time advanced per sample [s] (default 1/rate_hz; smaller than the period plays
    the source faster than real time). Images are rendered in a worker thread and skipped while
    the previous one is still rendering, so a slow renderer lowers the image rate, not the poses'.
    reconnect: reconnect after a broken or stalled link (else stop with the error). stall_s: how
    long [s] samples may go unanswered by any frame before the link counts as stalled.
    """

    def __init__(
        self,
        url: str,
        token: str,
        source: Any,
        *,
        rate_hz: float = 90.0,
        image_rate_hz: float = 10.0,
        dt_s: float | None = None,
        seconds: float | None = None,
        cafile: str | None = None,
        images: bool = True,
        reconnect: bool = True,
        stall_s: float = STALL_S,
        client: str = "armimic-headset-sim",
    ) -> None:
        self.url, self.token, self.client = url, token, client
        self.source: SampleSource = as_source(source)
        if rate_hz <= 0 or image_rate_hz <= 0:
            raise ValueError(f"rates must be > 0 Hz, got {rate_hz} and {image_rate_hz}")
        if not stall_s > 0:
            raise ValueError(f"stall_s must be > 0 s, got {stall_s}")
        self.stall_s = stall_s
        self.rate_hz, self.image_rate_hz, self.seconds = rate_hz, image_rate_hz, seconds
        self.dt_s = dt_s if dt_s is not None else 1.0 / rate_hz
        self.images, self.reconnect = images, reconnect
        self._ssl: ssl.SSLContext | None = client_context(cafile) if cafile else None
        self.stats = SimulatorStats()
        self._pending: dict[int, int] = {}
        self._seq = {"pose": 0, "image": 0}  # per channel, continued across reconnects
        self._last_rtt_us: int | None = None
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._t_end: float | None = None
        self._ws: ClientConnection | None = None
        self._last_rx_ns = 0
        self.error: BaseException | None = None

    # --- thread -----------------------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="headset-sim", daemon=True)
        self._thread.start()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait until the simulator finished; True when it did."""
        if self._thread is None:
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        if self._loop is not None and self._stop is not None:
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._stop.set)
        self.wait(timeout_s)

    def run(self) -> SimulatorStats:
        """Run in the calling thread until done; returns the stats."""
        self._run()
        if self.error is not None:
            raise self.error
        return self.stats

    def drop_connection(self) -> None:
        """Break the pose connection abruptly (tests the reconnect path)."""
        if self._loop is not None and self._ws is not None:
            ws = self._ws
            self._loop.call_soon_threadsafe(lambda: ws.transport.abort())

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # kept for the caller; the thread ends cleanly
            self.error = exc
            self.stats.done = self.stats.done or f"error: {exc}"

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._t_end = None if self.seconds is None else time.monotonic() + self.seconds
        tasks = [asyncio.create_task(self._pose_loop())]
        if self.images:
            tasks.append(asyncio.create_task(self._image_loop()))
        try:
            await tasks[0]
        finally:
            self._stop.set()
            for task in tasks[1:]:
                await task
        self.stats.lost += len(self._pending)
        self._pending.clear()

    # --- connections ------------------------------------------------------------------------------

    async def _open(self, channel: str) -> ClientConnection:
        ws = await connect(self.url, ssl=self._ssl, compression=None, max_size=p.MAX_FRAME_BYTES,
                           open_timeout=5)  # fmt: skip
        self._seq[channel] += 1
        try:
            await ws.send(p.encode_hello(self._seq[channel], time.monotonic_ns(), self.token,
                                         channel, self.client))  # fmt: skip
            reply = p.decode_server(await asyncio.wait_for(ws.recv(), 5.0))  # type: ignore[arg-type]
        except (ConnectionClosed, TimeoutError):
            ws.transport.abort()
            raise
        if reply["type"] != "welcome":
            await ws.close()
            self.stats.errors[str(reply.get("code"))] += 1
            raise SimulatorRefusedError(f"{channel} handshake refused: {reply.get('message')}")
        self.stats.connects += 1
        return ws

    async def _with_reconnect(self, channel: str, body: Any) -> None:
        assert self._stop is not None
        failures = 0
        while not self._stop.is_set():
            if self._t_end is not None and time.monotonic() >= self._t_end:
                self.stats.done = self.stats.done or "time elapsed"
                return
            if failures:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), reconnect_delay_s(failures))
                if self._stop.is_set():
                    break
            try:
                ws = await self._open(channel)
            except (OSError, InvalidHandshake, ConnectionClosed, TimeoutError):
                if not self.reconnect:
                    raise
                failures += 1
                continue
            failures = 1  # a link that just broke: wait the shortest delay, not none
            try:
                if await body(ws):
                    return
            except (ConnectionClosed, _StalledError) as exc:
                if not self.reconnect:
                    raise
                if isinstance(exc, _StalledError):
                    self.stats.stalls += 1
                    ws.transport.abort()  # a stalled peer would hold a closing handshake
            finally:
                await ws.close()

    async def _pose_loop(self) -> None:
        await self._with_reconnect("pose", self._pose_session)

    async def _image_loop(self) -> None:
        await self._with_reconnect("image", self._image_session)

    async def _pose_session(self, ws: ClientConnection) -> bool:
        """Send samples until done (True) or the connection breaks (ConnectionClosed)."""
        assert self._stop is not None
        self._ws = ws
        receiver = asyncio.create_task(self._receive(ws))
        period_ns = round(1e9 / self.rate_hz)
        stall_ns = round(self.stall_s * 1e9)
        t_end = self._t_end
        deadline = self._last_rx_ns = time.monotonic_ns()
        try:
            while not self._stop.is_set():
                if receiver.done():
                    receiver.result()
                    raise ConnectionClosed(None, None)
                if self._pending and time.monotonic_ns() - self._last_rx_ns > stall_ns:
                    raise _StalledError(f"nothing received for {self.stall_s} s")
                sample = self.source.next_sample(self.dt_s)
                if sample is None or (t_end is not None and time.monotonic() >= t_end):
                    self.stats.done = "source finished" if sample is None else "time elapsed"
                    await self._drain()
                    return True
                self._seq["pose"] += 1
                t = time.monotonic_ns()
                frame = p.encode_sample(self._seq["pose"], t, sample.T_head, sample.T_wrist,
                                        sample.hand_joints, sample.hand_confidence,
                                        sample.controller, self._last_rtt_us)  # fmt: skip
                # pending before the send: its reply may be read while the send still awaits
                self._pending[t] = self._seq["pose"]
                if len(self._pending) > MAX_PENDING:  # no answer for ~3 s: count it lost
                    del self._pending[next(iter(self._pending))]
                    self.stats.lost += 1
                self.stats.sent += 1
                await self._send(ws, frame)
                now = time.monotonic_ns()
                deadline = next_frame_ns(deadline, period_ns, now)
                await asyncio.sleep((deadline - now) / 1e9)
            self.stats.done = self.stats.done or "stopped"
            return True
        finally:
            receiver.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                await receiver

    async def _send(self, ws: ClientConnection, frame: bytes) -> None:
        """Send one frame; a peer that stops reading fills the buffers and the send waits for
        room, so a send that takes longer than ``stall_s`` is a stall."""
        try:
            await asyncio.wait_for(ws.send(frame), self.stall_s)
        except TimeoutError:
            raise _StalledError(f"a frame could not be sent within {self.stall_s} s") from None

    async def _drain(self) -> None:
        deadline = time.monotonic() + DRAIN_S
        while self._pending and time.monotonic() < deadline:
            await asyncio.sleep(0.01)

    async def _receive(self, ws: ClientConnection) -> None:
        async for data in ws:
            now = self._last_rx_ns = time.monotonic_ns()
            try:
                msg = p.decode_server(data)  # type: ignore[arg-type]
                if msg["type"] == "error":
                    self.stats.errors[str(msg.get("code"))] += 1
                elif msg["type"] == "feedback":
                    self._on_feedback(msg, now)
            except (p.ProtocolError, ValueError, TypeError):  # a bad frame costs that frame
                self.stats.errors["bad_server_frame"] += 1

    def _on_feedback(self, msg: dict[str, Any], now: int) -> None:
        """Account one feedback frame and hand what the console answered to the source."""
        feedback = decode_feedback(msg)
        echo = int(msg.get("echo_t", -1))
        first = self._pending.pop(echo, None) is not None  # else a repeat (e.g. "stale")
        if msg.get("superseded") is True:  # the console never processed that sample
            if first:
                self.stats.superseded += 1
                if len(self.stats.superseded_rtt_ms) < MAX_RTT_KEPT:
                    self.stats.superseded_rtt_ms.append((now - echo) / 1e6)
            return
        if first:
            self._round_trip(echo, now)
        self.source.on_feedback(feedback)

    def _round_trip(self, echo: int, now: int) -> None:
        """Account the processed answer to the sample sent at ``echo`` [ns] (received at
        ``now`` [ns])."""
        rtt = now - echo
        self._last_rtt_us = rtt // 1000
        self.stats.feedback += 1
        if len(self.stats.rtt_ms) < MAX_RTT_KEPT:
            self.stats.rtt_ms.append(rtt / 1e6)

    async def _image_session(self, ws: ClientConnection) -> bool:
        assert self._stop is not None and self._loop is not None
        period_ns = round(1e9 / self.image_rate_hz)
        deadline = time.monotonic_ns()
        while not self._stop.is_set():
            seq = self._seq["image"] + 1
            frame = await self._loop.run_in_executor(None, self._render_image, seq)
            if frame is not None:
                self._seq["image"] = seq
                await self._send(ws, frame)
                self.stats.images_sent += 1
            now = time.monotonic_ns()
            deadline = next_frame_ns(deadline, period_ns, now)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), (deadline - now) / 1e9)
        return True

    def _render_image(self, seq: int) -> bytes | None:
        """The next image frame, rendered and encoded in a worker thread (off the pose path)."""
        image = self.source.next_image()
        if image is None:
            return None
        jpeg = image.jpeg if isinstance(image, EgocentricImage) else image
        T_head = image.T_head if isinstance(image, EgocentricImage) else None
        return p.encode_image(seq, time.monotonic_ns(), jpeg, T_head)
