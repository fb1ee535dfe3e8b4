"""``UvcCamera``: a webcam or a video file through OpenCV's ``VideoCapture``, read by a thread.

Timing is what the host sees: OpenCV gives no exposure time a UVC device would agree on, so each
frame is stamped (console monotonic) when ``read`` hands it over. A video file is paced at its
own frame rate, so it behaves like a camera: frames arrive at that rate and age as they would.
A device that stops giving frames is reopened up to ``reconnect_attempts`` times in a row;
then ``read_latest`` raises DeviceConnectionError naming the source.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np

from hal.base import Camera
from hal.errors import DeviceConnectionError
from hal.latest import LatestFrame
from hal.types import ColorFrame
from hal.uvc.config import UvcConfig


class UvcCamera(Camera):
    """Colour frames of ``config.source``; latest frame wins, older ones are dropped."""

    def __init__(self, config: UvcConfig | None = None) -> None:
        super().__init__()
        self.config = config or UvcConfig()
        self._cap: cv2.VideoCapture | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._latest: LatestFrame[ColorFrame] = LatestFrame()

    @property
    def source(self) -> str:
        return f"uvc camera {self.config.source!r}"

    @property
    def is_file(self) -> bool:
        """Whether the source is a video file (paced at its frame rate) rather than a device."""
        s = self.config.source
        return isinstance(s, str) and Path(s).is_file()

    def _open(self) -> cv2.VideoCapture:
        c = self.config
        if isinstance(c.source, str) and not c.source.startswith("/dev/") and not self.is_file:
            raise DeviceConnectionError(f"{self.source}: no such device or video file")
        cap = cv2.VideoCapture(c.source)
        if not cap.isOpened():
            cap.release()
            raise DeviceConnectionError(f"{self.source}: OpenCV cannot open it")
        cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, c.frame_timeout_s * 1000.0)
        if not self.is_file:
            for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, c.width),
                                (cv2.CAP_PROP_FRAME_HEIGHT, c.height), (cv2.CAP_PROP_FPS, c.fps)):
                if value is not None:
                    cap.set(prop, float(value))
        return cap

    def _connect(self) -> None:
        self._cap = self._open()
        self._stop.clear()
        self._latest.reset()
        self._thread = threading.Thread(target=self._read_loop, name="uvc-reader", daemon=True)
        self._thread.start()

    def _disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.config.frame_timeout_s + 2.0)
            self._thread = None
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _period_s(self, cap: cv2.VideoCapture) -> float:
        """A file's frame period [s] (its own rate, or ``fps``; 30 Hz when it says none)."""
        fps = self.config.fps or cap.get(cv2.CAP_PROP_FPS) or 30.0
        return 1.0 / fps

    def _read_loop(self) -> None:
        assert self._cap is not None
        cap, n, failures, rewound = self._cap, 0, 0, False
        next_s = time.monotonic()
        while not self._stop.is_set():
            ok, bgr = cap.read()
            if not ok or bgr is None:
                if self.is_file:
                    if self.config.loop and not rewound and n > 0:
                        cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                        rewound = True
                        continue
                    empty = f"{self.source}: the video file holds no frame"
                    self._latest.finish(ended=True, failure=None if n else empty)
                    return
                failures += 1
                if failures > self.config.reconnect_attempts:
                    self._latest.finish(failure=f"{self.source}: no frame after {failures} "
                                                "attempts (unplugged, or taken by another "
                                                "program?)")  # fmt: skip
                    return
                reopened = self._reopen(cap)
                if reopened is None:
                    return
                cap = reopened
                continue
            if self.is_file:
                next_s += self._period_s(cap)
                self._stop.wait(max(0.0, next_s - time.monotonic()))
            failures, rewound, n = 0, False, n + 1
            frame = self._frame(bgr, time.monotonic_ns(), n)
            if frame is None:
                return
            self._latest.put(frame)

    def _reopen(self, cap: cv2.VideoCapture) -> cv2.VideoCapture | None:
        cap.release()
        self._stop.wait(self.config.frame_timeout_s)
        try:
            self._cap = self._open()
        except DeviceConnectionError as exc:
            self._cap = None
            self._latest.finish(failure=f"{exc} (reconnecting)")
            return None
        return self._cap

    def _frame(self, bgr: np.ndarray, t_ns: int, n: int) -> ColorFrame | None:
        k = self.config.intrinsics
        h, w = bgr.shape[:2]
        if k is not None and (k.height, k.width) != (h, w):
            self._latest.finish(failure=f"{self.source}: frames are {w}x{h} but the configured "
                                        f"intrinsics are for {k.width}x{k.height}")  # fmt: skip
            return None
        rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
        return ColorFrame(rgb, k, t_ns, str(self.config.source), n)

    def read_latest(self, max_age_s: float = 0.2) -> ColorFrame:
        """Newest frame no older than ``max_age_s`` [s], waiting up to that long for one.
        DeviceConnectionError: the source broke (reconnecting failed); DeviceTimeoutError: no
        fresh frame, or a video file has ended (``loop = false``)."""
        self._require_connected()
        return self._latest.read(max_age_s, self.source, f"{self.source}: the video file has "
                                 "ended (set loop = true to repeat it)")  # fmt: skip
