"""`armimic process` in parallel worker processes: the same dataset as one process, progress in
episode order, errors that name the episode."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_sessions_helpers import record_episode

from console.cli import main
from learning.dataset import DatasetError
from learning.processing.build import build_dataset, select_episodes
from sessions.store import EpisodeStore


def _arrays(root: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for f in sorted((root / "episodes").glob("*.npz")):
        with np.load(f) as z:
            out[f.name] = {k: z[k] for k in z}
    return out


def test_two_workers_build_the_same_dataset_in_the_same_order(data_dir: Path, tmp_path: Path):
    with EpisodeStore(data_dir) as store:
        for seed in range(4):
            record_episode(store, n=8 + seed, seed=seed)
        records = select_episodes(store, None)
        seen: dict[int, list[str]] = {1: [], 2: []}
        summaries = {}
        for w in (1, 2):

            def tick(k: int, n: int, eid: str, w: int = w) -> None:
                seen[w].append(eid)

            summaries[w] = build_dataset(
                store, records, tmp_path / f"w{w}", (24, 32), workers=w, on_episode=tick
            )
    assert seen[1] == seen[2] == [r.id for r in records]
    assert summaries[2]["workers"] == 2 and summaries[2]["episodes_per_s"] > 0
    one, two = _arrays(tmp_path / "w1"), _arrays(tmp_path / "w2")
    assert one.keys() == two.keys() and len(one) == 4
    for name in one:
        assert all(np.array_equal(one[name][k], two[name][k]) for k in one[name])
    m1, m2 = (json.loads((tmp_path / f"w{w}" / "manifest.json").read_text()) for w in (1, 2))
    assert m1 == m2


@pytest.mark.parametrize("workers", [1, 2])
def test_a_bad_episode_file_is_named_in_the_error(data_dir: Path, tmp_path: Path, workers: int):
    with EpisodeStore(data_dir) as store:
        record_episode(store, n=8)
        bad = record_episode(store, n=8, seed=1)
        store.file_path(bad).write_bytes(b"not an episode")
        records = select_episodes(store, None)
        with pytest.raises(DatasetError, match=f"episode {bad.id}"):
            build_dataset(store, records, tmp_path / "out", (24, 32), workers=workers)


def test_cli_reports_episodes_per_second(data_dir: Path, tmp_path: Path, capsys) -> None:
    with EpisodeStore(data_dir) as store:
        record_episode(store, n=8)
    assert main(["process", "--out", str(tmp_path / "ds"), "--size", "24x32", "--workers", "2",
                 "--json"]) == 0  # fmt: skip
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["workers"] == 1  # never more processes than episodes
    assert summary["episodes_per_s"] > 0
