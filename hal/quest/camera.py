"""The headset's passthrough stream as a camera (``[hal.cameras.<name>] type = "headset"``).

It reads the session's headset link (``HeadsetLink.read_image``), whichever backend that is, and
hands out its JPEG images decoded, with the intrinsics and the camera's pose at exposure
(``T_head @ T_head_cam``, headset track frame) where the headset reports them. The link's
lifecycle stays the session's: connecting this camera only needs the link connected.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from hal.base import Camera, HeadsetLink
from hal.errors import ConfigError, DeviceNotConnectedError, DeviceTimeoutError
from hal.registry import CAMERAS
from hal.types import ColorFrame

if TYPE_CHECKING:
    from hal.mock.world import MockWorld


@CAMERAS.register("headset")
@dataclass(frozen=True)
class HeadsetCameraConfig:
    """The passthrough camera of the ``[hal.headset]`` link; no settings of its own."""

    type: str = "headset"

    def build(self, world: MockWorld | None, headset: HeadsetLink | None = None) -> HeadsetCamera:
        """The camera over ``headset``; ConfigError when the session has no headset link."""
        if headset is None:
            raise ConfigError("a 'headset' camera reads the headset link, and there is none")
        return HeadsetCamera(headset)


class HeadsetCamera(Camera):
    """Egocentric JPEG images of a headset link as colour frames."""

    def __init__(self, link: HeadsetLink) -> None:
        super().__init__()
        self.link = link

    def _connect(self) -> None:
        if not self.link.is_connected:
            raise DeviceNotConnectedError("headset camera: connect the headset link first")

    def _disconnect(self) -> None:
        pass  # the link is the session's

    def read_latest(self, max_age_s: float = 0.2) -> ColorFrame:
        self._require_connected()
        img = self.link.read_image(max_age_s)
        if img is None:
            raise DeviceTimeoutError(f"headset camera: no egocentric image newer than "
                                     f"{max_age_s} s (the headset sends none?)")  # fmt: skip
        bgr = cv2.imdecode(np.frombuffer(img.jpeg, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DeviceTimeoutError(f"headset camera: image {img.seq} is not a decodable JPEG")
        pose = None
        if img.T_head is not None and img.T_head_cam is not None:
            pose = np.asarray(img.T_head, np.float64) @ np.asarray(img.T_head_cam, np.float64)
        rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
        return ColorFrame(rgb, img.intrinsics, img.t_ns, "headset", img.seq, pose)
