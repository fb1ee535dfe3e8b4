"""`armimic record` / `episodes` / `replay` on the mock world (small images to stay quick)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
from mcap.reader import make_reader

from console.cli import main
from sessions.align import read_aligned
from sessions.replay import replay_mock
from sessions.store import EpisodeStore

HAL = """
[hal.headset]
type = "mock"
image_period_s = 0.1
[hal.world]
width = 160
height = 120
"""


def test_record_list_replay(tmp_path, capsys):
    hal = tmp_path / "hal.toml"
    hal.write_text(HAL)
    data = tmp_path / "data"
    common = ["--data-dir", str(data), "--json"]
    assert main(["record", "--task", "pickplace", "--episodes", "1", "--seed", "2",
                 "--hal", str(hal), *common]) == 0  # fmt: skip
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines[0]["episode"] == 1 and lines[1]["recorded"] == 1
    files = sorted((data / "recordings").glob("*.mcap"))
    assert len(files) == 1
    with EpisodeStore(data) as store:
        rows = store.episodes()
        ep = read_aligned(store.file_path(rows[0]))
    assert len(rows) == 1 and rows[0].seed == 2
    assert rows[0].status == "ok" and rows[0].frames > 20 and lines[0]["human_success"]
    assert rows[0].label == "success"  # the mock labels its demos by the task predicate
    assert ep.ext_color.shape == (ep.n_steps, 120, 160, 3) and ep.ego_color is not None
    assert ep.depth.shape == (ep.n_steps, 120, 160) and ep.intrinsics.width == 160
    assert np.isfinite(ep.q).all() and ep.gripper_closed.any() and ep.T_world_cam is not None
    assert not [g for g in ep.gaps if g.stream in ("joints", "tcp", "ext_color")]
    assert ep.meta.world["seed"] == 2 and ep.calibration.T_track_world is not None
    for f in files:
        with open(f, "rb") as fh:
            summary = make_reader(fh).get_summary()
        names = {s.name for s in summary.schemas.values()}
        assert {"foxglove.CompressedImage", "foxglove.FrameTransform", "foxglove.SceneUpdate",
                "foxglove.JointStates", "foxglove.PointCloud"} <= names
        topics = {c.topic for c in summary.channels.values()}
        assert {"/ext/color", "/ext/depth", "/ego/color", "/tf/tcp", "/robot/joint_state"} <= topics
    assert main(["replay", "--all", "--task", "pickplace", *common]) == 0
    out = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    final = out[-1]
    assert final["replayed"] == 1 and final["results"][0]["success"] is True
    assert main(["replay", rows[0].id[:22], *common]) == 0
    assert json.loads(capsys.readouterr().out)["id"] == rows[0].id
    assert main(["replay", "--all", "--task", "UNKNOWN", *common]) == 2
    assert "recorded tasks: pickplace" in json.loads(capsys.readouterr().out)["error"]
    assert main(["replay", "nope", *common]) == 2  # under --json the error is JSON on stdout
    assert "no episode with id 'nope'" in json.loads(capsys.readouterr().out)["error"]
    # a failed replay says why: here the gripper is closed from the start and never opens
    shut = dataclasses.replace(ep, gripper_closed=np.ones_like(ep.gripper_closed))
    r = replay_mock(shut)
    assert r.success is False and not r.protective_stop
    assert r.error.startswith("task not solved") and "the gripper closed at t=0.00 s" in r.error
    assert "block at (" in r.error


def test_replay_refuses_hand_episodes_and_bad_arguments(tmp_path, capsys):
    from test_sessions_helpers import record_episode

    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=3, modality="hand")
    d = ["--data-dir", str(tmp_path)]
    assert main(["replay", rec.id, *d]) == 2
    assert "no joint trajectory" in capsys.readouterr().err
    assert main(["replay", *d]) == 2
    assert "give one EPISODE id, or --all" in capsys.readouterr().err
    assert main(["record", "--episodes", "0", *d]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
