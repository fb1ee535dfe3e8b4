"""`armimic export lerobot`: the LeRobotDataset v3.0 folder read back with pyarrow and PyAV.

Every frame's state, action and image is checked against the processed dataset it came from,
and the folder layout and meta/info.json against LeRobot's v3.0 format (v0.4.4, docs/lerobot.md).
The reader below resolves files the way LeRobot does: from info.json's path templates and the
chunk/file indices in the episodes table, video frames at ``from_timestamp + timestamp``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import av
import numpy as np
import pyarrow.parquet as pq
import pytest

from console.cli import main
from learning import features
from learning.dataset import VIEWS, alt_view, chunk_at, decode_jpeg, load_episode, write_dataset
from learning.export.lerobot import export_lerobot
from learning.export.shards import Shard
from learning.export.stats import QUANTILE_KEYS
from learning.synthetic import synthetic_episode

HW = (120, 160)  # the size `armimic process` stores images at
#: Lowest PSNR [dB] a decoded video frame may have against its source image. The codecs are
#: lossy and yuv420p halves the chroma resolution. On these images (saturated 8 px squares on
#: black, a worst case for chroma subsampling) at 120x160, 87 frames gave at the least 44.1 dB
#: (mean 46.1) with libx264 crf 18 and 38.1 dB (mean 44.9) with libsvtav1 at LeRobot's crf 30.
MIN_PSNR_DB = {"libx264": 40.0, "libsvtav1": 35.0}


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    """Three processed episodes of two tasks, one hand-only, one with robot-line variants."""
    eps = [synthetic_episode(f"e{i}_s0", steps=9 + 3 * i, hw=HW, seed=i, hand_only=i == 2)
           for i in range(3)]  # fmt: skip
    eps[1] = dataclasses.replace(
        eps[1],
        task="stack",
        images={**eps[1].images, **{alt_view(v): 255 - eps[1].images[v] for v in VIEWS}},
    )
    write_dataset(tmp_path / "ds", eps, 10.0)
    return tmp_path / "ds"


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict[str, Any], str]:
    """Run ``armimic ... --json``; returns the exit code, the one JSON object and stderr."""
    rc = main([*argv, "--json"])
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    assert len(lines) == 1, captured.out
    return rc, json.loads(lines[0]), captured.err


def read_export(out: Path) -> tuple[dict[str, Any], list[dict[str, Any]], dict[int, Any]]:
    """info.json, the episodes table's rows, and every data row (keyed by ``index``)."""
    info = json.loads((out / "meta/info.json").read_text())
    episodes = [r for p in sorted(out.glob("meta/episodes/*/*.parquet"))
                for r in pq.read_table(p).to_pylist()]  # fmt: skip
    files = {(e["data/chunk_index"], e["data/file_index"]) for e in episodes}
    rows: dict[int, dict[str, Any]] = {}
    for c, f in sorted(files):
        table = pq.read_table(out / info["data_path"].format(chunk_index=c, file_index=f))
        rows.update({r["index"]: r for r in table.to_pylist()})
    return info, episodes, rows


def decode(path: Path) -> list[tuple[float, np.ndarray]]:
    """Every frame of an mp4 with its presentation time [s]."""
    with av.open(str(path)) as c:
        return [(float(fr.time), fr.to_ndarray(format="rgb24")) for fr in c.decode(video=0)]


def check_round_trip(ds: Path, out: Path, codec: str, robot_line: bool = False) -> None:
    info, episodes, rows = read_export(out)
    manifest = json.loads((ds / "manifest.json").read_text())
    tasks = pq.read_table(out / "meta/tasks.parquet").to_pylist()
    task_of = {t["task_index"]: t["task"] for t in tasks}
    assert len(episodes) == len(manifest["episodes"])
    for ep_row, entry in zip(episodes, manifest["episodes"], strict=True):
        src = load_episode(ds, entry["id"])
        n = len(src.steps) - 1
        assert ep_row["length"] == n and ep_row["tasks"] == [entry["task"]]
        lo, hi = ep_row["dataset_from_index"], ep_row["dataset_to_index"]
        assert hi - lo == n
        for t in range(n):
            r = rows[lo + t]
            assert r["episode_index"] == ep_row["episode_index"] and r["frame_index"] == t
            np.testing.assert_array_equal(r["observation.state"], src.steps[t])
            np.testing.assert_array_equal(r["action"], chunk_at(src.steps, t, 1)[0][0])
            np.testing.assert_array_equal(r["step_valid"], src.step_valid)
            assert r["timestamp"] == pytest.approx(t / info["fps"], abs=1e-6)
            assert task_of[r["task_index"]] == entry["task"]
        for v in VIEWS:
            key = f"observation.images.{v}"
            path = out / info["video_path"].format(
                video_key=key,
                chunk_index=ep_row[f"videos/{key}/chunk_index"],
                file_index=ep_row[f"videos/{key}/file_index"],
            )
            t0, t1 = ep_row[f"videos/{key}/from_timestamp"], ep_row[f"videos/{key}/to_timestamp"]
            assert t1 - t0 == pytest.approx(n / info["fps"])
            frames = dict(decode(path))
            variant = alt_view(v) if robot_line and src.has_alt else v
            for t in range(n):
                ts = t0 + rows[lo + t]["timestamp"]  # what LeRobot's reader asks for
                match = [f for time, f in frames.items() if abs(time - ts) < 1e-4]
                assert len(match) == 1, (key, t, ts)
                source = decode_jpeg(*src.jpeg[variant], t)
                assert psnr(match[0], source) > MIN_PSNR_DB[codec], (key, t)


def test_export_round_trips_every_frame(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "lerobot"
    rc, summary, err = cli(capsys, "export", "lerobot", "--dataset", str(dataset),
                           "--out", str(out), "--repo-id", "lab/armimic_demo")  # fmt: skip
    assert rc == 0, summary
    assert summary["episodes"] == 3 and summary["frames"] == 8 + 11 + 14
    assert summary["repo_id"] == "lab/armimic_demo"
    assert "--dataset.repo_id=lab/armimic_demo" in summary["train_command"]
    assert [json.loads(line)["exported"] for line in err.splitlines()] == [1, 2, 3]
    check_round_trip(dataset, out, "libx264")
    assert not list(tmp_path.glob(".*partial*"))


@pytest.mark.parametrize("codec", ["libx264", "libsvtav1"])
def test_small_file_limits_shard_data_and_videos(dataset: Path, tmp_path: Path,
                                                 codec: str) -> None:  # fmt: skip
    """With 0 MB limits every episode starts new data and video files; the reader finds each
    through the episodes table and the path templates, and times restart at 0 in each file."""
    out = tmp_path / "sharded"
    export_lerobot(dataset, out, "lab/x", codec, robot_line=True, data_file_mb=0,
                   video_file_mb=0)  # fmt: skip
    _, episodes, _ = read_export(out)
    assert [e["data/file_index"] for e in episodes] == [0, 1, 2]
    assert [e["videos/observation.images.ego/file_index"] for e in episodes] == [0, 1, 2]
    assert all(e["videos/observation.images.ext/from_timestamp"] == 0.0 for e in episodes)
    check_round_trip(dataset, out, codec, robot_line=True)


def test_shards_roll_over_to_the_next_chunk_folder() -> None:
    assert Shard(0, 998).next(1000) == Shard(0, 999)
    assert Shard(0, 999).next(1000) == Shard(1, 0)
    assert Shard(2, 5).path("data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet") == (
        "data/chunk-002/file-005.parquet"
    )


def test_info_json_and_layout_follow_lerobot_v3(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "lerobot"
    export_lerobot(dataset, out, "lab/armimic_demo")
    info, episodes, rows = read_export(out)
    # LeRobot v0.4.4 create_empty_dataset_info + save_episode: the keys and their values
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == len(episodes) == 3
    assert info["total_frames"] == len(rows) == sum(e["length"] for e in episodes)
    assert info["total_tasks"] == 2 and info["splits"] == {"train": "0:3"}
    assert info["chunks_size"] == 1000
    assert (info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (100, 200)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == (
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    feats = info["features"]
    for key in ("observation.state", "action"):
        assert feats[key] == {"dtype": "float32", "shape": [16], "names": list(features.NAMES)}
    for name, dtype in (("timestamp", "float32"), ("frame_index", "int64"),
                        ("episode_index", "int64"), ("index", "int64"),
                        ("task_index", "int64")):  # fmt: skip
        assert feats[name] == {"dtype": dtype, "shape": [1], "names": None}
    for v in VIEWS:
        ft = feats[f"observation.images.{v}"]
        assert ft["dtype"] == "video" and ft["shape"] == [*HW, 3]
        assert ft["names"] == ["height", "width", "channels"]
        assert ft["info"]["video.codec"] == "h264" and ft["info"]["video.pix_fmt"] == "yuv420p"
        assert (ft["info"]["video.height"], ft["info"]["video.width"]) == HW
        assert ft["info"]["video.fps"] == 10 and ft["info"]["has_audio"] is False
    tasks = pq.read_table(out / "meta/tasks.parquet")
    assert tasks.to_pylist() == [{"task_index": 0, "task": "synthetic"},
                                 {"task_index": 1, "task": "stack"}]  # fmt: skip
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]
    assert [e["episode_index"] for e in episodes] == [0, 1, 2]
    assert [e["armimic/episode_id"] for e in episodes] == ["e0_s0", "e1_s0", "e2_s0"]
    names = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert names == {
        "README.md", "meta/info.json", "meta/stats.json", "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet", "data/chunk-000/file-000.parquet",
        "videos/observation.images.ego/chunk-000/file-000.mp4",
        "videos/observation.images.ext/chunk-000/file-000.mp4",
    }  # fmt: skip


def test_stats_match_an_independent_computation(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "lerobot"
    export_lerobot(dataset, out, "lab/x")
    stats = json.loads((out / "meta/stats.json").read_text())
    _, episodes, rows = read_export(out)
    state = np.array([r["observation.state"] for r in rows.values()], np.float64)
    s = stats["observation.state"]
    np.testing.assert_allclose(s["mean"], state.mean(0), atol=1e-6)
    np.testing.assert_allclose(s["std"], state.std(0), atol=1e-6)
    np.testing.assert_allclose(s["min"], state.min(0))
    np.testing.assert_allclose(s["max"], state.max(0))
    assert s["count"] == [len(state)] and set(s) == {"min", "max", "mean", "std", "count",
                                                     *QUANTILE_KEYS}  # fmt: skip
    lo, hi = episodes[1]["dataset_from_index"], episodes[1]["dataset_to_index"]
    np.testing.assert_allclose(episodes[1]["stats/observation.state/q50"],
                               np.median(state[lo:hi], 0), atol=1e-6)  # fmt: skip
    pixels = np.concatenate([
        np.stack([decode_jpeg(*load_episode(dataset, e["armimic/episode_id"]).jpeg["ego"], t)
                  for t in range(e["length"])]).reshape(-1, 3)
        for e in episodes
    ]) / 255.0  # fmt: skip
    img = stats["observation.images.ego"]
    assert np.array(img["mean"]).shape == (3, 1, 1)
    np.testing.assert_allclose(np.array(img["mean"]).ravel(), pixels.mean(0), atol=1e-9)
    np.testing.assert_allclose(np.array(img["std"]).ravel(), pixels.std(0), atol=1e-9)
    assert stats["timestamp"]["max"] == [pytest.approx(1.3)]


def test_export_from_episodes_processes_them_as_process_does(
    data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from test_sessions_helpers import record_episode

    from sessions.store import EpisodeStore

    with EpisodeStore(data_dir) as store:
        record_episode(store, n=8, task="pickplace")
        record_episode(store, n=6, task="stack")
        record_episode(store, n=7, task="pickplace", seed=1)
    rc, _, _ = cli(capsys, "process", "--episodes", "task=pickplace", "--out",
                   str(tmp_path / "ref"), "--size", "48x64")  # fmt: skip
    assert rc == 0
    out = tmp_path / "lerobot"
    rc, summary, err = cli(capsys, "export", "lerobot", "--episodes", "task=pickplace",
                           "--out", str(out), "--size", "48x64")  # fmt: skip
    assert rc == 0, summary
    assert summary["repo_id"] == "armimic/lerobot" and summary["tasks"] == ["pickplace"]
    ticks = [json.loads(line) for line in err.splitlines()]
    assert [(t.get("processed"), t.get("exported")) for t in ticks][:2] == [(1, None), (2, None)]
    assert [t["exported"] for t in ticks if "exported" in t] == list(range(1, len(ticks) - 1))
    check_round_trip(tmp_path / "ref", out, "libx264")
    assert not list(out.parent.glob(".lerobot.processed-*"))


def test_bad_input_gives_one_clear_error(
    dataset: Path, data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "lerobot"
    rc, err, _ = cli(capsys, "export", "lerobot", "--dataset", "nosuch", "--out", str(out))
    assert rc == 2 and "nosuch" in err["error"] and "no dataset" in err["error"]
    assert not out.exists()
    rc, err, _ = cli(capsys, "export", "lerobot", "--episodes", "task=nothing", "--out",
                     str(out))  # fmt: skip
    assert rc == 2 and "no complete episode" in err["error"]
    rc, err, _ = cli(capsys, "export", "lerobot", "--dataset", str(dataset), "--out", str(out),
                     "--repo-id", "no slash")  # fmt: skip
    assert rc == 2 and "--repo-id" in err["error"]

    export_lerobot(dataset, out, "lab/x")
    rc, err, _ = cli(capsys, "export", "lerobot", "--dataset", "nosuch", "--out", str(out))
    assert rc == 2 and "no dataset" in err["error"]  # the source is checked first
    rc, err, _ = cli(capsys, "export", "lerobot", "--dataset", str(dataset), "--out", str(out))
    assert rc == 2 and "not empty" in err["error"] and "--force" in err["error"]
    rc, summary, _ = cli(capsys, "export", "lerobot", "--dataset", str(dataset), "--out",
                         str(out), "--force")  # fmt: skip
    assert rc == 0 and summary["episodes"] == 3

    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    rc, err, _ = cli(capsys, "export", "lerobot", "--dataset", str(dataset), "--out",
                     str(other), "--force")  # fmt: skip
    assert rc == 2 and "not a LeRobot dataset" in err["error"]
    assert (other / "keep.txt").read_text() == "mine"
