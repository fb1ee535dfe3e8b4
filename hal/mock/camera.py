"""MockCamera: an RgbdCamera of the mock world: its external RealSense-like view, or a camera fixed
near the operator's typical head viewpoint (``mount = "head_fixed"``)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from hal.base import RgbdCamera
from hal.errors import DeviceTimeoutError
from hal.mock.config import MockCameraConfig
from hal.mock.world import MockWorld
from hal.types import FloatArray, RgbdFrame


class MockCamera(RgbdCamera):
    """Renders the shared world's external view at most once per frame period (world clock);
    between frames ``read_latest`` returns the last frame while it is younger than ``max_age_s``.
    A restarted world (new ``generation``: its clock starts again) is rendered afresh: a frame
    of the old set-up is never handed out as the new one's."""

    def __init__(self, config: MockCameraConfig | None = None, world: MockWorld | None = None):
        super().__init__()
        self.config = config or MockCameraConfig()
        self.world = world or MockWorld()
        self._last: RgbdFrame | None = None
        self._generation = 0

    @property
    def T_world_cam(self) -> FloatArray:
        """Where the camera truly is (optical frame in world [m]): what a calibration of it
        measures; the simulation's truth, for tests and the mock world's own deployment."""
        if self.config.mount == "head_fixed":
            return self.world.T_world_head_cam
        return np.array(self.world.T_world_cam, dtype=np.float64)

    def _render(self) -> RgbdFrame:
        if self.config.mount == "head_fixed":
            return self.world.render_fixed(self.world.T_world_head_cam, self.config.serial)
        return dataclasses.replace(self.world.render_external(), serial=self.config.serial)

    def _connect(self) -> None:
        self._last = None

    def _disconnect(self) -> None:
        self._last = None

    def read_latest(self, max_age_s: float = 0.2) -> RgbdFrame:
        self._require_connected()
        period_s = 1.0 / self.config.fps
        last = self._last
        if self._generation != self.world.generation:
            last, self._generation = None, self.world.generation
        if last is None or (self.world.t_ns - last.t_ns) * 1e-9 >= period_s:
            last = self._last = self._render()
        age_s = (self.world.t_ns - last.t_ns) * 1e-9
        if age_s > max_age_s:
            if self.world.running:
                time.sleep(min(max_age_s, period_s))
                return self.read_latest(max_age_s)
            raise DeviceTimeoutError(f"camera: newest frame is {age_s:.3f} s old (> {max_age_s} s)")
        return last
