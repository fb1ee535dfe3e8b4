"""HeadsetServer: the protocol-v1 WebSocket server, run by asyncio in a background thread.

Two kinds of connection on one port, told apart by their ``hello``: ``pose`` (samples in, feedback
and errors out) and ``image`` (JPEG frames in), so images never delay poses. Latest wins: only the
newest sample and image are kept; a sample replaced before the session engine read it is answered
at once by the server itself (the newest feedback again, marked ``superseded``), so every sample
gets one reply and nothing queues. Every bad message gets an ``error`` reply, is counted, and is
never passed on. Public methods are thread-safe; the session engine calls them from its own thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import logging
import secrets
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode
from websockets.http11 import Request, Response

from hal.errors import DeviceConnectionError, DeviceNotConnectedError
from hal.quest import protocol as p
from hal.quest.config import QuestConfig
from hal.quest.feedback import feedback_message, not_answered_message
from hal.quest.health import HeadsetLinkHealth
from hal.quest.static import ModelProvider, StaticSite
from hal.quest.store import LatestStore
from hal.quest.tls import generate_certificate, server_context
from hal.types import EgocentricImage, Feedback, HeadsetSample

log = logging.getLogger(__name__)

#: Feedback is dropped (and counted) rather than queued when this much is unsent [bytes].
FEEDBACK_BUFFER_LIMIT = 64 * 1024
DEFAULT_CERT_DIR = "~/.config/armimic/certs"
CLOSE_TIMEOUT_S = 1.0


def lan_address() -> str:
    """This machine's address on its default route (what a headset on the LAN dials), else
    127.0.0.1. A UDP connect sends nothing; it only picks the outgoing interface."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.connect(("10.254.254.254", 1))
            return str(sock.getsockname()[0])
        except OSError:
            return "127.0.0.1"


class _RefusedError(Exception):
    """The handshake failed: send ``error``, then close with ``close_code``."""

    def __init__(self, error: p.ProtocolError, close_code: int) -> None:
        super().__init__(error.message)
        self.error, self.close_code = error, close_code


@dataclass(eq=False)
class _Conn:
    """One authenticated connection: its channel, last accepted seq and outgoing seq."""

    ws: ServerConnection
    channel: str
    last_seq: int | None = None
    out_seq: int = 0

    def next_seq(self) -> int:
        self.out_seq += 1
        return self.out_seq


class HeadsetServer:
    """WebSocket server of headset link protocol v1 (docs/protocol.md).

    config: bind address, port, token, TLS. model: callable returning the JSON served at
    ``/model.json`` (the WebXR page's robot description). ``start()`` binds and returns once the
    server listens; ``stop()`` closes every connection. ``token`` is fixed for one start.
    """

    def __init__(self, config: QuestConfig | None = None, *, model: ModelProvider | None = None):
        self.config = config or QuestConfig()
        self._site = StaticSite(self.config.static_dir, model)
        self._store: LatestStore[_Conn] = LatestStore(self.config.stale_ms, lambda: self.running)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop: asyncio.Event | None = None
        self._sending: set[asyncio.Future[None]] = set()
        #: The newest feedback map the engine sent (event-loop thread only): what a superseded
        #: sample's reply repeats; before any, "not answered yet" (hal.quest.feedback).
        self._last_feedback: dict[str, Any] = not_answered_message()
        self._port = self.config.port
        self.token = self.config.token or ""
        self.session = ""
        self.cert_path: Path | None = None

    # --- lifecycle --------------------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Bind and serve in a background thread; raises DeviceConnectionError if it cannot bind."""
        if self.running:
            raise DeviceConnectionError("headset server is already running")
        # hex: 128 bits that never start with '-' (a token is typed as a CLI argument too)
        self.token = self.config.token or secrets.token_hex(16)
        self.session = secrets.token_hex(4)
        self._store = LatestStore(self.config.stale_ms, lambda: self.running)
        self._last_feedback = not_answered_message()
        ready = threading.Event()
        failure: list[BaseException] = []
        self._thread = threading.Thread(
            target=self._run, args=(ready, failure), name="headset-server", daemon=True
        )
        self._thread.start()
        ready.wait()
        if failure:
            self._thread.join()
            self._thread = None
            raise DeviceConnectionError(
                f"headset server cannot listen on {self.config.bind}:{self.config.port}: "
                f"{failure[0]}"
            ) from failure[0]

    def stop(self, timeout_s: float = 5.0) -> None:
        """Close every connection and the listening socket; idempotent."""
        if self._loop is not None and self._stop is not None and self.running:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._thread = None
        self._store.wake()

    def _run(self, ready: threading.Event, failure: list[BaseException]) -> None:
        try:
            asyncio.run(self._main(ready))
        except BaseException as exc:  # the thread must not die silently
            if ready.is_set():
                log.exception("headset server stopped unexpectedly")
            else:
                failure.append(exc)  # start() raises it
        finally:
            ready.set()

    async def _main(self, ready: threading.Event) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        ssl_ctx = None
        if self.config.tls:
            cert, key = generate_certificate(self.config.cert_dir or DEFAULT_CERT_DIR,
                                             [self.config.bind, lan_address()])  # fmt: skip
            self.cert_path = cert
            ssl_ctx = server_context(cert, key)
        server: Server
        async with serve(
            self._handle,
            self.config.bind,
            self.config.port,
            process_request=self._process_request,
            max_size=p.MAX_HELLO_BYTES,  # raised per connection once its hello is accepted
            compression=None,
            ping_interval=self.config.ping_interval_s,
            ping_timeout=max(10.0, 3 * self.config.ping_interval_s),
            ssl=ssl_ctx,
            close_timeout=CLOSE_TIMEOUT_S,  # bounds stop() when an HTTP client keeps its socket
        ) as server:
            self._port = server.sockets[0].getsockname()[1]
            ready.set()
            await self._stop.wait()

    def _process_request(self, _conn: ServerConnection, request: Request) -> Response | None:
        return self._site(request)

    # --- addresses --------------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The bound port (the real one when the config asked for port 0)."""
        return self._port

    def _host(self) -> str:
        host = self.config.bind
        if host in ("0.0.0.0", "::"):
            host = lan_address()
        return f"[{host}]" if ":" in host else host

    @property
    def url(self) -> str:
        """WebSocket URL of the link (ws:// or wss://)."""
        return f"{'wss' if self.config.tls else 'ws'}://{self._host()}:{self.port}{p.WS_PATH}"

    @property
    def page_url(self) -> str:
        """URL of the WebXR page with the pairing token, for the operator (text or QR code)."""
        scheme = "https" if self.config.tls else "http"
        return f"{scheme}://{self._host()}:{self.port}/?token={self.token}"

    # --- connections ------------------------------------------------------------------------------

    async def _send(self, ws: ServerConnection, data: bytes) -> None:
        with contextlib.suppress(ConnectionClosed):
            await ws.send(data)

    async def _reject(self, conn: _Conn | ServerConnection, err: p.ProtocolError) -> None:
        ws = conn.ws if isinstance(conn, _Conn) else conn
        seq = conn.next_seq() if isinstance(conn, _Conn) else 0
        self._store.reject(err.code, err.message)
        await self._send(ws, p.encode_error(seq, time.monotonic_ns(), err.code, err.message,
                                            err.ref_seq))  # fmt: skip

    async def _refuse(self, ws: ServerConnection, err: p.ProtocolError, close_code: int) -> None:
        await self._reject(ws, err)
        self._store.count("refused")
        await ws.close(close_code, err.code)

    def _check_hello(self, data: bytes | str) -> p.Hello:
        """The decoded hello, or _RefusedError with the error to send and the close code."""
        try:
            hello = p.decode(data, p.MAX_MESSAGE_BYTES["pose"])
        except p.ProtocolError as bad:
            raise _RefusedError(bad, p.CLOSE_BAD_HANDSHAKE) from None
        if not isinstance(hello, p.Hello):
            err = p.ProtocolError("not_authenticated", "the first message must be a hello",
                                  hello.seq)  # fmt: skip
            raise _RefusedError(err, p.CLOSE_UNAUTHORIZED)
        if hello.protocol not in p.SUPPORTED_VERSIONS:
            supported = list(p.SUPPORTED_VERSIONS)
            err = p.ProtocolError(
                "unsupported_version",
                f"protocol {hello.protocol}; supported: {supported}",
                hello.seq,
            )
            raise _RefusedError(err, p.CLOSE_UNSUPPORTED_VERSION)
        if not hmac.compare_digest(hello.token.encode(), self.token.encode()):
            what = "missing" if not hello.token else "wrong"
            err = p.ProtocolError("unauthorized", f"{what} pairing token", hello.seq)
            raise _RefusedError(err, p.CLOSE_UNAUTHORIZED)
        return hello

    async def _handshake(self, ws: ServerConnection) -> _Conn | None:
        try:
            hello = self._check_hello(await asyncio.wait_for(ws.recv(), p.HANDSHAKE_TIMEOUT_S))
        except TimeoutError:
            err = p.ProtocolError("handshake_timeout", f"no hello within {p.HANDSHAKE_TIMEOUT_S} s")
            await self._refuse(ws, err, p.CLOSE_HANDSHAKE_TIMEOUT)
            return None
        except _RefusedError as refusal:
            await self._refuse(ws, refusal.error, refusal.close_code)
            return None
        # The frame parser reads this limit before each frame it starts, and a client sends
        # nothing more before its welcome: from here on the connection takes full-size frames.
        ws.protocol.max_message_size = p.MAX_FRAME_BYTES
        conn = _Conn(ws, hello.channel, last_seq=hello.seq)
        await self._send(ws, p.encode_welcome(conn.next_seq(), time.monotonic_ns(), hello.channel,
                                              self.session, int(self.config.stale_ms)))  # fmt: skip
        return conn

    async def _handle(self, ws: ServerConnection) -> None:
        try:
            conn = await self._handshake(ws)
        except ConnectionClosed as closed:  # the client left, or sent a frame above the limit
            if closed.sent is not None and closed.sent.code == CloseCode.MESSAGE_TOO_BIG:
                self._store.count("refused")
            return
        if conn is None:
            return
        self._store.opened(conn, conn.channel)
        log.info("headset %s connection from %s", conn.channel, ws.remote_address)
        try:
            async for data in ws:
                await self._on_message(conn, data)
        except ConnectionClosed:
            pass
        finally:
            self._store.closed(conn)

    async def _on_message(self, conn: _Conn, data: bytes | str) -> None:
        t_ns = time.monotonic_ns()
        try:
            msg = p.decode(data, p.MAX_MESSAGE_BYTES[conn.channel])
            self._check_order(conn, msg)
            if isinstance(msg, p.SampleMessage):
                self._store_sample(conn, msg, t_ns)
            elif isinstance(msg, p.ImageMessage):
                self._store_image(msg, t_ns)
        except p.ProtocolError as err:
            await self._reject(conn, err)
        except Exception as exc:  # a bug must cost one message, never the server
            log.exception("headset message handling failed")
            await self._reject(conn, p.ProtocolError("internal_error", type(exc).__name__))

    @staticmethod
    def _check_order(conn: _Conn, msg: p.Message) -> None:
        expected = {"pose": p.SampleMessage, "image": p.ImageMessage}[conn.channel]
        if not isinstance(msg, expected):
            raise p.ProtocolError(
                "wrong_channel",
                f"{type(msg).__name__} not allowed on a {conn.channel} connection",
                msg.seq,
            )
        if conn.last_seq is not None and msg.seq <= conn.last_seq:
            raise p.ProtocolError(
                "out_of_order", f"seq {msg.seq} <= last accepted {conn.last_seq}", msg.seq
            )

    def _store_sample(self, conn: _Conn, msg: p.SampleMessage, t_ns: int) -> None:
        gap = 0 if conn.last_seq is None else msg.seq - conn.last_seq - 1
        conn.last_seq = msg.seq
        sample = HeadsetSample(
            seq=msg.seq, headset_t_ns=msg.t, t_ns=t_ns, T_head=msg.T_head, T_wrist=msg.T_wrist,
            hand_joints=msg.hand_joints, hand_confidence=msg.confidence, controller=msg.controller,
        )  # fmt: skip
        superseded = self._store.put_sample(conn, sample, msg.rtt_us, gap)
        if msg.camera is not None:
            self._store.camera_reported(msg.camera)
        if superseded is not None:
            self._answer_superseded(*superseded)

    def _answer_superseded(self, sample: HeadsetSample, conn: _Conn) -> None:
        """Reply to a sample the engine never read: the newest feedback again, not processed."""
        msg = {**self._last_feedback, "echo_seq": sample.seq, "echo_t": sample.headset_t_ns,
               "superseded": True}  # fmt: skip
        self._write_feedback(conn, msg)

    def _store_image(self, msg: p.ImageMessage, t_ns: int) -> None:
        self._store.put_image(EgocentricImage(
            seq=msg.seq, headset_t_ns=msg.t, t_ns=t_ns, jpeg=msg.jpeg, T_head=msg.T_head,
            intrinsics=msg.intrinsics, T_head_cam=msg.T_head_cam,
        ))  # fmt: skip

    # --- consumer side (any thread) ---------------------------------------------------------------

    def _require_running(self) -> None:
        if not self.running:
            raise DeviceNotConnectedError("headset server is not running; call start() first")

    def read_latest(self, max_age_s: float = 0.1) -> HeadsetSample:
        """Newest sample no older than ``max_age_s`` [s], waiting up to that long for one."""
        self._require_running()
        return self._store.latest(max_age_s)

    def read_next(self, timeout_s: float = 0.1) -> HeadsetSample | None:
        """The newest sample not yet read, waiting up to ``timeout_s`` [s]; None if none came."""
        self._require_running()
        return self._store.next(timeout_s)

    def read_image(self, max_age_s: float = 0.5) -> EgocentricImage | None:
        """Newest egocentric image no older than ``max_age_s`` [s], or None."""
        self._require_running()
        return self._store.image(max_age_s)

    def send_feedback(self, feedback: Feedback) -> bool:
        """Answer the last sample read (on its connection, echoing its seq and headset time).

        It also becomes what the server repeats to samples superseded from now on.

        Returns False (and counts it) when there is nothing to answer, its connection is gone,
        or the headset is not keeping up.
        """
        self._require_running()
        answered = self._store.answered()
        if answered is None:
            self._store.count("feedback_dropped")
            return False
        sample, conn, open_conn = answered
        msg = feedback_message(0, 0, sample.seq, sample.headset_t_ns, feedback)
        loop = self._loop
        if loop is None or not open_conn:
            self._store.count("feedback_dropped")
            return False
        loop.call_soon_threadsafe(self._send_feedback, conn, msg, sample.t_ns)
        return True

    def _send_feedback(self, conn: _Conn, msg: dict[str, Any], received_ns: int) -> None:
        self._last_feedback = msg  # in loop order: a later superseded reply repeats this one
        written = self._write_feedback(conn, msg)
        if written is not None:
            self._store.feedback_written(written - received_ns)

    def _write_feedback(self, conn: _Conn, msg: dict[str, Any]) -> int | None:
        """Stamp ``msg`` with the connection's seq and the time and send it; returns that time
        [ns], or None (counted as dropped) when the connection is gone or not keeping up."""
        transport = conn.ws.transport
        if (transport is None or transport.is_closing()
                or transport.get_write_buffer_size() > FEEDBACK_BUFFER_LIMIT):  # fmt: skip
            self._store.count("feedback_dropped")
            return None
        now = time.monotonic_ns()
        frame = p.pack({**msg, "seq": conn.next_seq(), "t": now})
        task = asyncio.ensure_future(self._send(conn.ws, frame))
        self._sending.add(task)  # a reference until it is done, or asyncio may drop it
        task.add_done_callback(self._sending.discard)
        return now

    @property
    def stale(self) -> bool:
        """True when no sample arrived for longer than ``stale_ms`` (or none ever)."""
        return self._store.stale

    def health(self) -> HeadsetLinkHealth:
        """A snapshot of rate, round trip, jitter, counters and staleness."""
        newest = self._store.newest_conn()
        ping = newest.ws.latency if newest is not None else None
        conns = self._store.open_conns()
        return self._store.snapshot(
            sum(c.channel == "pose" for c in conns),
            sum(c.channel == "image" for c in conns),
            ping or None,
        )
