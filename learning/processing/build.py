"""`armimic process`: choose episodes from the store, process them, write the dataset folder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from learning import features
from learning.dataset import DatasetError, Episode, write_dataset
from learning.processing.episode import process_episode
from learning.processing.masks import Segmenter
from sessions.align import read_aligned
from sessions.store import EpisodeRecord, EpisodeStore

#: Size the processed images are stored at (H, W) [px]; training resizes to its preset's size.
DEFAULT_HW = (120, 160)
QUERY_KEYS = ("task", "modality", "label")
COMPLETE = ("ok", "recovered")


def select_episodes(store: EpisodeStore, query: str | None) -> list[EpisodeRecord]:
    """Episodes matching ``query``: ``key=value`` filters joined by commas (task, modality,
    label), or comma-separated episode ids / unique prefixes. Default: every complete episode
    not labelled ``failed``."""
    if query and all("=" in part for part in query.split(",")):
        filters = dict(part.split("=", 1) for part in query.split(","))
        bad = sorted(set(filters) - set(QUERY_KEYS))
        if bad:
            raise ValueError(
                f"--episodes: unknown key(s) {bad}; valid keys: {', '.join(QUERY_KEYS)}"
            )
        records = store.episodes(task=filters.get("task"), modality=filters.get("modality"),
                             label=filters.get("label"))  # fmt: skip
    elif query:
        records = [store.get(part.strip()) for part in query.split(",") if part.strip()]
    else:
        records = [r for r in store.episodes() if r.label != "failed"]
    return [r for r in records if r.status in COMPLETE]


def build_dataset(
    store: EpisodeStore,
    records: list[EpisodeRecord],
    out: Path,
    out_hw: tuple[int, int] = DEFAULT_HW,
    preview: Path | None = None,
    segmenter: Segmenter | None = None,
    on_episode: Callable[[int, int, str], None] | None = None,
    pose_frame: str = "camera",
) -> dict[str, Any]:
    """Process ``records`` into the dataset folder ``out``; returns a summary. ``pose_frame``:
    the frame of the TCP poses in observations and actions (learning.features)."""
    features.check_pose_frame(pose_frame)
    if not records:
        raise DatasetError("no complete episodes match; record some first (`armimic record`)")
    episodes: list[Episode] = []
    rates = set()
    for k, rec in enumerate(records):
        ep = read_aligned(store.file_path(rec))
        rates.add(ep.meta.rate_hz)
        episodes += process_episode(ep, out_hw, segmenter, preview, pose_frame)
        if on_episode:
            on_episode(k + 1, len(records), rec.id)
    if len(rates) != 1:
        raise DatasetError(f"episodes were recorded at different rates {sorted(rates)} Hz")
    rate = rates.pop()
    source = [{"id": r.id, "task": r.task, "modality": r.modality, "file": r.file} for r in records]
    write_dataset(out, episodes, rate, {"source_episodes": source}, pose_frame=pose_frame)
    return {
        "dataset": str(out),
        "episodes": len(records),
        "segments": len(episodes),
        "steps": sum(len(e.steps) for e in episodes),
        "rate_hz": rate,
        "pose_frame": pose_frame,
    }
