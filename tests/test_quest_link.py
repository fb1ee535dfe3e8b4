"""QuestHeadsetLink as a device (config registry, lifecycle) and the mock operator over the link."""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from hal.config import config_from_dict
from hal.errors import ConfigError, DeviceNotConnectedError, DeviceTimeoutError
from hal.quest import protocol as p
from hal.quest.config import QuestConfig
from hal.quest.feedback import encode_feedback
from hal.quest.link import QuestHeadsetLink
from hal.quest.responder import Responder
from hal.quest.simulator import HeadsetSimulator, SimulatorRefusedError, next_frame_ns
from hal.quest.sources import ScriptedOperator
from hal.types import Feedback


def test_registry_builds_quest_link() -> None:
    config = config_from_dict("headset", {"type": "quest", "port": 0, "token": "abcdefgh12"})
    assert isinstance(config, QuestConfig)
    assert type(config.build(None)) is QuestHeadsetLink


@pytest.mark.parametrize(
    ("fields", "word"),
    [({"port": 70000}, "port"), ({"bind": "0.0.0.0"}, "tls"), ({"token": "short"}, "token"),
     ({"stale_ms": 0}, "stale_ms"), ({"colour": "red"}, "unknown")],
)  # fmt: skip
def test_bad_config_names_the_field(fields: dict[str, object], word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        config_from_dict("headset", {"type": "quest", **fields})


def test_lan_binding_needs_tls_or_explicit_insecure() -> None:
    assert QuestConfig(bind="0.0.0.0", tls=True).tls
    assert QuestConfig(bind="192.168.1.5", insecure_lan=True).insecure_lan


def test_link_lifecycle_and_timeouts() -> None:
    link = QuestHeadsetLink(QuestConfig(port=0))
    with pytest.raises(DeviceNotConnectedError):
        link.read_latest()
    with link:
        assert link.is_connected and link.stale and link.url.startswith("ws://127.0.0.1:")
        with pytest.raises(DeviceTimeoutError, match="none yet"):
            link.read_latest(0.02)
        assert link.read_image() is None
        assert not link.health().connected
    assert not link.is_connected and link.stale


def test_link_sample_image_feedback_health() -> None:
    operator = ScriptedOperator()
    with QuestHeadsetLink(QuestConfig(port=0)) as link:
        sim = HeadsetSimulator(link.url, link.token, operator, image_rate_hz=20)
        sim.start()
        try:
            answered = 0
            for _ in range(2000):  # bounded: about 20 s at most
                sample = link.read_next(0.01)
                if sample is not None:
                    link.send_feedback(Feedback(q=np.zeros(6), solution_index=0, n_solutions=8))
                    answered += 1
                if answered >= 40 and link.read_image(1.0) is not None:
                    break
            health = link.health()
        finally:
            sim.stop()
    assert answered >= 40 and health.samples >= 40 and health.images >= 1
    assert health.connected is True and health.rejected == 0
    assert sim.stats.feedback >= 1 and sim.error is None
    first = operator.feedback[0]
    assert first.n_solutions == 8 and first.solution_index == 0 and first.q is not None
    np.testing.assert_allclose(first.q, np.zeros(6))


def test_simulator_counts_superseded_replies_apart_from_round_trips() -> None:
    """A session slower than the headset: samples it never read still get a reply each
    (superseded); the simulator neither times those nor hands them to its source."""
    operator = ScriptedOperator()
    with QuestHeadsetLink(QuestConfig(port=0)) as link:
        sim = HeadsetSimulator(link.url, link.token, operator, rate_hz=200, images=False,
                               seconds=1.0)  # fmt: skip
        sim.start()
        for _ in range(1000):  # bounded: about 20 s at most
            if sim.wait(0.0):
                break
            if link.read_next(0.01) is not None:
                time.sleep(0.012)  # the engine's work: slower than the 5 ms sample period
                link.send_feedback(Feedback(q=np.zeros(6)))
        health = link.health()
    stats = sim.stats
    assert sim.error is None and stats.done == "time elapsed"
    assert stats.feedback > 0 and stats.superseded > 0 and stats.lost == 0
    assert stats.feedback + stats.superseded == stats.sent == health.samples
    assert health.superseded == stats.superseded and health.feedback_dropped == 0
    assert len(stats.rtt_ms) == stats.feedback and len(stats.superseded_rtt_ms) == stats.superseded
    assert len(operator.feedback) == stats.feedback  # only processed feedback reaches the source


def test_frame_pacing_skips_missed_frames_and_never_bursts() -> None:
    period = 10
    assert next_frame_ns(0, period, 1) == 10  # on time: the next frame
    assert next_frame_ns(0, period, 5) == 10  # late, still half a period ahead
    assert next_frame_ns(0, period, 6) == 20  # less than half a period left: skipped
    assert next_frame_ns(0, period, 37) == 50  # a stall of 3.7 periods: frames skipped
    for now in range(200):  # any lateness: on the grid, never sooner than half a period
        nxt = next_frame_ns(0, period, now)
        assert nxt % period == 0 and period // 2 <= nxt - now < period + period // 2


def test_simulator_with_wrong_token_stops_with_error() -> None:
    with QuestHeadsetLink(QuestConfig(port=0)) as link:
        sim = HeadsetSimulator(link.url, "not-the-token", ScriptedOperator(), images=False)
        with pytest.raises(SimulatorRefusedError, match="token"):
            sim.run()
        assert link.health().refused >= 1 and link.health().samples == 0


def test_mock_pickplace_episode_through_the_server() -> None:
    """The mock operator does a whole pick-place through the real server and finishes (X)."""
    world_mod = pytest.importorskip("hal.mock.world", reason="MockWorld not available yet")
    world = world_mod.MockWorld(world_mod.WorldConfig(task="pickplace", seed=0))
    with QuestHeadsetLink(QuestConfig(port=0)) as link:
        responder = Responder(link.server)
        responder.start()
        # 3x faster than real time: 90 Hz of world time sent at 270 Hz, images at 2 Hz.
        sim = HeadsetSimulator(link.url, link.token, world, rate_hz=270, dt_s=1 / 90,
                               image_rate_hz=2, seconds=120)  # fmt: skip
        sim.start()
        finished = sim.wait(150)
        sim.stop()
        responder.stop()
        health = link.health()
    assert finished and sim.error is None, sim.stats.done
    assert sim.stats.done == "source finished" and world.operator.done
    assert world.success()
    assert health.rejected == 0 and health.samples == sim.stats.sent
    # Rendering the egocentric view (~0.25 s here) starves the loop at times; latest wins then,
    # and the server answers each superseded sample itself: every sample gets one reply.
    assert sim.stats.feedback + sim.stats.superseded == sim.stats.sent and sim.stats.lost == 0
    assert sim.stats.feedback > 0 and health.superseded == sim.stats.superseded
    assert responder.answered >= sim.stats.feedback and not responder.recording
    assert world.operator.recording_started


def test_simulator_without_server_ends_after_its_seconds() -> None:
    with QuestHeadsetLink(QuestConfig(port=0)) as link:
        url = link.url  # a port that is free again once the link is down
    sim = HeadsetSimulator(url, "any-token-1", ScriptedOperator(), seconds=0.5)
    sim.start()
    assert sim.wait(30)
    assert sim.stats.connects == 0 and sim.stats.sent == 0 and sim.error is None


def test_link_serves_model_json_by_default() -> None:
    import json
    import urllib.request

    with QuestHeadsetLink(QuestConfig(port=0)) as link:
        url = f"http://127.0.0.1:{link.server.port}/model.json"
        model = json.loads(urllib.request.urlopen(url).read())
    assert len(model["dh"]["d"]) == 6 and model["capsules"]


def test_simulator_skips_a_server_frame_that_does_not_decode() -> None:
    """Garbage and an unknown feedback state from the server cost that frame only: counted,
    not handed to the source, and the frames after them still arrive."""
    operator = ScriptedOperator()
    sim = HeadsetSimulator("ws://127.0.0.1:1/ws", "any-token-1", operator, images=False)
    good = encode_feedback(2, 0, 1, 5, Feedback(n_solutions=3, solution_index=2))
    unknown_state = p.pack({**p.decode_server(good), "state": "dancing"})

    class Frames:
        def __aiter__(self) -> Frames:
            self.frames = iter([b"\xc1", unknown_state, good])
            return self

        async def __anext__(self) -> bytes:
            try:
                return next(self.frames)
            except StopIteration:
                raise StopAsyncIteration from None

    asyncio.run(sim._receive(Frames()))  # type: ignore[arg-type]
    assert sim.stats.errors["bad_server_frame"] == 2
    assert [(fb.solution_index, fb.n_solutions) for fb in operator.feedback] == [(2, 3)]
