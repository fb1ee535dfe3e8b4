"""Backend selection: a TOML loader over the config registries of ``hal.registry``.

A TOML file selects the backends::

    [hal.headset]
    type = "mock"        # mock | quest
    [hal.camera]         # the primary external RGB-D camera, named "camera"
    type = "mock"        # mock | realsense
    [hal.cameras.head_cam]   # any number of further cameras, by name
    type = "mock"        # mock | realsense | uvc | headset
    mount = "head_fixed"
    [hal.views]          # which camera gives each policy view at deployment
    ego = "head_cam"
    [hal.robot]
    type = "mock"        # mock | ur
    [hal.world]          # the simulated world the mock backends share
    task = "pickplace"
    seed = 0

No file (or a missing section) means the mock world. ``[hal.camera]`` is the camera named
``PRIMARY_CAMERA`` ("camera", the name its calibrations have always been stored under); it must
give depth (the collision check and the recordings' ``ext`` view need it). It records as the
``ext`` view and the headset's passthrough images as ``ego``, as before; every further camera
records as the view of its own name, so ``ext`` and ``ego`` are not camera names.

Each ``[hal.<kind>]`` table is parsed by the config dataclass registered under its ``type``;
the imports below register every backend's config (none of them imports an SDK: see
``hal.registry``).
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, overload

from hal.errors import ConfigError
from hal.mock.config import MockCameraConfig, MockHeadsetConfig, MockRobotConfig
from hal.quest.camera import HeadsetCameraConfig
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
from hal.uvc.config import UvcConfig

__all__ = [
    "KINDS",
    "CameraConfig",
    "HalConfig",
    "HeadsetCameraConfig",
    "HeadsetConfig",
    "MockCameraConfig",
    "MockHeadsetConfig",
    "MockRobotConfig",
    "QuestConfig",
    "RealSenseConfig",
    "RobotConfig",
    "URConfig",
    "UvcConfig",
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


#: The name of the ``[hal.camera]`` camera (see the module docstring).
PRIMARY_CAMERA = "camera"
#: View names the recordings give the primary camera and the headset's images.
RESERVED_VIEWS = ("ext", "ego")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass
class HalConfig:
    """Which backend each device kind uses, plus the shared mock world's settings (the
    ``WorldConfig`` fields of ``hal.mock.world``). camera: the primary camera
    (``PRIMARY_CAMERA``); cameras: the further cameras by name; views: policy view -> camera
    name for deployment (``[hal.views]``). source: where it was read from."""

    headset: HeadsetConfig = field(default_factory=MockHeadsetConfig)
    camera: CameraConfig = field(default_factory=MockCameraConfig)
    robot: RobotConfig = field(default_factory=MockRobotConfig)
    world: dict[str, object] = field(default_factory=dict)
    source: str = "<defaults: mock world>"
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    views: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_cameras(self.cameras, self.views, self.source)

    @property
    def camera_names(self) -> list[str]:
        """Every camera's name, the primary one first."""
        return [PRIMARY_CAMERA, *self.cameras]


def check_cameras(cameras: Mapping[str, CameraConfig], views: Mapping[str, str],
                  where: str) -> None:  # fmt: skip
    """ConfigError naming a camera whose name is not usable (not 1-64 letters, digits, '_', '-'
    or '.'; the primary's; a reserved view name) or a view mapped to no camera."""
    for name in cameras:
        if not _NAME.match(name):
            raise ConfigError(f"{where} [hal.cameras.{name}]: a camera name is 1-64 letters, "
                              "digits, '_', '-' or '.'")  # fmt: skip
        if name == PRIMARY_CAMERA:
            raise ConfigError(f"{where} [hal.cameras.{name}]: duplicate camera name {name!r}: "
                              "[hal.camera] is that camera")  # fmt: skip
        if name in RESERVED_VIEWS:
            raise ConfigError(f"{where} [hal.cameras.{name}]: {name!r} is the recordings' view "
                              f"of the {'primary camera' if name == 'ext' else 'headset'}; "
                              "name the camera otherwise")  # fmt: skip
    known = [PRIMARY_CAMERA, *cameras]
    for view, camera in views.items():
        if camera not in known:
            raise ConfigError(f"{where} [hal.views].{view}: camera {camera!r} is not "
                              f"configured; cameras: {', '.join(known)}")  # fmt: skip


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
    sections = (*KINDS, "cameras", "views", "world")
    unknown = sorted(set(hal) - set(sections))
    if unknown:
        raise ConfigError(
            f"hal config {p}: unknown section(s) {', '.join('[hal.' + u + ']' for u in unknown)}; "
            f"valid sections: {', '.join('[hal.' + k + ']' for k in sections)}"
        )
    for name in sections:
        if not isinstance(hal.get(name, {}), dict):
            raise ConfigError(f"hal config {p}: [hal.{name}] must be a table")
    cameras = dict(hal.get("cameras", {}))
    camera = hal.get("camera")
    if camera is None and PRIMARY_CAMERA in cameras:  # the primary camera, given by its name
        camera = cameras.pop(PRIMARY_CAMERA)
        camera_where = f"{p} [hal.cameras.{PRIMARY_CAMERA}]"
    else:
        camera_where = f"{p} [hal.camera]"
    for name, table in cameras.items():
        if not isinstance(table, dict):
            raise ConfigError(f"hal config {p}: [hal.cameras.{name}] must be a table")
    views = dict(hal.get("views", {}))
    bad = sorted(v for v, c in views.items() if not isinstance(c, str))
    if bad:
        raise ConfigError(f"hal config {p}: [hal.views].{bad[0]} must be a camera name")
    return HalConfig(
        headset=config_from_dict("headset", hal.get("headset", {}), f"{p} [hal.headset]"),
        camera=config_from_dict("camera", camera or {}, camera_where),
        robot=config_from_dict("robot", hal.get("robot", {}), f"{p} [hal.robot]"),
        world=dict(hal.get("world", {})), source=str(p),
        cameras={name: config_from_dict("camera", table, f"{p} [hal.cameras.{name}]")
                 for name, table in cameras.items()},
        views=views,
    )  # fmt: skip
