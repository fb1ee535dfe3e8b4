"""Backend selection: a TOML loader over the config registries of ``hal.registry``.

A TOML file selects the backends::

    [hal.headset]
    type = "mock"        # mock | quest
    [hal.camera]
    type = "mock"        # mock | realsense
    [hal.robot]
    type = "mock"        # mock | ur
    [hal.world]          # the simulated world the mock backends share
    task = "pickplace"
    seed = 0

No file (or a missing section) means the mock world. Each ``[hal.<kind>]`` table is parsed by the
config dataclass registered under its ``type``; the imports below register every backend's
config (none of them imports an SDK: see ``hal.registry``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, overload

from hal.errors import ConfigError
from hal.mock.config import MockCameraConfig, MockHeadsetConfig, MockRobotConfig
from hal.quest.config import QuestConfig
from hal.realsense.config import RealSenseConfig
from hal.registry import (
    CAMERAS,
    HEADSETS,
    KINDS,
    ROBOTS,
    CameraConfig,
    ConfigRegistry,
    HeadsetConfig,
    RobotConfig,
)
from hal.ur.config import URConfig

__all__ = [
    "KINDS",
    "CameraConfig",
    "HalConfig",
    "HeadsetConfig",
    "MockCameraConfig",
    "MockHeadsetConfig",
    "MockRobotConfig",
    "QuestConfig",
    "RealSenseConfig",
    "RobotConfig",
    "URConfig",
    "backend_types",
    "config_from_dict",
    "load_hal_config",
]

AnyDeviceConfig = HeadsetConfig | CameraConfig | RobotConfig
KindRegistry = (ConfigRegistry[HeadsetConfig] | ConfigRegistry[CameraConfig]
                | ConfigRegistry[RobotConfig])  # fmt: skip


def backend_types(kind: str) -> list[str]:
    """The registered ``type`` strings of a device kind."""
    return _registry(kind, f"[hal.{kind}]").types()


@overload
def config_from_dict(kind: Literal["headset"], data: dict[str, object],
                     where: str = "") -> HeadsetConfig: ...  # fmt: skip
@overload
def config_from_dict(kind: Literal["camera"], data: dict[str, object],
                     where: str = "") -> CameraConfig: ...  # fmt: skip
@overload
def config_from_dict(kind: Literal["robot"], data: dict[str, object],
                     where: str = "") -> RobotConfig: ...  # fmt: skip
@overload
def config_from_dict(kind: str, data: dict[str, object], where: str = "") -> AnyDeviceConfig: ...
def config_from_dict(kind: str, data: dict[str, object], where: str = "") -> AnyDeviceConfig:
    """The config dataclass of one backend from a ``[hal.<kind>]`` table (``type`` absent:
    mock). Errors name ``where`` (default ``[hal.<kind>]``) and the field, and list the valid
    kinds, types or fields."""
    where = where or f"[hal.{kind}]"
    return _registry(kind, where).parse(data, where)


def _registry(kind: str, where: str) -> KindRegistry:
    if kind == "headset":
        return HEADSETS
    if kind == "camera":
        return CAMERAS
    if kind == "robot":
        return ROBOTS
    raise ConfigError(f"{where}: unknown device kind {kind!r}; valid kinds: {', '.join(KINDS)}")


@dataclass
class HalConfig:
    """Which backend each device kind uses, plus the shared mock world's settings (the
    ``WorldConfig`` fields of ``hal.mock.world``). source: where it was read from."""

    headset: HeadsetConfig = field(default_factory=MockHeadsetConfig)
    camera: CameraConfig = field(default_factory=MockCameraConfig)
    robot: RobotConfig = field(default_factory=MockRobotConfig)
    world: dict[str, object] = field(default_factory=dict)
    source: str = "<defaults: mock world>"


def load_hal_config(path: str | Path | None = None) -> HalConfig:
    """Read a HAL TOML file; None gives the mock world."""
    if path is None:
        return HalConfig()
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"hal config {p}: file not found") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"hal config {p}: not valid TOML: {exc}") from exc
    hal = raw.get("hal", {})
    if not isinstance(hal, dict):
        raise ConfigError(f"hal config {p}: [hal] must be a table")
    sections = (*KINDS, "world")
    unknown = sorted(set(hal) - set(sections))
    if unknown:
        raise ConfigError(
            f"hal config {p}: unknown section(s) {', '.join('[hal.' + u + ']' for u in unknown)}; "
            f"valid sections: {', '.join('[hal.' + k + ']' for k in sections)}"
        )
    for name in sections:
        if not isinstance(hal.get(name, {}), dict):
            raise ConfigError(f"hal config {p}: [hal.{name}] must be a table")
    return HalConfig(
        headset=config_from_dict("headset", hal.get("headset", {}), f"{p} [hal.headset]"),
        camera=config_from_dict("camera", hal.get("camera", {}), f"{p} [hal.camera]"),
        robot=config_from_dict("robot", hal.get("robot", {}), f"{p} [hal.robot]"),
        world=dict(hal.get("world", {})), source=str(p),
    )  # fmt: skip
