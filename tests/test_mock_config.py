"""Bad mock configuration fails naming the field and the valid choices."""

from __future__ import annotations

import pytest

from hal.config import HalConfig, load_hal_config
from hal.errors import ConfigError
from hal.factory import build_devices
from hal.mock.world import WorldConfig


def test_unknown_task_names_choices():
    with pytest.raises(ConfigError, match=r"world\.task.*valid choices: pickplace, stack"):
        WorldConfig(task="juggle")


def test_unknown_mode_and_bad_values():
    with pytest.raises(ConfigError, match=r"world\.mode.*human, robot"):
        WorldConfig(mode="ghost")
    with pytest.raises(ConfigError, match=r"headset_rate_hz"):
        WorldConfig(headset_rate_hz=30.0)
    with pytest.raises(ConfigError, match=r"world\.seed: expected int"):
        WorldConfig(seed=True)


def test_unknown_world_field_names_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown field\(s\) colour.*valid fields: task, seed"):
        build_devices(HalConfig(world={"colour": "red"}))


def test_toml_unknown_backend_type(tmp_path):
    p = tmp_path / "hal.toml"
    p.write_text('[hal.camera]\ntype = "kinect"\n')
    with pytest.raises(ConfigError, match=r"type.*valid choices: headset, mock, realsense, uvc"):
        load_hal_config(p)


def test_toml_world_reaches_the_world(tmp_path):
    p = tmp_path / "hal.toml"
    p.write_text('[hal.world]\ntask = "stack"\nseed = 4\n')
    world = build_devices(load_hal_config(p)).world
    assert world is not None and world.task == "stack" and world.seed == 4
