"""Build the devices a HalConfig selects. Mock backends share one MockWorld."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from hal.base import Camera, HeadsetLink, RgbdCamera, RobotArm
from hal.config import PRIMARY_CAMERA, HalConfig
from hal.errors import ConfigError

if TYPE_CHECKING:
    from hal.mock.world import MockWorld


@dataclass(frozen=True)
class Devices:
    """The devices of a session, not yet connected: a headset always; camera and robot where
    the session has them; ``world`` is the shared MockWorld when any backend is mock.

    camera: the primary external RGB-D camera (``[hal.camera]``, named ``PRIMARY_CAMERA``);
    cameras: every camera by name, the primary one included (lerobot's dict of cameras)."""

    headset: HeadsetLink
    camera: RgbdCamera | None = None
    robot: RobotArm | None = None
    world: MockWorld | None = None
    cameras: Mapping[str, Camera] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.camera is not None and PRIMARY_CAMERA not in self.cameras:
            object.__setattr__(self, "cameras", {PRIMARY_CAMERA: self.camera, **self.cameras})

    @property
    def extra_cameras(self) -> dict[str, Camera]:
        """The cameras besides the primary one, by name."""
        return {n: c for n, c in self.cameras.items() if c is not self.camera}

    def present(self) -> list[HeadsetLink | Camera | RobotArm]:
        """The devices there are, headset first, then the cameras (primary first)."""
        extra = list(self.extra_cameras.values())
        return [d for d in (self.headset, self.camera, *extra, self.robot) if d is not None]


def build_devices(hal_config: HalConfig) -> Devices:
    """Instantiate (not connect) every device of ``hal_config``, each by its config's ``build``
    (which imports the backend module). hal_config.world holds the WorldConfig fields of the
    shared mock world, made when any backend is ``mock``; unknown fields raise ConfigError
    naming the valid ones, as does a primary camera without depth."""
    h, c, r = hal_config.headset, hal_config.camera, hal_config.robot
    types = {h.type, c.type, r.type, *(x.type for x in hal_config.cameras.values())}
    world = None
    if "mock" in types:
        from hal.mock.world import MockWorld, WorldConfig

        world = MockWorld(WorldConfig.from_dict(dict(hal_config.world)))
    headset = h.build(world)
    primary = c.build(world, headset)
    if not isinstance(primary, RgbdCamera):
        raise ConfigError(f"{hal_config.source} [hal.camera]: type {c.type!r} gives no depth; "
                          "the primary camera must be RGB-D (put it in [hal.cameras.<name>])")
    cameras: dict[str, Camera] = {PRIMARY_CAMERA: primary}
    for name, cfg in hal_config.cameras.items():
        try:
            cameras[name] = cfg.build(world, headset)
        except ConfigError as exc:
            raise ConfigError(f"{hal_config.source} [hal.cameras.{name}]: {exc}") from exc
    return Devices(headset, primary, r.build(world), world, cameras)
