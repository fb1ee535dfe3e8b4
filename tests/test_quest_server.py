"""The live link server on loopback: handshake, rejections, latest-wins, stale, reconnect."""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import math
import os
import socket
import struct
import threading
import time
import tracemalloc
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request
from websockets.sync.client import ClientConnection, connect

from hal.errors import DeviceNotConnectedError, DeviceTimeoutError
from hal.mock.world import MockWorld, WorldConfig
from hal.quest import protocol as p
from hal.quest.config import QuestConfig
from hal.quest.server import HeadsetServer
from hal.quest.simulator import (
    RECONNECT_DELAY_S,
    RECONNECT_MAX_S,
    HeadsetSimulator,
    reconnect_delay_s,
)
from hal.quest.sources import ScriptedOperator
from hal.quest.static import StaticSite
from hal.quest.tls import client_context
from hal.types import Feedback, FeedbackState, RecordingState
from tests.polling import wait_until
from tests.test_quest_protocol import frames, valid_sample

TOKEN = "test-token-123"


@pytest.fixture
def server() -> Iterator[HeadsetServer]:
    srv = HeadsetServer(QuestConfig(port=0, token=TOKEN, stale_ms=80.0), model=lambda: {"dh": 1})
    srv.start()
    yield srv
    srv.stop()


def recv(ws: ClientConnection) -> dict[str, Any]:
    return p.decode_server(ws.recv(timeout=5))  # type: ignore[arg-type]


@contextlib.contextmanager
def paired(server: HeadsetServer, channel: str = "pose",
           max_queue: int | None = 16) -> Iterator[ClientConnection]:  # fmt: skip
    with connect(server.url, compression=None, max_queue=max_queue) as ws:
        ws.send(p.encode_hello(0, 0, TOKEN, channel))
        assert recv(ws)["type"] == "welcome"
        yield ws


@pytest.mark.parametrize(
    ("hello", "code", "close"),
    [
        ({"token": "wrong-token"}, "unauthorized", p.CLOSE_UNAUTHORIZED),
        ({"token": ""}, "unauthorized", p.CLOSE_UNAUTHORIZED),
        ({"protocol": 2}, "unsupported_version", p.CLOSE_UNSUPPORTED_VERSION),
    ],
)
def test_handshake_refused(server: HeadsetServer, hello: dict[str, Any], code: str,
                           close: int) -> None:  # fmt: skip
    msg = {"type": "hello", "seq": 0, "t": 0, "protocol": 1, "token": TOKEN, "channel": "pose"}
    with connect(server.url) as ws:
        ws.send(p.pack({**msg, **hello}))
        reply = recv(ws)
        assert (reply["type"], reply["code"]) == ("error", code)
        with pytest.raises(ConnectionClosed) as info:
            ws.recv(timeout=5)
        assert info.value.rcvd is not None and info.value.rcvd.code == close
    assert server.health().refused == 1


def test_nothing_accepted_before_hello(server: HeadsetServer) -> None:
    with connect(server.url) as ws:
        ws.send(p.pack(valid_sample()))
        assert recv(ws)["code"] == "not_authenticated"
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=5)
    with connect(server.url) as ws:
        ws.send(p.pack({k: v for k, v in valid_sample().items() if k != "token"} | {"type": "hi"}))
        assert recv(ws)["code"] == "unknown_type"
    assert server.health().samples == 0
    with pytest.raises(DeviceTimeoutError):
        server.read_latest(0.01)


def test_sample_feedback_round_trip(server: HeadsetServer) -> None:
    with paired(server) as ws:
        ws.send(p.pack(valid_sample(seq=1)))
        sample = server.read_latest(1.0)
        assert (sample.seq, sample.headset_t_ns, sample.controller.y) == (1, 1_000_000, True)
        assert sample.hand_joints is not None and sample.hand_joints.shape == (25, 3)
        assert server.send_feedback(Feedback(FeedbackState.INFEASIBLE, q=np.zeros(6),
                                             reason="speed_limit",
                                             recording=RecordingState.RECORDING))  # fmt: skip
        reply = recv(ws)
        assert (reply["type"], reply["echo_seq"], reply["echo_t"]) == ("feedback", 1, 1_000_000)
        assert (reply["state"], reply["reason"], reply["recording"]) == (
            "infeasible", "speed_limit", "recording")  # fmt: skip


BAD: list[tuple[str | bytes, str]] = [
    ("text", "bad_frame"),
    (b"\x93\x01\x02", "bad_frame"),
    (p.pack(valid_sample(seq=5, confidence=math.nan)), "non_finite"),
    (p.pack(valid_sample(seq=6, wrist=b"123")), "bad_message"),
    (p.pack(valid_sample(seq=7, type="dance")), "unknown_type"),
    (p.pack({"type": "image", "seq": 8, "t": 1, "jpeg": b"\xff\xd8\xff\xd9"}), "wrong_channel"),
    (p.pack(valid_sample(seq=9, padding=b"\x00" * 20_000)), "too_large"),
    (p.encode_hello(10, 0, TOKEN, "pose"), "wrong_channel"),
]


def test_every_bad_message_answered_counted_not_passed_on(server: HeadsetServer) -> None:
    with paired(server) as ws:
        ws.send(p.pack(valid_sample(seq=3)))
        first = server.read_latest(1.0)
        for data, code in BAD:
            ws.send(data)
            reply = recv(ws)
            assert (reply["type"], reply["code"]) == ("error", code), data[:40]
        ws.send(p.pack(valid_sample(seq=2)))
        assert recv(ws)["code"] == "out_of_order"
        ws.send(p.pack(valid_sample(seq=11)))
        assert wait_until(lambda: server.health().samples == 2)
    health = server.health()
    assert health.rejected == len(BAD) + 1
    assert health.rejected_by_code["out_of_order"] == 1
    assert server.read_latest(1.0).seq == 11 and first.seq == 3


def test_oversized_frame_closes_and_server_survives(server: HeadsetServer) -> None:
    with paired(server) as ws:
        ws.send(b"\x00" * (p.MAX_FRAME_BYTES + 1))
        with pytest.raises(ConnectionClosed) as info:
            while True:
                ws.recv(timeout=5)
        assert info.value.rcvd is not None and info.value.rcvd.code == 1009
    with paired(server) as ws:
        ws.send(p.pack(valid_sample(seq=1)))
        assert server.read_latest(1.0).seq == 1


@pytest.fixture(scope="module")
def fuzz_server() -> Iterator[HeadsetServer]:
    srv = HeadsetServer(QuestConfig(port=0, token=TOKEN))
    srv.start()
    yield srv
    srv.stop()


@settings(
    max_examples=100,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(batch=st.lists(frames, min_size=1, max_size=15))  # fmt: skip
def test_live_fuzz_never_breaks_the_server(fuzz_server: HeadsetServer, batch: list[Any]) -> None:
    """Generated frames through a paired connection: each is accepted or answered with an error
    and counted; a valid sample afterwards still gets through."""
    server = fuzz_server
    before = server.health()
    with paired(server, max_queue=None) as ws:  # keep reading the error replies
        for data in batch:
            ws.send(data)
        ws.send(p.pack(valid_sample(seq=2**62, t=1)))

        def settled() -> bool:
            h = server.health()
            return h.rejected + h.samples == before.rejected + before.samples + len(batch) + 1

        assert wait_until(settled)
        assert server.read_latest(5.0).seq == 2**62
    assert "internal_error" not in server.health().rejected_by_code


def test_latest_wins_counts_superseded(server: HeadsetServer) -> None:
    with paired(server, max_queue=None) as ws:
        for seq in range(1, 21):
            ws.send(p.pack(valid_sample(seq=seq)))
        assert wait_until(lambda: server.health().samples == 20)
        assert server.read_next(1.0).seq == 20  # type: ignore[union-attr]
        assert server.read_next(0.01) is None
        assert server.health().superseded == 19
        assert [recv(ws)["echo_seq"] for _ in range(19)] == list(range(1, 20))


Q_FB = [0.1, -1.2, 1.3, -1.4, -1.5, 0.6]
#: The fields a superseded reply copies from the newest feedback (all but seq, t and echo).
CONTENT = ("q", "state", "reason", "solution", "n_solutions", "recording", "base", "held",
           "gripper", "text")  # fmt: skip


def content(reply: dict[str, Any]) -> dict[str, Any]:
    return {k: reply.get(k) for k in CONTENT}


def test_superseded_samples_answered_at_once_with_the_newest_feedback(
    server: HeadsetServer,
) -> None:
    """Latest wins, yet every sample gets exactly one reply: the ones nobody read are answered
    by the server, flagged, with the newest feedback (before any: "not answered yet")."""
    with paired(server, max_queue=None) as ws:
        for seq in (1, 2, 3):
            ws.send(p.pack(valid_sample(seq=seq)))
        early = [recv(ws), recv(ws)]  # 1 and 2 were replaced before anyone read them
        assert [(r["type"], r["echo_seq"], r["echo_t"], r["superseded"]) for r in early] == [
            ("feedback", 1, 1_000_000, True), ("feedback", 2, 2_000_000, True)]  # fmt: skip
        for r in early:
            assert (r["state"], r["reason"], r["q"], r["solution"], r["n_solutions"],
                    r["recording"]) == ("infeasible", None, None, 0, 0, "idle")  # fmt: skip
            assert r["text"] == "waiting for the console" and "base" not in r
        assert server.read_next(1.0).seq == 3  # type: ignore[union-attr]
        assert server.send_feedback(Feedback(FeedbackState.TRACKING, q=np.asarray(Q_FB),
                                             solution_index=1, n_solutions=4,
                                             recording=RecordingState.RECORDING, gripper=0.5,
                                             T_track_base=np.eye(4), text="ok"))  # fmt: skip
        processed = recv(ws)
        assert processed["echo_seq"] == 3 and "superseded" not in processed
        assert (processed["state"], processed["solution"], processed["text"]) == (
            "tracking",
            2,
            "ok",
        )

        for seq in range(4, 54):  # a burst while nobody reads
            ws.send(p.pack(valid_sample(seq=seq)))
        burst = [recv(ws) for _ in range(49)]
        assert [r["echo_seq"] for r in burst] == list(range(4, 53))
        assert [r["echo_t"] for r in burst] == [1_000_000 * s for s in range(4, 53)]
        assert all(r["superseded"] is True for r in burst)
        assert all(content(r) == content(processed) for r in burst)
        assert len({r["seq"] for r in [*early, processed, *burst]}) == 52  # own server seq each

        assert server.read_next(1.0).seq == 53  # type: ignore[union-attr]
        assert server.send_feedback(Feedback(FeedbackState.INFEASIBLE, reason="unreachable"))
        last = recv(ws)
        assert (last["echo_seq"], last["state"], last.get("superseded")) == (53, "infeasible", None)
        with pytest.raises(TimeoutError):
            ws.recv(timeout=0.2)  # nothing more: one reply per sample
    health = server.health()
    assert (health.samples, health.superseded, health.feedback_sent) == (53, 51, 2)
    assert health.feedback_dropped == 0 and health.rejected == 0


class SlowEngine:
    """A session engine slower than the headset: reads each new sample, takes ``work_s``, then
    answers with a feedback naming the sample it processed (``text``, and its seq in ``q``)."""

    def __init__(self, server: HeadsetServer, work_s: float) -> None:
        self.server, self.work_s = server, work_s
        self.answered = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> SlowEngine:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            sample = self.server.read_next(0.05)
            if sample is None:
                continue
            time.sleep(self.work_s)
            q = [float(sample.seq), 0, 0, 0, 0, 0]
            self.server.send_feedback(Feedback(q=np.asarray(q), text=f"seq {sample.seq}"))
            self.answered += 1


def test_bursts_faster_than_the_engine_one_reply_per_sample_and_nothing_grows(
    server: HeadsetServer,
) -> None:
    """Bursts of samples much faster than the engine reads: each sample gets exactly one reply;
    processed ones carry the engine's feedback for that very sample, superseded ones the
    newest feedback sent before them; no queue or memory grows over many bursts."""
    bursts, size = 40, 25
    n_processed = n_superseded = 0
    last_text = "waiting for the console"  # what a superseded reply repeats before any feedback
    tracemalloc.start()
    try:
        with SlowEngine(server, work_s=0.02) as engine, paired(server, max_queue=None) as ws:
            seq = 0
            for burst in range(bursts):
                first = seq + 1
                for _ in range(size):
                    seq += 1
                    ws.send(p.pack(valid_sample(seq=seq)))
                echoes = []
                for _ in range(size):  # all of this burst's replies, checked in arrival order
                    r = recv(ws)
                    echoes.append(r["echo_seq"])
                    assert r["type"] == "feedback" and r["echo_t"] == 1_000_000 * r["echo_seq"]
                    if r.get("superseded"):
                        assert r["superseded"] is True and r["text"] == last_text
                        n_superseded += 1
                    else:  # the engine's own answer to that sample
                        assert "superseded" not in r and r["text"] == f"seq {r['echo_seq']}"
                        assert np.frombuffer(r["q"], "<f4")[0] == r["echo_seq"]
                        last_text = r["text"]
                        n_processed += 1
                assert sorted(echoes) == list(range(first, seq + 1))  # one reply each
                if burst == 9:
                    base_mem = tracemalloc.get_traced_memory()[0]
            with pytest.raises(TimeoutError):
                ws.recv(timeout=0.3)  # and no more
            end_mem = tracemalloc.get_traced_memory()[0]
            assert not server._sending  # every reply written, no send task left behind
    finally:
        tracemalloc.stop()
    health = server.health()
    assert n_processed == engine.answered == health.feedback_sent
    assert n_superseded == health.superseded > bursts * size / 2  # most were never read
    assert n_processed + n_superseded == bursts * size == health.samples
    assert health.feedback_dropped == 0
    # Keeping the samples or the replies would cost about 1 kB each (750 of them here).
    assert end_mem - base_mem < 100_000, (base_mem, end_mem)


def test_seq_gap_counted(server: HeadsetServer) -> None:
    with paired(server) as ws:
        for seq in (1, 2, 5):
            ws.send(p.pack(valid_sample(seq=seq)))
        assert wait_until(lambda: server.health().samples == 3)
    assert server.health().seq_gaps == 2


def test_stale_then_fresh(server: HeadsetServer) -> None:
    assert server.stale and server.health().stale
    with paired(server) as ws:
        ws.send(p.pack(valid_sample(seq=1)))
        assert wait_until(lambda: not server.stale)
        assert wait_until(lambda: server.stale)  # stale_ms = 80 with no further sample
        ws.send(p.pack(valid_sample(seq=2)))
        assert wait_until(lambda: not server.stale)


def test_images_on_their_own_channel(server: HeadsetServer) -> None:
    with paired(server, "image") as ws:
        ws.send(p.encode_image(1, 5, b"\xff\xd8jpegdata\xff\xd9", np.eye(4)))
        assert wait_until(lambda: server.read_image(5.0) is not None)
        ws.send(p.pack(valid_sample(seq=2)))
        assert recv(ws)["code"] == "wrong_channel"
    image = server.read_image(5.0)
    assert image is not None and image.headset_t_ns == 5 and image.T_head is not None
    assert server.health().samples == 0


def test_simulator_reconnect_resumes(server: HeadsetServer) -> None:
    sim = HeadsetSimulator(server.url, TOKEN, ScriptedOperator(), images=False)
    sim.start()
    try:
        assert wait_until(lambda: server.health().samples >= 10)
        sim.drop_connection()
        assert wait_until(lambda: server.health().reconnects >= 1)
        before = server.health().samples
        assert wait_until(lambda: server.health().samples >= before + 10)
        fresh = server.read_latest(1.0)
        assert server.send_feedback(Feedback())
        assert wait_until(lambda: sim.stats.feedback >= 1)
    finally:
        sim.stop()
    assert sim.stats.connects >= 2 and sim.error is None
    assert fresh.seq > 10 and server.health().rejected == 0


def test_feedback_without_sample_is_dropped(server: HeadsetServer) -> None:
    assert server.send_feedback(Feedback()) is False
    assert server.health().feedback_dropped == 1


def test_static_files_model_and_traversal(tmp_path: Path) -> None:
    (tmp_path / "assets").mkdir()
    (tmp_path / "index.html").write_text("<html>page</html>")
    (tmp_path / "assets" / "app.js").write_text("console.log(1)")
    (tmp_path.parent / "secret.txt").write_text("no")
    srv = HeadsetServer(QuestConfig(port=0, token=TOKEN, static_dir=str(tmp_path)),
                        model=lambda: {"dh": {"d": [0.1]}})  # fmt: skip
    srv.start()
    base = f"http://127.0.0.1:{srv.port}"
    try:
        with urllib.request.urlopen(f"{base}/?token=abc") as r:
            assert r.read() == b"<html>page</html>" and "text/html" in r.headers["Content-Type"]
        with urllib.request.urlopen(f"{base}/assets/app.js") as r:
            assert r.headers["Content-Type"] == "text/javascript"
        with urllib.request.urlopen(f"{base}/model.json") as r:
            assert json.loads(r.read()) == {"dh": {"d": [0.1]}}
        for bad in ("/../secret.txt", "/assets/../../secret.txt", "/missing.js"):
            with pytest.raises(urllib.error.HTTPError) as info:
                urllib.request.urlopen(base + bad)
            assert info.value.code in (403, 404)
            info.value.close()
    finally:
        srv.stop()


def test_tls_with_generated_certificate(tmp_path: Path) -> None:
    srv = HeadsetServer(QuestConfig(bind="127.0.0.1", port=0, token=TOKEN, tls=True,
                                    cert_dir=str(tmp_path)))  # fmt: skip
    srv.start()
    try:
        assert srv.url.startswith("wss://") and srv.cert_path is not None
        ctx = client_context(srv.cert_path)
        with connect(srv.url, ssl=ctx) as ws:
            ws.send(p.encode_hello(0, 0, TOKEN, "pose"))
            assert recv(ws)["type"] == "welcome"
            ws.send(p.pack(valid_sample(seq=1)))
            assert srv.read_latest(1.0).seq == 1
        sim = HeadsetSimulator(srv.url, TOKEN, ScriptedOperator(), cafile=str(srv.cert_path),
                               seconds=0.3, images=False)  # fmt: skip
        assert sim.run().sent > 0 and srv.health().rejected == 0
    finally:
        srv.stop()


def test_token_per_start_and_lifecycle() -> None:
    srv = HeadsetServer(QuestConfig(port=0))
    with pytest.raises(DeviceNotConnectedError):
        srv.read_latest()
    srv.start()
    first = srv.token
    srv.stop()
    srv.start()
    try:
        assert len(first) >= 16 and srv.token != first
    finally:
        srv.stop()


def test_silent_client_is_dropped_after_handshake_timeout(
    server: HeadsetServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(p, "HANDSHAKE_TIMEOUT_S", 0.2)
    with connect(server.url) as ws:
        assert recv(ws)["code"] == "handshake_timeout"
        with pytest.raises(ConnectionClosed) as info:
            ws.recv(timeout=5)
        assert info.value.rcvd is not None and info.value.rcvd.code == p.CLOSE_HANDSHAKE_TIMEOUT


def test_image_channel_limits(server: HeadsetServer) -> None:
    with paired(server, "image") as ws:
        ws.send(p.encode_image(1, 1, b"\xff\xd8" + bytes(p.MAX_MESSAGE_BYTES["image"])))
        assert recv(ws)["code"] == "too_large"
        ws.send(p.encode_image(2, 1, b"\x89PNG\r\n"))
        assert recv(ws)["code"] == "bad_message"
    assert server.read_image(5.0) is None and server.health().rejected == 2


def test_client_leaving_mid_handshake_logs_no_error(
    server: HeadsetServer, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.ERROR):
        with connect(server.url):
            pass  # closed before sending a hello
        with paired(server) as ws:
            ws.send(p.pack(valid_sample(seq=1)))
            assert server.read_latest(1.0).seq == 1
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


def test_certificate_kept_or_regenerated(tmp_path: Path) -> None:
    from hal.quest.tls import generate_certificate

    cert, key = generate_certificate(tmp_path, ["127.0.0.1"])
    first = cert.read_bytes()
    assert generate_certificate(tmp_path, ["127.0.0.1"])[0].read_bytes() == first
    assert generate_certificate(tmp_path, ["10.1.2.3"])[0].read_bytes() != first  # new host
    assert key.stat().st_mode & 0o077 == 0


def test_reconnect_delay_doubles_up_to_its_bound() -> None:
    delays = [reconnect_delay_s(n) for n in range(1, 12)]
    assert delays[:3] == [RECONNECT_DELAY_S, 2 * RECONNECT_DELAY_S, 4 * RECONNECT_DELAY_S]
    assert delays == sorted(delays) and delays[-1] == RECONNECT_MAX_S


def test_simulator_reconnects_after_the_server_goes_away_and_comes_back() -> None:
    """The console restarts its link (same port and token): the simulator retries with
    backoff while nothing listens, then carries on with the new server by itself."""
    first = HeadsetServer(QuestConfig(port=0, token=TOKEN))
    first.start()
    port = first.port
    sim = HeadsetSimulator(first.url, TOKEN, ScriptedOperator(), images=False)
    sim.start()
    second = HeadsetServer(QuestConfig(port=port, token=TOKEN))
    try:
        assert wait_until(lambda: first.health().samples >= 10)
        first.stop()
        second.start()
        assert wait_until(lambda: second.health().samples >= 10)
        assert second.read_next(1.0) is not None and second.send_feedback(Feedback())
        assert wait_until(lambda: sim.stats.feedback >= 1)
    finally:
        sim.stop()
        second.stop()
    assert sim.error is None and sim.stats.connects == 2 and second.health().rejected == 0


def test_simulator_drops_a_stalled_link_and_reconnects(server: HeadsetServer) -> None:
    """The server's event loop stops answering (a starved process): after ``stall_s`` without
    a frame the simulator drops that connection and opens a new one."""
    sim = HeadsetSimulator(server.url, TOKEN, ScriptedOperator(), images=False, stall_s=0.3)
    sim.start()
    try:
        assert wait_until(lambda: server.health().samples >= 10)
        loop = server._loop  # the only way to freeze a real server from outside
        assert loop is not None
        loop.call_soon_threadsafe(time.sleep, 1.0)
        assert wait_until(lambda: sim.stats.stalls >= 1 and server.health().reconnects >= 1)
        before = server.health().samples
        assert wait_until(lambda: server.health().samples >= before + 10)
    finally:
        sim.stop()
    assert sim.error is None and sim.stats.connects >= 2


def test_mock_operator_over_the_link_survives_stale_feedback(server: HeadsetServer) -> None:
    """The console answers 'stale' (its link went quiet): the simulator and the mock operator
    carry on (the simulator used to stop: "feedback state 'stale': valid choices ...")."""
    world = MockWorld(WorldConfig(seed=1, depth_noise=False))
    sim = HeadsetSimulator(server.url, TOKEN, world, images=False)
    sim.start()
    try:
        for _ in range(2000):  # bounded: about 20 s at most
            if server.read_next(0.01) is not None:
                server.send_feedback(Feedback(FeedbackState.STALE, text="headset link stale"))
            if sim.stats.feedback >= 30 or sim.wait(0.0):
                break
    finally:
        sim.stop()
    assert sim.error is None and sim.stats.feedback >= 30
    assert world.operator.not_tracking_s > 0 and not world.operator.abandoned


def _raw_upgrade(port: int) -> socket.socket:
    """A WebSocket opened by hand (HTTP upgrade only), to send frames no client library would."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(f"GET {p.WS_PATH} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                 f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                 "Sec-WebSocket-Version: 13\r\n\r\n".encode())  # fmt: skip
    head = b""
    while b"\r\n\r\n" not in head:
        head += sock.recv(1)
    assert head.startswith(b"HTTP/1.1 101")
    return sock


def _binary_frame_header(length: int) -> bytes:
    """A masked binary frame's header announcing ``length`` payload bytes (64-bit length)."""
    return bytes([0x82, 0x80 | 127]) + struct.pack("!Q", length) + os.urandom(4)


def test_big_frame_before_hello_is_refused_at_its_header(server: HeadsetServer) -> None:
    """Before the hello only a hello-sized frame is accepted: a 1 MiB frame is refused (close
    1009) as soon as its header arrives, with no need to send its payload."""
    with _raw_upgrade(server.port) as sock:
        sock.sendall(_binary_frame_header(1024 * 1024) + b"\x00" * 1024)
        close = sock.recv(4)
    assert close[0] == 0x88 and struct.unpack("!H", close[2:4])[0] == 1009
    assert wait_until(lambda: server.health().refused == 1)
    with paired(server) as ws:  # a real headset still gets in, and full-size frames after hello
        ws.send(p.pack(valid_sample(seq=1, padding=b"\x00" * 20_000)))
        assert recv(ws)["code"] == "too_large"  # the channel's limit answers, not the frame's


def test_unauthenticated_sockets_do_not_grow_memory(server: HeadsetServer) -> None:
    """150 sockets each sending 4 MiB before a hello took the server to 482 MB: now each is
    closed at its frame's header, so what they send is never buffered."""
    chunk = b"\x00" * (64 * 1024)
    sockets: list[socket.socket] = []
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for _ in range(40):
            sock = _raw_upgrade(server.port)
            sockets.append(sock)
            with contextlib.suppress(OSError):  # the server may have closed it already
                sock.sendall(_binary_frame_header(p.MAX_FRAME_BYTES))
                for _ in range(8):  # 512 KiB of the announced 4 MiB
                    sock.sendall(chunk)
        assert wait_until(lambda: server.health().refused == 40)
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
        for sock in sockets:
            sock.close()
    assert grown < 4 * 1024 * 1024  # 40 x 512 KiB = 20 MiB when the frames were buffered


def test_static_site_hides_dotfiles_and_answers_bad_paths_cleanly(tmp_path: Path) -> None:
    """Dotfiles and dot folders of --static-dir are never served; a path too long for the file
    system answers 404 and one over MAX_PATH_CHARS 414, not 500 with a traceback."""
    (tmp_path / "index.html").write_text("<html>page</html>")
    (tmp_path / ".env").write_text("TOKEN=secret")
    (tmp_path / ".git").mkdir()
    (tmp_path / ".git" / "config").write_text("[core]")
    (tmp_path / "public").symlink_to(tmp_path / ".git")
    site = StaticSite(tmp_path)

    def status(path: str) -> int:
        answer = site(Request(path, Headers()))
        assert answer is not None
        return answer.status_code

    assert status("/index.html") == 200
    for hidden in ("/.env", "/.git/config", "/.git/", "/public/config", "/./.env"):
        assert status(hidden) == 404, hidden
    assert status("/" + "a" * 600) == 404  # one name above the file system's 255 bytes
    assert status("/" + "a/" * 2500) == 414
    assert status("/" + "a" * 5000) == 414


def test_static_site_over_http_answers_a_long_path_without_a_traceback(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    (tmp_path / "index.html").write_text("<html>page</html>")
    srv = HeadsetServer(QuestConfig(port=0, token=TOKEN, static_dir=str(tmp_path)))
    srv.start()
    try:
        with caplog.at_level(logging.ERROR), pytest.raises(urllib.error.HTTPError) as info:
            urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/{'x' * 900}")
        assert info.value.code == 404
        info.value.close()
    finally:
        srv.stop()
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
