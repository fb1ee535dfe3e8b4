"""Contract tests: every backend through its ABC (for now: mock), and the config registry that
selects backends by ``type``."""

from __future__ import annotations

import itertools
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from hal.base import Device, HeadsetLink, RgbdCamera, RobotArm
from hal.config import HalConfig, MockCameraConfig, backend_types, config_from_dict
from hal.errors import (
    ConfigError,
    DeviceAlreadyConnectedError,
    DeviceConnectionError,
    DeviceNotConnectedError,
)
from hal.factory import build_devices
from hal.mock.camera import MockCamera
from hal.registry import CAMERAS, ROBOTS


@pytest.fixture
def devices():
    return build_devices(HalConfig())


def _read(dev: Device) -> int:
    if isinstance(dev, HeadsetLink):
        return dev.read_latest(1.0).t_ns
    if isinstance(dev, RgbdCamera):
        return dev.read_latest(1.0).t_ns
    assert isinstance(dev, RobotArm)
    return dev.read_state().t_ns


@pytest.mark.parametrize("kind", ["headset", "camera", "robot"])
def test_lifecycle_and_errors(devices, kind):
    dev = getattr(devices, kind)
    assert not dev.is_connected
    with pytest.raises(DeviceNotConnectedError):
        _read(dev)
    with pytest.raises(DeviceNotConnectedError):
        dev.disconnect()
    dev.connect()
    with pytest.raises(DeviceAlreadyConnectedError):
        dev.connect()
    assert issubclass(DeviceAlreadyConnectedError, DeviceConnectionError)
    assert issubclass(DeviceNotConnectedError, ConnectionError)
    dev.disconnect()
    with dev:
        assert dev.is_connected
    assert not dev.is_connected


@pytest.mark.parametrize("kind", ["headset", "camera", "robot"])
def test_timestamps_monotonic(devices, kind):
    dev = getattr(devices, kind)
    with dev:
        stamps = []
        for _ in range(6):
            stamps.append(_read(dev))
            devices.world.step(0.05)
        assert all(b > a for a, b in itertools.pairwise(stamps))


def test_shared_world_and_types(devices):
    assert devices.headset.world is devices.camera.world is devices.robot.world is devices.world
    with devices.headset as h, devices.camera as c, devices.robot as r:
        s = h.read_latest()
        assert s.hand_joints is not None and s.hand_joints.shape == (25, 3)
        f = c.read_latest()
        assert f.color.shape == (480, 640, 3) and f.color.dtype == np.uint8
        assert f.depth.dtype == np.uint16 and f.depth_scale == pytest.approx(0.001)
        st = r.read_state()
        assert st.q.shape == (6,) and st.T_base_tcp.shape == (4, 4)
        assert not h.stale


def test_each_kind_lists_its_registered_types():
    assert backend_types("headset") == ["mock", "quest"]
    assert backend_types("camera") == ["headset", "mock", "realsense", "uvc"]
    assert backend_types("robot") == ["mock", "ur"]
    with pytest.raises(ConfigError, match=r"unknown device kind 'lidar'.*headset, camera, robot"):
        config_from_dict("lidar", {})


@pytest.mark.parametrize("kind", ["headset", "camera", "robot"])
def test_unknown_type_lists_the_valid_ones(kind):
    with pytest.raises(ConfigError) as err:
        config_from_dict(kind, {"type": "teleporter"})
    message = str(err.value)
    assert f"[hal.{kind}].type: unknown {kind} backend 'teleporter'" in message
    assert f"valid choices: {', '.join(backend_types(kind))}" in message


def test_a_registered_config_is_parsed_and_built_by_its_type():
    @dataclass(frozen=True)
    class LoopbackCameraConfig:
        type: str = "loopback-test"
        fps: float = 5.0

        def build(self, world: object, headset: object = None) -> MockCamera:
            return MockCamera(MockCameraConfig(fps=self.fps))

    CAMERAS.register("loopback-test")(LoopbackCameraConfig)
    try:
        config = config_from_dict("camera", {"type": "loopback-test", "fps": 2.0})
        assert config == LoopbackCameraConfig(fps=2.0)
        assert "loopback-test" in backend_types("camera")
        camera = build_devices(HalConfig(camera=config)).camera
        assert isinstance(camera, MockCamera) and camera.config.fps == 2.0
        with pytest.raises(ConfigError, match=r"unknown field\(s\) gain.*valid fields: fps"):
            config_from_dict("camera", {"type": "loopback-test", "gain": 1})
    finally:
        CAMERAS._classes.pop("loopback-test")
        CAMERAS._fields.pop("loopback-test")


def test_registration_refuses_a_mismatched_or_duplicate_type():
    @dataclass(frozen=True)
    class Mislabelled:
        type: str = "other"

    with pytest.raises(TypeError, match=r"'type' field must default to 'thing'"):
        ROBOTS.register("thing")(Mislabelled)  # type: ignore[arg-type]

    class NotADataclass:
        type = "thing"

    with pytest.raises(TypeError, match="must be a dataclass"):
        ROBOTS.register("thing")(NotADataclass)  # type: ignore[arg-type]

    @dataclass(frozen=True)
    class SecondUR:
        type: str = "ur"

    with pytest.raises(ValueError, match=r"robot backend 'ur' is already registered"):
        ROBOTS.register("ur")(SecondUR)  # type: ignore[arg-type]
    assert backend_types("robot") == ["mock", "ur"]


def test_configs_register_without_importing_an_sdk(tmp_path):
    """Loading a config naming realsense and ur imports neither pyrealsense2 nor ur_rtde;
    building the devices does not either (their SDKs load when they connect)."""
    toml = tmp_path / "hal.toml"
    toml.write_text('[hal.camera]\ntype = "realsense"\n[hal.robot]\ntype = "ur"\n'
                    'host = "127.0.0.2"\n[hal.headset]\ntype = "quest"\nport = 0\n')
    script = (
        "import sys\n"
        "from hal.config import load_hal_config\n"
        "from hal.factory import build_devices\n"
        f"cfg = load_hal_config({str(toml)!r})\n"
        "sdks = ('pyrealsense2', 'rtde_control', 'rtde_receive', 'rtde_io', 'dashboard_client')\n"
        "loaded = [m for m in sdks if m in sys.modules]\n"
        "d = build_devices(cfg)\n"
        "loaded += [m for m in sdks if m in sys.modules]\n"
        "print(type(d.camera).__name__, type(d.robot).__name__, type(d.headset).__name__,"
        " d.world, loaded)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert out.stdout.split() == ["RealSenseCamera", "URRobot", "QuestHeadsetLink", "None", "[]"]
