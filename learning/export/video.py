"""One camera's videos in a LeRobotDataset v3.0: episodes appended to mp4 shards with PyAV.

Frame i of a file has the presentation time i / fps [s], so an episode's frames start at its
``from_timestamp`` in the file, as LeRobot's reader expects (it decodes the frame at
``from_timestamp + timestamp``, tolerance 1e-4 s). GOP 2 (a key frame every second frame) is
LeRobot's own setting: random access decodes at most one frame before the one asked for.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
from numpy.typing import NDArray

from learning.export.shards import CHUNKS_SIZE, VIDEO_FILE_MB, VIDEO_PATH, Shard

#: Encoders and their options. libx264 (H.264) is the default: on this project's small images it
#: keeps more detail than AV1 at LeRobot's settings (PSNR measured in tests/test_export_lerobot.py)
#: and every decoder and browser plays it; libsvtav1 with crf 30 / preset 12 is what LeRobot's
#: own recorder writes. Both in yuv420p, the pixel format LeRobot writes and decoders expect.
CODECS: dict[str, dict[str, str]] = {
    "libx264": {"g": "2", "crf": "18"},
    "libsvtav1": {"g": "2", "crf": "30", "preset": "12"},
}
PIX_FMT = "yuv420p"


@dataclass(frozen=True)
class VideoSpan:
    """Where one episode lies in a camera's videos: the file and its times in it [s]."""

    shard: Shard
    from_timestamp: float
    to_timestamp: float


@contextmanager
def _normal_scheduling() -> Iterator[None]:
    """Keep the calling thread on the scheduler it had. SVT-AV1, run as root, switches the
    thread that starts its encoder to real-time SCHED_FIFO 99 and leaves it there; everything
    the process starts afterwards (a browser, a trainer) would inherit it and could starve
    the machine (seen: headless Chromium spinning both cores at real-time priority). A no-op
    where the OS has no such call (macOS)."""
    if not hasattr(os, "sched_getscheduler"):
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        if os.sched_getscheduler(0) != policy:
            os.sched_setscheduler(0, policy, param)


class VideoShardWriter:
    """Appends episodes of one camera (``key``: the feature name) to mp4 files under ``root``;
    starts the next file once the current one holds ``max_mb`` MB."""

    def __init__(
        self,
        root: Path,
        key: str,
        fps: int,
        codec: str = "libx264",
        max_mb: float = VIDEO_FILE_MB,
    ) -> None:
        if codec not in CODECS:
            raise ValueError(f"unknown video codec {codec!r}; valid: {', '.join(CODECS)}")
        self.root, self.key, self.fps, self.codec, self.max_mb = root, key, fps, codec, max_mb
        self.shard = Shard()
        self._container: Any = None
        self._stream: Any = None
        self._frames = 0
        self._bytes = 0

    @property
    def path(self) -> Path:
        return self.root / self.shard.path(VIDEO_PATH, video_key=self.key)

    def _open(self, height: int, width: int) -> None:
        if self.codec == "libsvtav1":
            # SVT-AV1 prints its banner and config to stderr at every encoder start, between
            # the export's progress lines, unless SVT_LOG says otherwise (1: errors only); it
            # reads the variable then, so a user's own setting is kept.
            os.environ.setdefault("SVT_LOG", "1")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), "w")
        stream = self._container.add_stream(self.codec, rate=self.fps, options=CODECS[self.codec])
        stream.width, stream.height, stream.pix_fmt = width, height, PIX_FMT
        self._stream = stream
        self._frames = self._bytes = 0

    def _mux(self, packets: list[Any]) -> None:
        for packet in packets:
            self._bytes += packet.size
            self._container.mux(packet)

    def _finish(self) -> None:
        if self._container is None:
            return
        self._mux(self._stream.encode())
        self._container.close()
        self._container = None

    def add_episode(self, frames: NDArray[np.uint8]) -> VideoSpan:
        """Encode (T, H, W, 3) uint8 RGB frames; returns where they went. The current file is
        closed first when the packets muxed into it reach ``max_mb`` (an encoder holding frames
        back for look-ahead may have muxed none yet, and the file may not exist on disk)."""
        with _normal_scheduling():
            if self._container is not None and self._bytes >= self.max_mb * 2**20:
                self._finish()
                self.shard = self.shard.next(CHUNKS_SIZE)
            if self._container is None:
                self._open(*frames.shape[1:3])
            start = self._frames
            time_base = Fraction(1, self.fps)
            for img in frames:
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
                frame.pts, frame.time_base = self._frames, time_base
                self._mux(self._stream.encode(frame))
                self._frames += 1
        return VideoSpan(self.shard, start / self.fps, self._frames / self.fps)

    def close(self) -> None:
        with _normal_scheduling():
            self._finish()


def video_info(path: Path) -> dict[str, Any]:
    """The ``info`` block LeRobot keeps per video feature in info.json (``get_video_info``)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": None if stream.base_rate is None else int(stream.base_rate),
            "video.channels": 3,
            "has_audio": len(container.streams.audio) > 0,
        }
