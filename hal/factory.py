"""Build the devices a HalConfig selects. Mock backends share one MockWorld."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from hal.base import HeadsetLink, RgbdCamera, RobotArm
from hal.config import HalConfig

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
    """Instantiate (not connect) every device of ``hal_config``, each by its config's ``build``
    (which imports the backend module). hal_config.world holds the WorldConfig fields of the
    shared mock world, made when any backend is ``mock``; unknown fields raise ConfigError
    naming the valid ones."""
    h, c, r = hal_config.headset, hal_config.camera, hal_config.robot
    world = None
    if "mock" in (h.type, c.type, r.type):
        from hal.mock.world import MockWorld, WorldConfig

        world = MockWorld(WorldConfig.from_dict(dict(hal_config.world)))
    return Devices(h.build(world), c.build(world), r.build(world), world)
