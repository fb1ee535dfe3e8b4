"""Headset link: WebSocket + msgpack server (protocol v1, docs/protocol.md), headset simulator."""

from hal.quest.config import QuestConfig
from hal.quest.health import HeadsetLinkHealth
from hal.quest.link import QuestHeadsetLink
from hal.quest.protocol import PROTOCOL_VERSION, ProtocolError
from hal.quest.responder import Responder
from hal.quest.server import HeadsetServer
from hal.quest.simulator import HeadsetSimulator, SimulatorRefusedError, SimulatorStats
from hal.quest.sources import (
    SampleSource,
    ScriptedOperator,
    WorldSource,
    as_source,
    world_source,
)
from hal.quest.tls import generate_certificate

__all__ = [
    "PROTOCOL_VERSION",
    "HeadsetLinkHealth",
    "HeadsetServer",
    "HeadsetSimulator",
    "ProtocolError",
    "QuestConfig",
    "QuestHeadsetLink",
    "Responder",
    "SampleSource",
    "ScriptedOperator",
    "SimulatorRefusedError",
    "SimulatorStats",
    "WorldSource",
    "as_source",
    "generate_certificate",
    "world_source",
]
