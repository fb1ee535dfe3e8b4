"""Observations from hal devices: the robot's state, the external RGB-D frame, the headset image.

``DeployCalibration`` places the cameras: T_world_cam of the external camera and T_world_base of
the robot, as recorded (``sessions.episode.Calibration``) or taken from the mock world. The
egocentric camera is at the image's head pose. Streams older than ``max_age_s`` raise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from core.robot import DEFAULT_TCP
from hal.base import HeadsetLink, RgbdCamera, RobotArm
from learning.deploy.policy import Observation, ObservationError
from learning.processing.camera import View
from learning.processing.views import ego_view, view_from_intrinsics

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DeployCalibration:
    """T_world_base, T_world_cam (external camera optical frame), T_tool0_tcp: 4x4 [m]."""

    T_world_base: FloatArray
    T_world_cam: FloatArray
    T_tool0_tcp: FloatArray = field(default_factory=lambda: DEFAULT_TCP.copy())


class HalSource:
    """Reads one Observation from a robot, an RGB-D camera and a headset (ego images)."""

    def __init__(
        self,
        robot: RobotArm,
        camera: RgbdCamera,
        headset: HeadsetLink | None,
        calibration: DeployCalibration,
        max_age_s: float = 0.2,
    ) -> None:
        self.robot, self.camera, self.headset = robot, camera, headset
        self.calibration = calibration
        self.max_age_s = max_age_s

    def _ego(self) -> tuple[NDArray[np.uint8], View, int]:
        if self.headset is None:
            raise ObservationError(
                "the policy needs egocentric images but no headset is configured"
            )
        img = self.headset.read_image(self.max_age_s)
        if img is None or img.T_head is None:
            raise ObservationError("no egocentric image (with head pose) from the headset")
        bgr = cv2.imdecode(np.frombuffer(img.jpeg, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ObservationError("egocentric image is not a decodable JPEG")
        rgb: NDArray[np.uint8] = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), np.uint8)
        if not np.all(np.isfinite(img.T_head)):
            raise ObservationError("head pose contains NaN or inf")
        return rgb, ego_view(img.T_head).resized(rgb.shape[:2]), img.t_ns

    def read(self) -> Observation:
        state = self.robot.read_state()
        frame = self.camera.read_latest(self.max_age_s)
        ego, eview, ego_t = self._ego()
        k = frame.intrinsics
        if frame.color.shape[:2] != (k.height, k.width):
            raise ObservationError(
                f"camera image {frame.color.shape[:2]} != intrinsics {k.height}x{k.width}"
            )
        depth = frame.depth.astype(np.float64) * frame.depth_scale
        c = self.calibration
        return Observation(
            t_ns=min(state.t_ns, frame.t_ns, ego_t),
            ext=frame.color,
            ext_view=view_from_intrinsics(k, c.T_world_cam),
            ego=ego,
            ego_view=eview,
            robot=state,
            T_world_base=c.T_world_base,
            T_tool0_tcp=c.T_tool0_tcp,
            depth_m=depth,
        )
