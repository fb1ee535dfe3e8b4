"""Views end to end on the mock world (issue 16): an external-only dataset and policy go
through process, train and eval; deployment refuses a view mapped to nothing before the arm
moves; eval reads the egocentric view from a camera fixed near the operator's head."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from deploy_fixtures import tiny_checkpoint

from console.cli import main
from hal.types import EgocentricImage, RgbdFrame
from learning.checkpoint import load_policy
from learning.eval import HEAD_CAMERA, evaluate

SMALL = "[hal.world]\nwidth = 160\nheight = 120\n"


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_external_only_dataset_trains_and_evaluates(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    torch.set_num_threads(1)
    hal = tmp_path / "hal.toml"
    hal.write_text(SMALL)
    data = str(tmp_path / "data")
    rc, _, err = _cli(capsys, "record", "--hal", str(hal), "--no-ego", "--data-dir", data)
    assert rc == 0, err
    # no egocentric stream recorded: by default the dataset takes what the episodes share
    rc, out, err = _cli(capsys, "process", "--data-dir", data, "--out", "ext", "--workers", "1",
                        "--size", "48x64", "--json")  # fmt: skip
    assert rc == 0, err
    assert json.loads(out)["views"] == ["ext"]
    rc, _, err = _cli(capsys, "process", "--data-dir", data, "--out", "two", "--views", "ext,ego",
                      "--workers", "1")  # fmt: skip
    assert rc != 0 and "missing image stream(s) ['ego']" in err
    manifest = json.loads((Path(data) / "datasets" / "ext" / "manifest.json").read_text())
    assert manifest["views"] == ["ext"]
    rc, _, err = _cli(capsys, "train", "--data-dir", data, "--dataset", "ext", "--out", "r",
                      "--steps", "2", "--batch", "2", "--save-every", "2", "--json")  # fmt: skip
    assert rc == 0, err
    run = Path(data) / "runs" / "r"
    bundle = load_policy(run)
    assert bundle.data.views == ("ext",) and bundle.config.n_views == 1
    assert set(bundle.data.view_poses) == {"ext"}
    # a single-view run resumes (was refused: the preset's two views against the run's one)
    rc, _, err = _cli(capsys, "train", "--data-dir", data, "--dataset", "ext", "--out", "r",
                      "--steps", "4", "--batch", "2", "--save-every", "2", "--resume",
                      "--json")  # fmt: skip
    assert rc == 0, err
    assert json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])["step"] == 4
    result = evaluate(run, rollouts=1, seed=5, max_time_s=1.0)
    assert result.rollouts == 1 and len(result.results) == 1
    assert [v for v, *_ in result.results[0].view_offsets] == ["ext"]
    # deployment: a view the policy does not take, a camera that is not there
    rc, _, err = _cli(capsys, "deploy", "--data-dir", data, "--checkpoint", "r",
                      "--view", "ego=head_cam", "--duration", "0.2")  # fmt: skip
    assert rc != 0 and "the policy has no view 'ego'; its views: ext" in err
    rc, _, err = _cli(capsys, "deploy", "--data-dir", data, "--checkpoint", "r",
                      "--view", "ext=nope", "--duration", "0.2")  # fmt: skip
    assert rc != 0 and "no camera 'nope'" in err


def test_a_view_mapped_to_nothing_is_refused_before_the_arm_moves(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from hal.mock.robot import MockRobot

    run = tiny_checkpoint(tmp_path)  # views ego, ext
    hal = tmp_path / "hal.toml"
    hal.write_text(SMALL)
    moved: list[object] = []
    monkeypatch.setattr(MockRobot, "connect", lambda self: moved.append(self))
    # a deployment with neither a headset nor a camera for ego is refused:
    from learning.deploy.sources import ViewMappingError, resolve_views

    with pytest.raises(ViewMappingError, match="view 'ego' maps to no camera"):
        resolve_views(load_policy(run).data.views, {"camera": object()},  # type: ignore[dict-item]
                      headset=False)  # fmt: skip
    rc, _, err = _cli(capsys, "deploy", "--hal", str(hal), "--checkpoint", str(run),
                      "--view", "ego=head_cam", "--duration", "0.2")  # fmt: skip
    assert rc != 0 and "--view ego=head_cam: no camera 'head_cam'" in err
    assert moved == []  # refused before anything connected


def test_eval_reads_the_egocentric_view_from_a_head_fixed_camera(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hal.mock.world import HEAD_FIXED_T_WORLD_CAM, MockWorld

    run = tiny_checkpoint(tmp_path)  # trained on ego + ext (headset images)
    poses: list[np.ndarray] = []
    headset: list[object] = []
    fixed, ego = MockWorld.render_fixed, MockWorld.render_egocentric

    def spy_fixed(self: MockWorld, T: np.ndarray, serial: str) -> RgbdFrame:
        poses.append(T.copy())
        return fixed(self, T, serial)

    def spy_ego(self: MockWorld, quality: int = 80) -> EgocentricImage:
        headset.append(1)
        return ego(self, quality)

    monkeypatch.setattr(MockWorld, "render_fixed", spy_fixed)
    monkeypatch.setattr(MockWorld, "render_egocentric", spy_ego)
    result = evaluate(run, "pickplace", rollouts=1, seed=3, max_time_s=0.3)
    assert result.rollouts == 1
    assert any(np.abs(T - HEAD_FIXED_T_WORLD_CAM).max() < 1e-12 for T in poses)
    assert headset == []  # nobody wears a headset at deployment
    assert HEAD_CAMERA == "head_cam"


def test_calibrate_camera_measures_the_named_camera(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from hal.mock.world import HEAD_FIXED_T_WORLD_CAM

    hal = tmp_path / "hal.toml"
    hal.write_text('[hal.cameras.head_cam]\ntype = "mock"\nmount = "head_fixed"\n')
    data = str(tmp_path / "data")
    rc, out, err = _cli(capsys, "calibrate", "camera", "--method", "touch", "--camera",
                        "head_cam", "--hal", str(hal), "--data-dir", data, "--json")  # fmt: skip
    assert rc == 0, out + err
    res = json.loads(out)
    assert res["camera"] == "head_cam" and "track_cam__head_cam__" in res["file"]
    # measured with the head-fixed camera (the mock's track frame is its world frame)
    assert np.abs(np.asarray(res["T"])[:3, 3] - HEAD_FIXED_T_WORLD_CAM[:3, 3]).max() < 0.03
    assert res["error_mm"] < 15.0
    rc, out, err = _cli(capsys, "calibrate", "camera", "--method", "touch", "--camera", "top",
                        "--hal", str(hal), "--data-dir", data)  # fmt: skip
    assert rc != 0 and "--camera top: no RGB-D camera of that name" in out + err
