"""``LatestFrame``: the newest frame a camera's reader thread has handed over, and how it ended.

The UVC and RealSense cameras read in a background thread and keep only the newest frame
(latest wins, older ones are dropped). This is the slot they share: the reader ``put``s frames and
``finish``es with a failure or an end of file; ``read`` waits for a frame fresh enough, or raises
what the reader left behind.
"""

from __future__ import annotations

import threading
import time
from typing import Generic, Protocol, TypeVar

from hal.errors import DeviceConnectionError, DeviceTimeoutError


class _Stamped(Protocol):
    @property
    def t_ns(self) -> int: ...


F = TypeVar("F", bound=_Stamped)


class LatestFrame(Generic[F]):
    """One frame slot shared by a reader thread and its callers (thread-safe)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: F | None = None
        self._failure: str | None = None
        self._ended = False

    def reset(self) -> None:
        """Empty the slot for a new connection."""
        with self._cond:
            self._frame, self._failure, self._ended = None, None, False

    def put(self, frame: F) -> None:
        """The reader's newest frame (replaces the one before)."""
        with self._cond:
            self._frame = frame
            self._cond.notify_all()

    def finish(self, *, ended: bool = False, failure: str | None = None) -> None:
        """The reader stopped: the source ended (a file, a recording) or failed (``failure``)."""
        with self._cond:
            self._ended, self._failure = ended, failure
            self._cond.notify_all()

    def read(self, max_age_s: float, source: str, ended: str) -> F:
        """Newest frame no older than ``max_age_s`` [s], waiting up to that long for one.
        DeviceConnectionError: the reader failed (its message); DeviceTimeoutError: no fresh
        frame (naming ``source``), or the source has ended (message ``ended``)."""
        deadline = time.monotonic() + max_age_s
        with self._cond:
            while True:
                frame = self._frame
                if frame is not None and time.monotonic_ns() - frame.t_ns <= max_age_s * 1e9:
                    return frame
                if self._failure is not None:
                    raise DeviceConnectionError(self._failure)
                if self._ended:
                    raise DeviceTimeoutError(ended)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise DeviceTimeoutError(f"{source}: no frame newer than {max_age_s} s")
                self._cond.wait(remaining)
