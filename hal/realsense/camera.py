"""``RealSenseCamera``: a RealSense device (or recording) read by a background thread."""

from __future__ import annotations

import threading

from hal.base import RgbdCamera
from hal.errors import DeviceNotConnectedError
from hal.latest import LatestFrame
from hal.realsense.config import RealSenseConfig
from hal.realsense.stream import RealSenseStream
from hal.types import CameraIntrinsics, RgbdFrame


class RealSenseCamera(RgbdCamera):
    """Colour + aligned depth from a RealSense; latest frame wins, older ones are dropped.

    ``connect`` starts the pipeline (DeviceConnectionError when no device/file is there, the
    MissingExtraError of the ``realsense`` extra when pyrealsense2 is absent) and a reader thread.
    Frame ``t_ns`` are console monotonic times (see ``hal.realsense.clock``).
    """

    name = "camera"

    def __init__(self, config: RealSenseConfig | None = None) -> None:
        super().__init__()
        self.config = config or RealSenseConfig()
        self._stream: RealSenseStream | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._latest: LatestFrame[RgbdFrame] = LatestFrame()

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics [px] shared by colour and depth of every frame (after alignment)."""
        intrinsics = self._started_stream().intrinsics
        assert intrinsics is not None  # set by RealSenseStream.start, before _stream is assigned
        return intrinsics

    @property
    def depth_scale(self) -> float:
        """Metres per depth unit, from the device (or the recording)."""
        return self._started_stream().depth_scale

    @property
    def serial(self) -> str:
        return self._started_stream().serial

    def _started_stream(self) -> RealSenseStream:
        if self._stream is None:
            raise DeviceNotConnectedError(f"{self.name} is not connected; call connect() first")
        return self._stream

    def _connect(self) -> None:
        stream = RealSenseStream(self.config)
        stream.start()
        self._stream = stream
        self._stop.clear()
        self._latest.reset()
        self._thread = threading.Thread(
            target=self._read_loop, name="realsense-reader", daemon=True
        )
        self._thread.start()

    def _read_loop(self) -> None:
        stream = self._started_stream()
        while not self._stop.is_set():
            try:
                frame = stream.poll(self.config.frame_timeout_s)
                ended = frame is None and stream.ended
            except RuntimeError as exc:  # the SDK's error for a device that went away
                self._latest.finish(failure=f"{stream.source}: streaming stopped: {exc}")
                return
            if frame is not None:
                self._latest.put(frame)
            if ended:
                self._latest.finish(ended=True)
                return

    def _disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.config.frame_timeout_s + 2.0)
            self._thread = None
        if self._stream is not None:
            self._stream.stop()
            self._stream = None

    def read_latest(self, max_age_s: float = 0.2) -> RgbdFrame:
        """Newest frame no older than ``max_age_s`` [s], waiting up to that long for one."""
        self._require_connected()
        source = self._started_stream().source
        return self._latest.read(max_age_s, source, f"{source}: playback has ended "
                                 "(set playback_repeat = true to loop it)")  # fmt: skip
