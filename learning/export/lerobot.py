"""A processed dataset (learning.dataset) written as a LeRobotDataset v3.0 folder.

The layout and metadata follow LeRobot v0.4.4 (``lerobot.datasets``; docs/lerobot.md cites each
field)::

    data/chunk-000/file-000.parquet                  one row per frame, many episodes per file
    videos/observation.images.<view>/chunk-000/file-000.mp4
    meta/info.json  meta/stats.json  meta/tasks.parquet
    meta/episodes/chunk-000/file-000.parquet         one row per episode: its rows and video times

Frame t of an exported episode pairs ``observation.state`` = step t with ``action`` = step t+1
(the next step, as learning.dataset.chunk_at takes it), so an episode of T steps gives T-1 frames:
LeRobot's action chunk at t (``action`` at t .. t+h-1, padded past the episode's end) is then
exactly ARMimic's. ``step_valid`` (16 bools) says which entries were recorded: a hand-only
episode has no joint angles (they are 0). LeRobot's policies ignore that column (only
``observation.*`` and ``action`` are policy features).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from learning import features
from learning.dataset import (
    VIEWS,
    LoadedEpisode,
    alt_view,
    decode_jpeg,
    load_episode,
    read_manifest,
)
from learning.export import stats as fstats
from learning.export.shards import (
    CHUNKS_SIZE,
    DATA_FILE_MB,
    DATA_PATH,
    EPISODES_PATH,
    INFO_PATH,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_FILE_MB,
    VIDEO_PATH,
    Shard,
)
from learning.export.video import CODECS, VideoShardWriter, video_info

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "ur3e"
STATE = "observation.state"
ACTION = "action"
VALID = "step_valid"
#: Per-frame bookkeeping columns every LeRobot dataset has (``DEFAULT_FEATURES``).
INDEX_FEATURES: dict[str, str] = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}


class ExportError(ValueError):
    """The export cannot start or finish (the message says what was wrong and where)."""


def image_key(view: str) -> str:
    """LeRobot's feature name of a camera view (what its ACT reads as an image input)."""
    return f"observation.images.{view}"


@dataclass(frozen=True)
class ExportSummary:
    """What an export wrote. frames: rows over all episodes; fps [Hz]."""

    out: Path
    repo_id: str
    episodes: int
    frames: int
    tasks: tuple[str, ...]
    fps: int
    video_keys: tuple[str, ...]
    codec: str


def check_out(out: Path, force: bool) -> None:
    """Refuse an ``out`` that is a file or a non-empty folder; ``force`` replaces only a folder
    that holds a LeRobot dataset (meta/info.json), never some other non-empty folder."""
    if out.exists() and not out.is_dir():
        raise ExportError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise ExportError(f"--out {out}: folder is not empty; pass --force to replace it")
        if not (out / INFO_PATH).is_file():
            raise ExportError(
                f"--out {out}: not empty and not a LeRobot dataset (no {INFO_PATH}); "
                "not replaced even with --force"
            )


def _fps(rate_hz: float) -> int:
    fps = round(rate_hz)
    if abs(fps - rate_hz) > 1e-9 or fps <= 0:
        raise ExportError(f"LeRobot needs a whole frame rate; the dataset is at {rate_hz} Hz")
    return fps


def _feature_spec(views: tuple[str, ...], hw: tuple[int, int]) -> dict[str, dict[str, Any]]:
    """info.json ``features`` without the video ``info`` blocks (added once encoded)."""
    vec = {"dtype": "float32", "shape": [features.DIM], "names": list(features.NAMES)}
    spec: dict[str, dict[str, Any]] = {
        STATE: vec,
        ACTION: dict(vec),
        VALID: {"dtype": "bool", "shape": [features.DIM], "names": list(features.NAMES)},
    }
    for v in views:
        spec[image_key(v)] = {
            "dtype": "video",
            "shape": [hw[0], hw[1], 3],
            "names": ["height", "width", "channels"],
        }
    for name, dtype in INDEX_FEATURES.items():
        spec[name] = {"dtype": dtype, "shape": [1], "names": None}
    return spec


def _schema() -> pa.Schema:
    vec = pa.list_(pa.float32(), features.DIM)
    cols = [(STATE, vec), (ACTION, vec), (VALID, pa.list_(pa.bool_(), features.DIM))]
    cols += [(k, pa.float32() if t == "float32" else pa.int64()) for k, t in INDEX_FEATURES.items()]
    return pa.schema(cols)


def _rows(
    ep: LoadedEpisode, episode_index: int, first_index: int, task_index: int, fps: int
) -> dict[str, NDArray[Any]]:
    """The frame columns of one episode (T-1 frames, see the module docstring)."""
    n = len(ep.steps) - 1
    frame = np.arange(n, dtype=np.int64)
    return {
        STATE: ep.steps[:-1].astype(np.float32),
        ACTION: ep.steps[1:].astype(np.float32),
        VALID: np.repeat(ep.step_valid[None], n, 0),
        "timestamp": (frame / fps).astype(np.float32),
        "frame_index": frame,
        "episode_index": np.full(n, episode_index, np.int64),
        "index": first_index + frame,
        "task_index": np.full(n, task_index, np.int64),
    }


def _table(cols: dict[str, NDArray[Any]], schema: pa.Schema) -> pa.Table:
    arrays = []
    for field in schema:
        x = cols[field.name]
        if x.ndim == 2:
            flat = pa.array(x.reshape(-1), type=field.type.value_type)
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, x.shape[1]))
        else:
            arrays.append(pa.array(x, type=field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


class _DataWriter:
    """Frame rows into data/chunk-*/file-*.parquet, the next file once one holds max_mb MB."""

    def __init__(self, root: Path, schema: pa.Schema, max_mb: float = DATA_FILE_MB) -> None:
        self.root, self.schema, self.max_mb = root, schema, max_mb
        self.shard = Shard()
        self._writer: pq.ParquetWriter | None = None

    def write(self, table: pa.Table) -> Shard:
        path = self.root / self.shard.path(DATA_PATH)
        if self._writer is not None and path.stat().st_size >= self.max_mb * 2**20:
            self.close()
            self.shard = self.shard.next(CHUNKS_SIZE)
            path = self.root / self.shard.path(DATA_PATH)
        if self._writer is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(path, self.schema, compression="snappy")
        self._writer.write_table(table)
        return self.shard

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _images(ep: LoadedEpisode, view: str, n: int) -> NDArray[np.uint8]:
    """The first ``n`` frames of one stored image stream, (n, H, W, 3) uint8 RGB."""
    return np.stack([decode_jpeg(*ep.jpeg[view], t) for t in range(n)])


def _list_stats(s: fstats.Stats) -> dict[str, Any]:
    return {k: v.tolist() for k, v in s.items()}


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """meta/tasks.parquet: LeRobot reads it with pandas as a frame indexed by the task string
    (index name ``task``) with one column ``task_index``; the pandas metadata makes the index."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }  # fmt: skip
    table = pa.table(
        {"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks)}
    ).replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
    pq.write_table(table, path)


def _card(repo_id: str, info: dict[str, Any]) -> str:
    """README.md with the Hub dataset-card front matter LeRobot writes (card_template.md)."""
    return (
        "---\ntask_categories:\n- robotics\ntags:\n- LeRobot\n- ARMimic\n"
        "configs:\n- config_name: default\n  data_files: data/*/*.parquet\n---\n\n"
        f"# {repo_id}\n\nARMimic demonstrations exported as a LeRobotDataset {CODEBASE_VERSION} "
        "(see the ARMimic console's docs/lerobot.md).\n\n"
        f"[meta/info.json](meta/info.json):\n```json\n{json.dumps(info, indent=4)}\n```\n"
    )


def export_lerobot(
    dataset: Path,
    out: Path,
    repo_id: str,
    codec: str = "libx264",
    robot_line: bool = False,
    force: bool = False,
    on_episode: Callable[[int, int, str], None] | None = None,
    data_file_mb: int = DATA_FILE_MB,
    video_file_mb: int = VIDEO_FILE_MB,
) -> ExportSummary:
    """Write the processed dataset folder ``dataset`` as a LeRobotDataset v3.0 folder ``out``.
    ``robot_line``: use the robot-line image variant (learning.dataset) where an episode has it.
    ``data_file_mb`` / ``video_file_mb``: size [MB] at which the next data / video file starts.
    The folder is written beside ``out`` and moved into place at the end, so a failed export
    leaves no half dataset; ``force`` replaces an earlier export (see ``check_out``)."""
    if codec not in CODECS:
        raise ExportError(f"unknown video codec {codec!r}; valid: {', '.join(CODECS)}")
    manifest = read_manifest(dataset)
    out = Path(out)
    check_out(out, force)
    fps = _fps(float(manifest["rate_hz"]))
    hw = (int(manifest["image_hw"][0]), int(manifest["image_hw"][1]))
    entries = manifest["episodes"]
    tasks = list(dict.fromkeys(str(e["task"]) for e in entries))
    spec = _feature_spec(VIEWS, hw)
    work = out.parent / f".{out.name}.partial"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    try:
        data = _DataWriter(work, _schema(), data_file_mb)
        videos = {v: VideoShardWriter(work, image_key(v), fps, codec, video_file_mb) for v in VIEWS}
        total = _write_episodes(Path(dataset), work, entries, tasks, spec, data, videos,
                                fps, robot_line, on_episode)  # fmt: skip
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": ROBOT_TYPE,
            "total_episodes": len(entries),
            "total_frames": total,
            "total_tasks": len(tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": data_file_mb,
            "video_files_size_in_mb": video_file_mb,
            "fps": fps,
            "splits": {"train": f"0:{len(entries)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": spec,
        }
        for v in VIEWS:
            first = work / Shard().path(VIDEO_PATH, video_key=image_key(v))
            spec[image_key(v)]["info"] = video_info(first)
        (work / INFO_PATH).write_text(json.dumps(info, indent=4))
        _write_tasks(work / TASKS_PATH, tasks)
        (work / "README.md").write_text(_card(repo_id, info))
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    work.rename(out)
    return ExportSummary(out, repo_id, len(entries), total, tuple(tasks), fps,
                         tuple(image_key(v) for v in VIEWS), codec)  # fmt: skip


def _write_episodes(
    dataset: Path,
    work: Path,
    entries: list[dict[str, Any]],
    tasks: list[str],
    spec: dict[str, dict[str, Any]],
    data: _DataWriter,
    videos: dict[str, VideoShardWriter],
    fps: int,
    robot_line: bool,
    on_episode: Callable[[int, int, str], None] | None,
) -> int:
    """Data files, videos, the episodes table and stats.json into ``work``; returns the frame
    count."""
    rows: list[dict[str, Any]] = []
    per_feature: dict[str, list[fstats.Stats]] = {}
    index = 0
    try:
        for k, entry in enumerate(entries):
            ep = load_episode(dataset, entry["id"])
            n = len(ep.steps) - 1
            cols = _rows(ep, k, index, tasks.index(str(entry["task"])), fps)
            shard = data.write(_table(cols, data.schema))
            row: dict[str, Any] = {
                "episode_index": k,
                "tasks": [str(entry["task"])],
                "length": n,
                "data/chunk_index": shard.chunk_index,
                "data/file_index": shard.file_index,
                "dataset_from_index": index,
                "dataset_to_index": index + n,
            }
            ep_stats = {name: fstats.vector_stats(cols[name]) for name in cols if name != VALID}
            for v in VIEWS:
                source = alt_view(v) if robot_line and ep.has_alt else v
                frames = _images(ep, source, n)
                span = videos[v].add_episode(frames)
                key = image_key(v)
                row[f"videos/{key}/chunk_index"] = span.shard.chunk_index
                row[f"videos/{key}/file_index"] = span.shard.file_index
                row[f"videos/{key}/from_timestamp"] = span.from_timestamp
                row[f"videos/{key}/to_timestamp"] = span.to_timestamp
                ep_stats[key] = fstats.image_stats(frames)
            for name in spec:
                if name in ep_stats:
                    per_feature.setdefault(name, []).append(ep_stats[name])
                    for stat, value in ep_stats[name].items():
                        row[f"stats/{name}/{stat}"] = value.tolist()
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            row["armimic/episode_id"] = str(entry["id"])
            row["armimic/modality"] = str(entry["modality"])
            rows.append(row)
            index += n
            if on_episode:
                on_episode(k + 1, len(entries), str(entry["id"]))
    finally:
        data.close()
        for w in videos.values():
            w.close()
    path = work / Shard().path(EPISODES_PATH)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), path)
    stats = {name: _list_stats(fstats.aggregate(s)) for name, s in per_feature.items()}
    (work / STATS_PATH).write_text(json.dumps(stats, indent=4))
    return index
