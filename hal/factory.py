"""Build the devices a HalConfig selects. Mock backends share one MockWorld."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hal.base import HeadsetLink, RgbdCamera, RobotArm
from hal.config import KINDS, HalConfig, device_class

if TYPE_CHECKING:
    from hal.mock.world import MockWorld


@dataclass(frozen=True)
class Devices:
    """The devices of a session, not yet connected: a headset always; camera and robot where
    the session has them; ``world`` is the shared MockWorld when any backend is mock."""

    headset: HeadsetLink
    camera: RgbdCamera | None = None
    robot: RobotArm | None = None
    world: MockWorld | None = None

    def present(self) -> list[HeadsetLink | RgbdCamera | RobotArm]:
        """The devices there are, headset first."""
        return [d for d in (self.headset, self.camera, self.robot) if d is not None]


def build_devices(hal_config: HalConfig) -> Devices:
    """Instantiate (not connect) every device of ``hal_config``. hal_config.world holds the
    WorldConfig fields of the shared mock world; unknown fields raise ConfigError naming the
    valid ones. Non-mock backends are built as ``device_class(cfg)(cfg)``."""
    configs = {kind: getattr(hal_config, kind) for kind in KINDS}
    world = None
    if any(getattr(c, "type", None) == "mock" for c in configs.values()):
        from hal.mock.world import MockWorld, WorldConfig

        world = MockWorld(WorldConfig.from_dict(dict(hal_config.world)))
    devices: dict[str, Any] = {}
    for kind, cfg in configs.items():
        cls = device_class(cfg)
        devices[kind] = cls(cfg, world=world) if cfg.type == "mock" else cls(cfg)
    return Devices(devices["headset"], devices["camera"], devices["robot"], world)
