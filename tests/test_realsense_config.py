"""RealSense config validation, backend selection and the missing-extra message."""

from __future__ import annotations

import sys
import time

import pytest

from hal.config import config_from_dict
from hal.errors import ConfigError, MissingExtraError
from hal.realsense import RealSenseCamera, RealSenseConfig
from hal.realsense.clock import FrameClock


def test_config_selects_the_realsense_backend() -> None:
    config = config_from_dict(
        "camera", {"type": "realsense", "serial": "123", "fps": 15, "filters": ["spatial"]}
    )
    assert isinstance(config, RealSenseConfig)
    assert config.filters == ("spatial",)
    assert type(config.build(None)) is RealSenseCamera


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"width": 0}, "width: must be a positive integer"),
        ({"fps": "30"}, "fps: must be a positive integer"),
        ({"filters": ["decimation"]}, "valid choices: spatial, temporal, hole_filling"),
        ({"filters": ["spatial", "spatial"]}, "each filter may appear once"),
        ({"playback_file": "scene.mp4"}, "expected a .db3"),
        ({"serial": ""}, "serial: must be a non-empty string"),
        ({"frame_timeout_s": 0}, "frame_timeout_s"),
        ({"exposure": 3}, "unknown field"),
    ],
)
def test_bad_fields_name_the_field(fields: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=r"\[hal.camera\]") as err:
        config_from_dict("camera", {"type": "realsense", **fields})
    assert message in str(err.value)


def test_missing_sdk_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    with pytest.raises(MissingExtraError, match=r"armimic\[realsense\]"):
        RealSenseCamera(RealSenseConfig()).connect()


def test_device_clock_maps_onto_the_monotonic_clock() -> None:
    clock = FrameClock(trust_wall_clock=False)
    arrival = 5_000_000_000
    assert clock.to_monotonic_ns(100.0, "hardware_clock", arrival) == arrival
    # a later frame that arrived with more latency keeps its device-clock spacing
    later = clock.to_monotonic_ns(133.0, "hardware_clock", arrival + 40_000_000)
    assert later == arrival + 33_000_000
    # a timestamp going backwards (playback looped) starts a new offset
    looped = clock.to_monotonic_ns(0.0, "hardware_clock", arrival + 90_000_000)
    assert looped == arrival + 90_000_000


def test_wall_clock_domain_maps_to_the_past() -> None:
    clock = FrameClock()
    now_wall_ms = time.time_ns() / 1e6
    t_ns = clock.to_monotonic_ns(now_wall_ms - 20.0, "global_time", time.monotonic_ns())
    assert 0 < time.monotonic_ns() - t_ns < 10_000_000_000
