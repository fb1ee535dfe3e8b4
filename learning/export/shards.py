"""Where a LeRobotDataset v3.0 keeps its files: chunk folders of numbered files, path templates.

LeRobot (``lerobot.datasets.utils``, v0.4.4) names every sharded file
``chunk-{chunk_index:03d}/file-{file_index:03d}`` and starts a new chunk folder after
``chunks_size`` files (``update_chunk_file_indices``); episodes are appended to the current file
until it reaches its size limit.
"""

from __future__ import annotations

from dataclasses import dataclass

CHUNK_FILE_PATTERN = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE_PATTERN + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE_PATTERN + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE_PATTERN + ".parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"

#: LeRobot's defaults: files per chunk folder, and the size [MB] at which a data / video file
#: is closed and the next one started.
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200


@dataclass(frozen=True)
class Shard:
    """One file of a sharded table or video: its chunk folder and file number."""

    chunk_index: int = 0
    file_index: int = 0

    def next(self, chunks_size: int = CHUNKS_SIZE) -> Shard:
        """The file after this one (a new chunk folder after ``chunks_size`` files)."""
        if self.file_index == chunks_size - 1:
            return Shard(self.chunk_index + 1, 0)
        return Shard(self.chunk_index, self.file_index + 1)

    def path(self, template: str, **keys: str) -> str:
        """``template`` (one of the *_PATH above) filled in for this file."""
        return template.format(chunk_index=self.chunk_index, file_index=self.file_index, **keys)
