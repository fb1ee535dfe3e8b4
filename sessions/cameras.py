"""The further cameras of a live session (``[hal.cameras.<name>]``): read at the camera rate,
recorded as views of their own names (``sessions.schema.cam_topic``), placed where their pose
is known.

A ``headset`` camera is not among them: the headset's images are recorded as the ``ego`` view
already. A camera's pose in the session's world frame comes from the simulated world when it
reveals its set-up, else from the camera's stored ``track_cam`` calibration (stored per camera
name, ``armimic calibrate camera --camera NAME``), else it is unknown (not recorded).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hal.base import Camera
from hal.errors import DeviceTimeoutError
from hal.factory import Devices
from hal.mock.camera import MockCamera
from hal.quest.camera import HeadsetCamera
from hal.types import CameraFrame, FloatArray
from sessions.anchor import stored_camera


class ExtraCameras:
    """The latest frame of each further camera; ``read`` polls them all (a camera with no fresh
    frame keeps its last one, and the recorder writes a frame once)."""

    def __init__(self, devices: Devices) -> None:
        self.cameras: dict[str, Camera] = {
            name: cam for name, cam in devices.extra_cameras.items()
            if not isinstance(cam, HeadsetCamera)
        }  # fmt: skip
        self.frames: dict[str, CameraFrame] = {}

    def read(self) -> None:
        for name, cam in self.cameras.items():
            try:
                self.frames[name] = cam.read_latest()
            except DeviceTimeoutError:
                continue

    def reset(self) -> None:
        """Forget the frames (a new set-up: none of the old one is handed out as its own)."""
        self.frames.clear()

    def poses(self, root: Path, revealed: bool,
              T_world_track: FloatArray | None) -> dict[str, FloatArray]:  # fmt: skip
        """Each camera's optical frame in the session's world frame (4x4 [m]) where known;
        revealed: the simulated world hands out its truth; T_world_track: the headset's
        tracking frame in world (None while no world frame is set: no pose is known)."""
        out: dict[str, FloatArray] = {}
        if T_world_track is None:
            return out
        for name, cam in self.cameras.items():
            T_track_cam: FloatArray | None = None
            if revealed and isinstance(cam, MockCamera):  # the mock world's track frame is world
                T_track_cam = cam.T_world_cam
            else:
                anchor = stored_camera(root, name)
                T_track_cam = None if anchor is None else anchor.T_track_cam
            if T_track_cam is not None:
                out[name] = np.asarray(T_world_track, np.float64) @ T_track_cam
        return out
