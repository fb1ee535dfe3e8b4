"""Backend configs registered by ``type`` string, one registry per device kind (lerobot's
``ChoiceRegistry`` pattern).

Each backend declares its config dataclass in ``hal/<backend>/config.py`` and registers it::

    @CAMERAS.register("realsense")
    @dataclass(frozen=True)
    class RealSenseConfig:
        type: str = "realsense"
        ...
        def build(self, world: MockWorld | None) -> RgbdCamera:
            from hal.realsense.camera import RealSenseCamera  # the backend, when building

            return RealSenseCamera(self)

A config module imports no SDK and no backend module at import time: ``build`` imports the
device class, and the device imports its SDK (pyrealsense2, ur_rtde) only when it connects.
``hal.config`` parses a ``[hal.<kind>]`` TOML table by looking its ``type`` up here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Generic, Protocol, TypeVar

from hal.base import Camera, HeadsetLink, RobotArm
from hal.errors import ConfigError

if TYPE_CHECKING:
    from hal.mock.world import MockWorld

#: The device kinds a HAL config selects a backend for, in ``[hal.<kind>]`` sections.
KINDS = ("headset", "camera", "robot")


D_co = TypeVar("D_co", covariant=True)


class DeviceConfig(Protocol[D_co]):
    """A backend's config: its registered ``type`` and how to build its device."""

    @property
    def type(self) -> str: ...

    def build(self, world: MockWorld | None) -> D_co:
        """The device, not connected. world: the shared mock world (mock backends use it)."""
        ...


class CameraConfig(Protocol):
    """A camera backend's config: its registered ``type`` and how to build the camera."""

    @property
    def type(self) -> str: ...

    def build(self, world: MockWorld | None, headset: HeadsetLink | None = None) -> Camera:
        """The camera, not connected. world: the shared mock world (mock cameras render it);
        headset: the session's headset link (a ``headset`` camera reads its image stream)."""
        ...


HeadsetConfig = DeviceConfig[HeadsetLink]
RobotConfig = DeviceConfig[RobotArm]

C = TypeVar("C", HeadsetConfig, CameraConfig, RobotConfig)


class ConfigRegistry(Generic[C]):
    """The config dataclasses of one device kind, by ``type`` string."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._classes: dict[str, type[C]] = {}
        self._fields: dict[str, frozenset[str]] = {}

    def register(self, type_: str) -> Callable[[type[C]], type[C]]:
        """Class decorator: ``cls`` is the config of backend ``type_``. cls must be a dataclass
        whose ``type`` field defaults to ``type_``; a second class under one name is refused."""

        def add(cls: type[C]) -> type[C]:
            if not dataclasses.is_dataclass(cls):
                raise TypeError(f"{cls.__qualname__}: a {self.kind} config must be a dataclass")
            fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
            if "type" not in fields or fields["type"].default != type_:
                raise TypeError(f"{cls.__qualname__}: its 'type' field must default to {type_!r}")
            old = self._classes.get(type_)
            if old is not None and _qualified(old) != _qualified(cls):
                raise ValueError(f"{self.kind} backend {type_!r} is already registered "
                                 f"({_qualified(old)}, not {_qualified(cls)})")  # fmt: skip
            self._classes[type_] = cls
            self._fields[type_] = frozenset(fields) - {"type"}
            return cls

        return add

    def types(self) -> list[str]:
        """The registered ``type`` strings, sorted."""
        return sorted(self._classes)

    def parse(self, data: Mapping[str, object], where: str) -> C:
        """The config a ``[hal.<kind>]`` table describes (``type`` absent: ``mock``). Errors name
        ``where`` and the field, and list the valid types or fields."""
        fields = dict(data)
        type_ = fields.pop("type", "mock")
        if not isinstance(type_, str) or type_ not in self._classes:
            raise ConfigError(f"{where}.type: unknown {self.kind} backend {type_!r}; "
                              f"valid choices: {', '.join(self.types())}")  # fmt: skip
        valid = self._fields[type_]
        unknown = sorted(set(fields) - valid)
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)} for type "
                              f"{type_!r}; valid fields: {', '.join(sorted(valid))}")  # fmt: skip
        try:
            return self._classes[type_](**fields)
        except (TypeError, ValueError) as exc:  # ConfigError is a ValueError
            raise ConfigError(f"{where}: {exc}") from exc


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


HEADSETS: ConfigRegistry[HeadsetConfig] = ConfigRegistry("headset")
CAMERAS: ConfigRegistry[CameraConfig] = ConfigRegistry("camera")
ROBOTS: ConfigRegistry[RobotConfig] = ConfigRegistry("robot")
