"""The two camera views of a step: the calibrated external camera and the headset's camera.

The external camera's intrinsics and pose come from the episode's calibration. The egocentric
camera sits at the head pose (head frame: x forward, y left, z up) looking forward; its intrinsics
are ``EGO_INTRINSICS`` unless the recording provides them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from core.camera import View
from hal.types import CameraIntrinsics

FloatArray = NDArray[np.float64]

#: Optical frame (x right, y down, z forward) in the head frame (x forward, y left, z up).
T_HEAD_OPTICAL = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

#: Passthrough camera model used when a recording carries none (90 deg horizontal FOV, 640x480).
EGO_INTRINSICS = CameraIntrinsics(640, 480, 320.0, 320.0, 320.0, 240.0)


def view_from_intrinsics(k: CameraIntrinsics, T_world_cam: FloatArray) -> View:
    return View(k.K, (k.height, k.width), np.asarray(T_world_cam, np.float64))


def ego_view(T_world_head: FloatArray, k: CameraIntrinsics = EGO_INTRINSICS) -> View:
    """The headset camera at head pose ``T_world_head`` (4x4, world)."""
    return view_from_intrinsics(k, np.asarray(T_world_head) @ T_HEAD_OPTICAL)
