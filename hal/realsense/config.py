"""Configuration of the RealSense backend (``[hal.camera]`` or ``[hal.cameras.<name>]``,
``type = "realsense"``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hal.errors import ConfigError
from hal.registry import CAMERAS

if TYPE_CHECKING:
    from hal.base import HeadsetLink
    from hal.mock.world import MockWorld
    from hal.realsense.camera import RealSenseCamera

#: Depth post-filters that keep the depth image's size (decimation would not, so it is absent).
FILTERS = ("spatial", "temporal", "hole_filling")


@CAMERAS.register("realsense")
@dataclass(frozen=True)
class RealSenseConfig:
    """An Intel RealSense D4xx (or a recording of one) giving colour + depth aligned to colour.

    serial: device serial number; None takes the first device found.
    width, height [px] and fps [Hz]: requested colour and depth stream modes (a live device must
    support them; in playback the recording's own modes are used).
    align_to_color: True aligns depth to the colour image (frames carry colour intrinsics); False
    aligns colour to the depth image (frames carry depth intrinsics). Either way both images of a
    frame share one set of intrinsics.
    filters: depth post-filters applied in this order before alignment, from ``FILTERS``.
    playback_file: a recording (rosbag2 ``.db3`` or ROS1 ``.bag``) played instead of a device.
    playback_repeat: loop the recording; otherwise reads time out once it has ended.
    playback_realtime: play at the recorded rate (True) or as fast as frames are read (False).
    frame_timeout_s: how long the reader waits for one frameset before counting it as missing [s].
    """

    type: str = "realsense"
    serial: str | None = None
    width: int = 640
    height: int = 480
    fps: int = 30
    align_to_color: bool = True
    filters: tuple[str, ...] = ()
    playback_file: str | None = None
    playback_repeat: bool = True
    playback_realtime: bool = True
    frame_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        if self.type != "realsense":
            raise ConfigError(f"type: expected 'realsense', got {self.type!r}")
        for name in ("width", "height", "fps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ConfigError(f"{name}: must be a positive integer, got {value!r}")
        if self.serial is not None and (not isinstance(self.serial, str) or not self.serial):
            raise ConfigError(f"serial: must be a non-empty string or absent, got {self.serial!r}")
        filters = tuple(self.filters)
        bad = [f for f in filters if f not in FILTERS]
        if bad:
            raise ConfigError(
                f"filters: unknown filter(s) {', '.join(map(repr, bad))}; "
                f"valid choices: {', '.join(FILTERS)}"
            )
        if len(set(filters)) != len(filters):
            raise ConfigError(f"filters: each filter may appear once, got {list(filters)}")
        object.__setattr__(self, "filters", filters)
        if self.playback_file is not None:
            suffix = Path(self.playback_file).suffix
            if suffix not in (".db3", ".bag"):
                raise ConfigError(
                    f"playback_file: {self.playback_file!r} is not a RealSense recording; "
                    "expected a .db3 (rosbag2) or .bag file"
                )
        if not self.frame_timeout_s > 0:
            raise ConfigError(f"frame_timeout_s: must be > 0 s, got {self.frame_timeout_s!r}")

    def build(self, world: MockWorld | None, headset: HeadsetLink | None = None) -> RealSenseCamera:
        """The camera (pyrealsense2 is imported when it connects); world and headset are not
        used."""
        from hal.realsense.camera import RealSenseCamera

        return RealSenseCamera(self)
