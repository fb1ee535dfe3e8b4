"""Configuration of the UVC backend (``[hal.cameras.<name>] type = "uvc"``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from hal.errors import ConfigError
from hal.registry import CAMERAS
from hal.types import CameraIntrinsics

if TYPE_CHECKING:
    from hal.base import HeadsetLink
    from hal.mock.world import MockWorld
    from hal.uvc.camera import UvcCamera


@CAMERAS.register("uvc")
@dataclass(frozen=True)
class UvcConfig:
    """A webcam through OpenCV's ``VideoCapture``: colour only, no depth.

    source: a device index (0: the first camera), a device path (``/dev/video2``) or a video
    file (played at its own frame rate, looping when ``loop``). width, height [px] and fps [Hz]:
    the mode asked of a device (None: its default; a file plays as recorded). fx, fy, cx, cy:
    the pinhole intrinsics [px] of the images (all four, or none: frames then carry no
    intrinsics and cannot be masked or placed until calibrated). frame_timeout_s: a read that
    gives no frame for this long counts as a failure [s]; reconnect_attempts: failures in a
    row (each followed by reopening the source) before the camera reports its link broken.
    """

    type: str = "uvc"
    source: int | str = 0
    width: int | None = None
    height: int | None = None
    fps: float | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    loop: bool = True
    frame_timeout_s: float = 1.0
    reconnect_attempts: int = 3

    def __post_init__(self) -> None:
        s = self.source
        if isinstance(s, bool) or not isinstance(s, int | str) or s == "" or (
                isinstance(s, int) and s < 0):  # fmt: skip
            raise ConfigError(f"source: a device index >= 0, a device path or a video file, "
                              f"got {s!r}")  # fmt: skip
        for name in ("width", "height"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v <= 0):
                raise ConfigError(f"{name}: must be a positive integer or absent, got {v!r}")
        if self.fps is not None and not self.fps > 0:
            raise ConfigError(f"fps: must be > 0 or absent, got {self.fps!r}")
        given = [n for n in ("fx", "fy", "cx", "cy") if getattr(self, n) is not None]
        if given and len(given) != 4:
            raise ConfigError(f"intrinsics: give all of fx, fy, cx, cy or none, got only "
                              f"{', '.join(given)}")  # fmt: skip
        if given and (self.width is None or self.height is None):
            raise ConfigError("intrinsics: fx, fy, cx, cy need the width and height they "
                              "apply to")
        if not self.frame_timeout_s > 0:
            raise ConfigError(f"frame_timeout_s: must be > 0 s, got {self.frame_timeout_s!r}")
        if isinstance(self.reconnect_attempts, bool) or self.reconnect_attempts < 0:
            raise ConfigError(f"reconnect_attempts: must be >= 0, got "
                              f"{self.reconnect_attempts!r}")  # fmt: skip

    @property
    def intrinsics(self) -> CameraIntrinsics | None:
        """The configured pinhole model [px], or None when none is given."""
        if self.fx is None or self.fy is None or self.cx is None or self.cy is None:
            return None
        assert self.width is not None and self.height is not None  # checked in __post_init__
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    def build(self, world: MockWorld | None, headset: HeadsetLink | None = None) -> UvcCamera:
        """The camera (opened when it connects); world and headset are not used."""
        from hal.uvc.camera import UvcCamera

        return UvcCamera(self)
