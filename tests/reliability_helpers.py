"""Shared by the reliability tests: unfinished episodes as a crash leaves them, and the check that
a data folder is consistent (every row matches its file and sidecar, nothing half-done is left)."""

from __future__ import annotations

import json
from pathlib import Path

from sessions import schema
from sessions.episode import Calibration, EpisodeMeta, new_episode_id
from sessions.mcapfile import EpisodeWriter, has_footer, read_header
from sessions.store import EpisodeRecord, EpisodeStore

T0 = 1_000_000_000
PERIOD = 100_000_000


def unfinished_episode(store: EpisodeStore, n: int, task: str = "pickplace") -> Path:
    """An episode whose recorder died after ``n`` samples reached the disk: a ``recording`` row
    and a file without footer, its lock released (as a SIGKILL leaves it)."""
    meta = EpisodeMeta(id=new_episode_id(task), task=task, modality="robot", t0_ns=T0)
    calib = Calibration()
    path = store.begin(meta, calib)
    writer = EpisodeWriter(path, meta, calib, fsync=False)
    for i in range(n):
        t = T0 + i * PERIOD
        writer.write(schema.SAMPLE, t, t, {"t_ns": t, "step": i, "state": "tracking",
                                           "streams": {}})  # fmt: skip
    writer.flush()
    writer.abort()
    return path


def assert_consistent(root: Path) -> list[EpisodeRecord]:
    """Open the store once more and check it against the files; returns every row."""
    with EpisodeStore(root) as store:
        assert not store.problems, store.problems
        rows = store.episodes() + store.episodes(trashed=True)
        for r in rows:
            path = store.file_path(r)
            assert path.exists() and has_footer(path), f"{r.id}: {r.file} missing or unfinished"
            assert r.trashed == (path.parent == store.trash), r
            assert r.status in ("ok", "recovered", "error"), r
            header = read_header(path)
            assert header.summary is not None and header.summary.frames == r.frames, r
            side = path.with_suffix(".json")
            if side.exists():
                data = json.loads(side.read_text())
                assert (data["label"], data["notes"], data["tags"]) == (r.label, r.notes,
                                                                        r.tags), r  # fmt: skip
        files = {p for folder in (store.recordings, store.trash) for p in folder.glob("*.mcap")}
        assert files == {store.file_path(r) for r in rows}
        for folder in (store.recordings, store.trash):
            stems = {p.stem for p in folder.glob("*.mcap")}
            for p in folder.iterdir():
                assert not p.name.endswith((".recovering", ".new", ".tmp")), f"leftover {p}"
                if p.suffix == ".json":
                    assert p.stem in stems, f"sidecar without its episode: {p}"
    return rows
