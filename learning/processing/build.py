"""`armimic process`: choose episodes from the store, process them, write the dataset folder."""

from __future__ import annotations

import multiprocessing
import os
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from learning import features
from learning.dataset import VIEWS, DatasetError, Episode, write_dataset
from learning.processing.episode import process_episode
from learning.processing.masks import Segmenter
from sessions.align import episode_views, read_aligned
from sessions.errors import AlignmentError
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


def _process_file(
    path: Path,
    out_hw: tuple[int, int],
    segmenter: Segmenter | None,
    preview: Path | None,
    pose_frame: str,
    views: tuple[str, ...],
) -> tuple[float, list[Episode]]:
    """One recorded episode file -> (its rate [Hz], its processed segments). Any error comes
    back as a DatasetError with its message (other errors may not survive pickling back from a
    worker process)."""
    try:
        ep = read_aligned(path)
        return ep.meta.rate_hz, process_episode(ep, out_hw, segmenter, preview, pose_frame,
                                                views)  # fmt: skip
    except Exception as exc:
        raise DatasetError(str(exc)) from exc


def _processed(
    jobs: list[tuple[str, Path]],
    workers: int,
    *args: Any,
) -> Iterator[tuple[str, tuple[float, list[Episode]]]]:
    """(episode id, result of ``_process_file``) in the order of ``jobs``: in this process for
    one worker, else in ``workers`` processes started by forkserver (no torch or OpenCV thread
    state inherited from this one); an error names the episode it came from."""
    if workers <= 1:
        for eid, path in jobs:
            try:
                yield eid, _process_file(path, *args)
            except Exception as exc:
                raise DatasetError(f"episode {eid}: {exc}") from exc
        return
    ctx = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [(eid, pool.submit(_process_file, path, *args)) for eid, path in jobs]
        for eid, future in futures:
            try:
                yield eid, future.result()
            except Exception as exc:
                for _, f in futures:
                    f.cancel()
                raise DatasetError(f"episode {eid}: {exc}") from exc


def _views_of(eid: str, path: Path) -> list[str]:
    try:
        return episode_views(path)
    except AlignmentError as exc:
        raise DatasetError(f"episode {eid}: {exc}") from exc


def shared_views(jobs: list[tuple[str, Path]]) -> tuple[str, ...]:
    """The image streams every episode file holds: ``ego`` and ``ext`` first (the order of
    datasets made before views were data), then further cameras by name."""
    held = [set(_views_of(eid, path)) for eid, path in jobs]
    common = set.intersection(*held) if held else set()
    return (*[v for v in VIEWS if v in common], *sorted(common - set(VIEWS)))


def check_views(jobs: list[tuple[str, Path]], views: Sequence[str] | None) -> tuple[str, ...]:
    """``views`` (None: ``shared_views``) once every episode is known to hold them; a
    DatasetError names the episode and the view it lacks, or says that they share none."""
    if views is None:
        chosen = shared_views(jobs)
        if not chosen:
            raise DatasetError("the episodes share no image stream; pick views with --views")
        return chosen
    if not views or len(set(views)) != len(views):
        raise DatasetError(f"--views: give each view once, got {list(views)}")
    for eid, path in jobs:
        held = _views_of(eid, path)
        missing = [v for v in views if v not in held]
        if missing:
            raise DatasetError(f"episode {eid}: missing image stream(s) {missing}; it has "
                               f"{held}")  # fmt: skip
    return tuple(views)


def build_dataset(
    store: EpisodeStore,
    records: list[EpisodeRecord],
    out: Path,
    out_hw: tuple[int, int] = DEFAULT_HW,
    preview: Path | None = None,
    segmenter: Segmenter | None = None,
    on_episode: Callable[[int, int, str], None] | None = None,
    pose_frame: str = "camera",
    workers: int | None = None,
    views: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Process ``records`` into the dataset folder ``out``; returns a summary. ``pose_frame``:
    the frame of the TCP poses in observations and actions (learning.features). ``workers``:
    processes that process episodes in parallel (None: one per CPU core; never more than
    episodes; 1: this process only); the dataset is the same whatever the count (episodes in
    the order of ``records``), and ``on_episode(k, n, id)`` follows that order. The summary's
    ``episodes_per_s`` covers reading and processing, not writing the dataset. ``views``: the
    image streams to process, in the policy's order (None: every one the episodes share,
    ``shared_views``)."""
    features.check_pose_frame(pose_frame)
    if not records:
        raise DatasetError("no complete episodes match; record some first (`armimic record`)")
    n = len(records)
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    workers = min(n, os.cpu_count() or 1 if workers is None else workers)
    episodes: list[Episode] = []
    rates = set()
    t0 = time.monotonic()
    jobs = [(r.id, store.file_path(r)) for r in records]
    chosen = check_views(jobs, views)
    results = _processed(jobs, workers, out_hw, segmenter, preview, pose_frame, chosen)
    for k, (eid, (rate, segments)) in enumerate(results):
        rates.add(rate)
        episodes += segments
        if on_episode:
            on_episode(k + 1, n, eid)
    seconds = time.monotonic() - t0
    if len(rates) != 1:
        raise DatasetError(f"episodes were recorded at different rates {sorted(rates)} Hz")
    rate = rates.pop()
    source = [{"id": r.id, "task": r.task, "modality": r.modality, "file": r.file} for r in records]
    write_dataset(out, episodes, rate, {"source_episodes": source}, pose_frame=pose_frame)
    return {
        "dataset": str(out),
        "episodes": len(records),
        "modalities": dict(sorted(Counter(r.modality for r in records).items())),
        "segments": len(episodes),
        "steps": sum(len(e.steps) for e in episodes),
        "rate_hz": rate,
        "pose_frame": pose_frame,
        "views": list(chosen),
        "workers": workers,
        "episodes_per_s": n / max(seconds, 1e-9),
    }
