"""UR config validation, backend selection, missing extra and unreachable controller."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from hal.config import config_from_dict
from hal.errors import ConfigError, DeviceConnectionError, MissingExtraError
from hal.types import SafetyMode
from hal.ur import URConfig, URRobot, safety_mode_from_ur
from hal.ur.interpolator import JointInterpolator
from hal.ur.rtde_protocol import variable_type


@pytest.mark.parametrize("module", ["rtde_control", "rtde_receive", "rtde_io", "dashboard_client"])
def test_ur_rtde_imports(module: str) -> None:
    try:
        importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - the message is the point
        pytest.fail(f"ur_rtde's {module} cannot be imported ({exc}); pip install 'armimic[ur]'")


def test_config_selects_the_ur_backend() -> None:
    config = config_from_dict("robot", {"type": "ur", "host": "192.168.1.10", "frequency": 500})
    assert isinstance(config, URConfig)
    assert config.frequency == 500
    assert type(config.build(None)) is URRobot
    no_gripper = config_from_dict("robot", {"type": "ur", "host": "ur3e", "gripper_output": -1})
    assert no_gripper.gripper_output is None


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({}, "host: required"),
        ({"host": "192.168.1.300"}, "not a valid IP address"),
        ({"host": "127.0.0.2", "frequency": 200}, "frequency: must be 125 or 500 Hz"),
        ({"host": "127.0.0.2", "lookahead_time": 0.5}, "0.5 s is outside [0.03, 0.2] s"),
        ({"host": "127.0.0.2", "gain": 50}, "gain"),
        ({"host": "127.0.0.2", "max_step_rad": 2.0}, "max_step_rad"),
        ({"host": "127.0.0.2", "gripper_output": 9}, "gripper_output"),
        ({"host": "127.0.0.2", "rtde_port": 30005}, "unknown field"),
    ],
)
def test_bad_fields_name_the_field(fields: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=r"\[hal.robot\]") as err:
        config_from_dict("robot", {"type": "ur", **fields})
    assert message in str(err.value)


def test_missing_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rtde_control", None)
    with pytest.raises(MissingExtraError, match=r"armimic\[ur\]"):
        URRobot(URConfig(host="127.0.0.2")).connect()


def test_unreachable_controller_names_host_and_port() -> None:
    robot = URRobot(URConfig(host="127.0.0.99", connect_timeout_s=2.0))
    with pytest.raises(DeviceConnectionError, match=r"127\.0\.0\.99:30004"):
        robot.connect()
    assert not robot.is_connected


def test_safety_modes_map_to_typed_states() -> None:
    assert safety_mode_from_ur(1) is SafetyMode.NORMAL
    assert safety_mode_from_ur(2) is SafetyMode.NORMAL
    assert safety_mode_from_ur(3) is SafetyMode.PROTECTIVE_STOP
    assert safety_mode_from_ur(5) is SafetyMode.PROTECTIVE_STOP
    assert safety_mode_from_ur(7) is SafetyMode.EMERGENCY_STOP
    assert safety_mode_from_ur(9) is SafetyMode.EMERGENCY_STOP


def test_interpolator_reaches_each_target_over_the_command_interval() -> None:
    interp = JointInterpolator(np.zeros(6), t=0.0, min_s=0.008, max_s=0.2)
    interp.add_target(np.full(6, 0.1), t=0.04)  # first target: over the time since reset
    np.testing.assert_allclose(interp(0.06), np.full(6, 0.05))
    np.testing.assert_allclose(interp(0.08), np.full(6, 0.1))
    interp.add_target(np.full(6, 0.2), t=0.12)
    np.testing.assert_allclose(interp(0.12 + 0.04), np.full(6, 0.15))
    interp.add_target(np.full(6, 0.3), t=5.0)  # after a pause: capped at max_s
    np.testing.assert_allclose(interp(5.2), np.full(6, 0.3))


def test_rtde_variable_types() -> None:
    assert variable_type("actual_q") == "VECTOR6D"
    assert variable_type("input_int_register_24") == "INT32"
    assert variable_type("output_double_register_47") == "DOUBLE"
    assert variable_type("input_bit_register_64") == "BOOL"
    assert variable_type("input_int_register_48") == "NOT_FOUND"
    assert variable_type("nonsense") == "NOT_FOUND"
