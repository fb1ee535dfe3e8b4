"""The newest-frame slot the UVC and RealSense readers share (hal/latest.py)."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import pytest

from hal.errors import DeviceConnectionError, DeviceTimeoutError
from hal.latest import LatestFrame


@dataclass(frozen=True)
class Frame:
    t_ns: int
    n: int


def test_a_fresh_frame_is_returned_a_stale_one_is_not() -> None:
    slot: LatestFrame[Frame] = LatestFrame()
    slot.put(Frame(time.monotonic_ns() - 500_000_000, 1))  # 0.5 s old
    with pytest.raises(DeviceTimeoutError, match=r"cam 0: no frame newer than 0\.05 s"):
        slot.read(0.05, "cam 0", "ended")
    slot.put(Frame(time.monotonic_ns(), 2))
    assert slot.read(0.05, "cam 0", "ended").n == 2


def test_a_reader_waits_for_the_next_frame() -> None:
    slot: LatestFrame[Frame] = LatestFrame()
    threading.Timer(0.05, lambda: slot.put(Frame(time.monotonic_ns(), 7))).start()
    assert slot.read(5.0, "cam", "ended").n == 7


def test_failure_and_end_are_raised_with_their_messages_until_reset() -> None:
    slot: LatestFrame[Frame] = LatestFrame()
    slot.finish(failure="cam: unplugged")
    with pytest.raises(DeviceConnectionError, match="cam: unplugged"):
        slot.read(1.0, "cam", "ended")
    slot.reset()
    slot.finish(ended=True)
    with pytest.raises(DeviceTimeoutError, match="the file has ended"):
        slot.read(1.0, "cam", "the file has ended")
    slot.reset()
    with pytest.raises(DeviceTimeoutError, match="no frame newer"):
        slot.read(0.01, "cam", "ended")
