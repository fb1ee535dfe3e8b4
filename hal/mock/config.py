"""Config dataclasses of the mock backends, registered as type ``mock`` of each device kind
(``hal.registry``); ``build`` imports the device module."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from hal.errors import ConfigError
from hal.registry import CAMERAS, HEADSETS, ROBOTS

if TYPE_CHECKING:
    from hal.base import HeadsetLink
    from hal.mock.camera import MockCamera
    from hal.mock.headset import MockHeadset
    from hal.mock.robot import MockRobot
    from hal.mock.world import MockWorld


def _positive(where: str, name: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{where}.{name}: must be > 0, got {value}")


@HEADSETS.register("mock")
@dataclass(frozen=True)
class MockHeadsetConfig:
    """Mock headset: samples of the shared MockWorld's scripted operator.

    stale_after_s: no new sample for this long makes the link stale [s] (as the real link).
    image_period_s: egocentric JPEG period [s] (~10 Hz); 0 disables images.
    """

    type: str = "mock"
    stale_after_s: float = 0.15
    image_period_s: float = 0.1

    def __post_init__(self) -> None:
        _positive("[hal.headset]", "stale_after_s", self.stale_after_s)
        if self.image_period_s < 0:
            raise ConfigError(
                f"[hal.headset].image_period_s: must be >= 0, got {self.image_period_s}"
            )

    def build(self, world: MockWorld | None) -> MockHeadset:
        """The mock headset over ``world`` (None: a world of its own)."""
        from hal.mock.headset import MockHeadset

        return MockHeadset(self, world)


#: Where a mock camera stands: the world's external RealSense, or fixed near the operator's
#: typical head viewpoint (deployment's egocentric camera, as the paper mounts a D455 there).
MOUNTS = ("external", "head_fixed")


@CAMERAS.register("mock")
@dataclass(frozen=True)
class MockCameraConfig:
    """Mock RealSense: a view of the shared MockWorld at ``fps`` [Hz] from ``mount`` (MOUNTS)."""

    type: str = "mock"
    fps: float = 30.0
    serial: str = "mock-d435"
    mount: str = "external"

    def __post_init__(self) -> None:
        _positive("[hal.camera]", "fps", self.fps)
        if self.mount not in MOUNTS:
            raise ConfigError(f"mount: unknown mock camera mount {self.mount!r}; valid choices: "
                              f"{', '.join(MOUNTS)}")  # fmt: skip

    def build(self, world: MockWorld | None, headset: HeadsetLink | None = None) -> MockCamera:
        """The mock camera over ``world`` (None: a world of its own); headset is not used."""
        from hal.mock.camera import MockCamera

        return MockCamera(self, world)


@ROBOTS.register("mock")
@dataclass(frozen=True)
class MockRobotConfig:
    """Mock UR3e: the shared MockWorld's kinematic arm. servo_dt_s: the servo period the
    per-command step clip assumes [s] (UR servoJ at 500 Hz gives 0.002; the console streams at
    ~10-25 Hz, so the default allows one command per 0.04 s)."""

    type: str = "mock"
    servo_dt_s: float = 0.04

    def __post_init__(self) -> None:
        _positive("[hal.robot]", "servo_dt_s", self.servo_dt_s)

    def build(self, world: MockWorld | None) -> MockRobot:
        """The mock arm over ``world`` (None: a world of its own)."""
        from hal.mock.robot import MockRobot

        return MockRobot(self, world)
