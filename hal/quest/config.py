"""Configuration of the Quest headset link (``[hal.headset] type = "quest"``)."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hal.errors import ConfigError
from hal.registry import HEADSETS

if TYPE_CHECKING:
    from hal.mock.world import MockWorld
    from hal.quest.link import QuestHeadsetLink

DEFAULT_PORT = 8765
LOOPBACK_NAMES = ("localhost",)


def is_loopback(bind: str) -> bool:
    """True for 127.0.0.0/8, ::1 and "localhost"."""
    if bind in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(bind).is_loopback
    except ValueError:
        return False


@HEADSETS.register("quest")
@dataclass
class QuestConfig:
    """Headset link server settings.

    bind: address to listen on; loopback by default (the Quest reaches it over ``adb reverse``).
      Any other address is a LAN binding and needs ``tls = true`` (wss/https with a self-signed
      certificate from ``cert_dir``) unless ``insecure_lan = true`` says otherwise on purpose.
    port: TCP port (0 picks a free one). token: pairing token; None generates one per start.
    cert_dir: where the certificate and key live / are generated (None: per-user config folder).
    static_dir: folder served over HTTP on the same port (the WebXR page's ``dist/``), or None.
    stale_ms: no sample for longer than this [ms] makes the link stale.
    ping_interval_s: WebSocket ping period [s] (gives the server-side round-trip time).
    """

    type: str = "quest"
    bind: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    token: str | None = None
    tls: bool = False
    insecure_lan: bool = False
    cert_dir: str | None = None
    static_dir: str | None = None
    stale_ms: float = 150.0
    ping_interval_s: float = 1.0

    def __post_init__(self) -> None:
        if self.type != "quest":
            raise ConfigError(f"QuestConfig.type must be 'quest', got {self.type!r}")
        if not isinstance(self.bind, str) or not self.bind:
            raise ConfigError("bind: must be a host address such as 127.0.0.1 or 0.0.0.0")
        if (
            isinstance(self.port, bool)
            or not isinstance(self.port, int)
            or not (0 <= self.port <= 65535)
        ):
            raise ConfigError(f"port: {self.port!r} is not a TCP port in 0..65535")
        if self.token is not None and (not isinstance(self.token, str) or len(self.token) < 8):
            raise ConfigError("token: must be a string of at least 8 characters, or unset")
        if not is_loopback(self.bind) and not self.tls and not self.insecure_lan:
            raise ConfigError(
                f"bind: {self.bind!r} is not loopback; a LAN binding needs tls = true "
                "(or insecure_lan = true to serve plain ws on the LAN deliberately)"
            )
        if not (isinstance(self.stale_ms, int | float) and 1.0 <= self.stale_ms <= 10_000.0):
            raise ConfigError(f"stale_ms: {self.stale_ms!r} must be in [1, 10000] ms")
        if not (isinstance(self.ping_interval_s, int | float) and self.ping_interval_s > 0):
            raise ConfigError(f"ping_interval_s: {self.ping_interval_s!r} must be > 0 s")

    def build(self, world: MockWorld | None) -> QuestHeadsetLink:
        """The headset link server (not started); world is not used."""
        from hal.quest.link import QuestHeadsetLink

        return QuestHeadsetLink(self)
