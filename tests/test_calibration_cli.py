"""`armimic calibrate camera|robot|board|list` (in process, console.cli.main); the routines run
on the mock world in simulated time, its truth hidden (``reveal_calibration = false``)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from console.cli import main
from core.board import DEFAULT_BOARD, GRIPPER_PLATE, detect_plate
from core.poses import FloatArray
from hal.mock import calibration as mock_calibration
from hal.mock import calibration_person
from hal.types import CameraIntrinsics
from sessions import calibrations


def test_calibrate_board_writes_a_png_at_the_stated_scale(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "board.png"
    assert main(["calibrate", "board", "--out", str(out), "--dpi", "200", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["sheet_mm"] == [200.0, 260.0] and info["square_mm"] == 30.0
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    w_m, h_m = DEFAULT_BOARD.size_m
    assert img.shape == (round(h_m * info["px_per_m"]), round(w_m * info["px_per_m"]))
    assert main(["calibrate", "board", "--out", str(tmp_path / "b.pdf")]) == 2
    assert "write a .png" in capsys.readouterr().err


def test_calibrate_board_plate_writes_the_gripper_plate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plate.png"
    assert main(["calibrate", "board", "--plate", "--out", str(out), "--dpi", "300", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["sheet_mm"] == [90.0, 70.0] and info["square_mm"] == 20.0
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    assert img.shape == (round(0.070 * info["px_per_m"]), round(0.090 * info["px_per_m"]))
    # seen face-on by a camera 1 m away with f = px_per_m [px], the PNG is its own image
    f = info["px_per_m"]
    intr = CameraIntrinsics(img.shape[1], img.shape[0], f, f, img.shape[1] / 2 - 0.5,
                            img.shape[0] / 2 - 0.5)  # fmt: skip
    assert detect_plate(np.asarray(img, np.uint8), intr, GRIPPER_PLATE).n_corners == 6


def test_calibrate_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate", "list", "--data-dir", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["calibrations"] == []
    calibrations.save_calibration(tmp_path, calibrations.CalibrationFile(
        "track_cam", np.eye(4), "touch", residual_mm=3.2, points=5))  # fmt: skip
    assert main(["calibrate", "list", "--data-dir", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "track_cam" in text and "touch" in text and "3.2 mm" in text


# ------------------------------------------------ calibrate camera / robot on the mock world
#: The mock world hiding its camera and base poses, as real devices do (the CLI reports its
#: error against MockWorld.truth(); the routines never see it).
HIDDEN = "[hal.world]\nreveal_calibration = false\n"
NOISE_FREE = HIDDEN + "hand_noise_mm = 0.0\ndepth_noise = false\n"


def calibrate(tmp_path: Path, capsys: pytest.CaptureFixture[str], what: str, method: str,
              hal: str, *extra: str) -> tuple[int, dict[str, Any], str]:  # fmt: skip
    """Run `armimic calibrate WHAT --method METHOD --json` on a HAL file holding ``hal``;
    (exit code, the JSON object, the progress lines on stderr)."""
    config = tmp_path / "hal.toml"
    config.write_text(hal)
    rc = main(["calibrate", what, "--method", method, "--hal", str(config), "--data-dir",
               str(tmp_path / "data"), "--json", *extra])  # fmt: skip
    out = capsys.readouterr()
    return rc, json.loads(out.out), out.err


def stored(tmp_path: Path) -> list[calibrations.CalibrationFile]:
    return calibrations.list_calibrations(tmp_path / "data")


@pytest.mark.parametrize(("what", "method", "kind"), [
    ("camera", "touch", "track_cam"), ("camera", "board", "track_cam"),
    ("robot", "touch", "base_cam")])  # fmt: skip
def test_noise_free_calibration_recovers_the_truth_and_is_listed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], what: str, method: str, kind: str
) -> None:
    rc, out, progress = calibrate(tmp_path, capsys, what, method, NOISE_FREE)
    assert rc == 0, out
    assert out["error_mm"] < 2.0 and out["error_deg"] < 0.2
    assert (out["kind"], out["method"], out["points"]) == (kind, method, 5)
    assert out["residual_mm"] < 2.0 and len(out["residuals_mm"]) >= 5
    assert "board found in the camera" in progress
    [cal] = stored(tmp_path)
    assert str(cal.path) == out["file"] and cal.kind == kind
    assert cal.devices == {"camera": "mock-d435"}
    np.testing.assert_allclose(cal.T, out["T"], atol=1e-8)
    assert main(["calibrate", "list", "--data-dir", str(tmp_path / "data"), "--json"]) == 0
    [row] = json.loads(capsys.readouterr().out)["calibrations"]
    assert (row["kind"], row["method"], row["file"]) == (kind, method, out["file"])
    assert row["problems"] == []


def test_touch_progress_names_each_point_and_its_residual(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _, progress = calibrate(tmp_path, capsys, "camera", "touch", NOISE_FREE)
    assert rc == 0
    lines = progress.splitlines()
    for i in range(1, 6):
        assert any(line.startswith(f"touch point {i} of 5: ring {i}") for line in lines)
    assert "ring 1, top left taken (1 of 5)" in lines
    last = "ring 5, left edge taken (5 of 5), residual so far"
    assert any(line.startswith(last) for line in lines)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_handeye_on_the_mock_world(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                   seed: int) -> None:  # fmt: skip
    """The gripper's ChArUco plate at the RealSense's default 640x480, noise-free: within
    2 mm / 0.2 deg of the truth (measured 0.13-0.40 mm, 0.005-0.042 deg over seeds 0-4; the
    old single 40 mm marker was refused here, residual 21 mm), the residual honest (< 1 mm)."""
    rc, out, progress = calibrate(tmp_path, capsys, "robot", "handeye", NOISE_FREE,
                                  "--seed", str(seed))  # fmt: skip
    assert rc == 0, out
    assert out["method"] == "handeye" and out["points"] == 10
    assert out["error_mm"] < 2.0 and out["error_deg"] < 0.2 and out["residual_mm"] < 1.0
    assert "pose 1 of 10: plate seen" in progress
    assert [c.method for c in stored(tmp_path)] == ["handeye"]


def test_touch_with_the_default_hand_noise(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """Five seeds of the mock's default hand-tracking noise (3 mm): every run within 1 cm at
    the board and 1 deg, and the residual within a factor 2 of the actual error at the board in
    at least 4 of 5 (measured over 10 seeds: 8 of 10, the ratio 0.47-2.08)."""
    within = 0
    for seed in range(5):
        run_dir = tmp_path / str(seed)
        run_dir.mkdir()
        rc, out, _ = calibrate(run_dir, capsys, "camera", "touch", HIDDEN, "--seed", str(seed))
        assert rc == 0, out
        assert out["error_board_mm"] < 10.0 and out["error_deg"] < 1.0
        within += 0.5 <= out["residual_mm"] / out["error_board_mm"] <= 2.0
    assert within >= 4


def _no_board_in_view(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mock_calibration, "BOARD_CENTER_XY", (0.16, 0.5))


def _board_half_hidden(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(mock_calibration, "BOARD_CENTER_XY", (0.3, 0.28))


def _person_touches(change: Callable[[FloatArray], FloatArray]) -> Callable[
        [pytest.MonkeyPatch], None]:  # fmt: skip
    def patch(monkeypatch: pytest.MonkeyPatch) -> None:
        rings = calibration_person.ring_positions
        monkeypatch.setattr(calibration_person, "ring_positions",
                            lambda world, points: change(rings(world, points)))  # fmt: skip
    return patch


@pytest.mark.parametrize(("what", "mishap", "message"), [
    ("camera", _no_board_in_view, "no board markers seen"),
    ("robot", _no_board_in_view, "no board markers seen"),
    ("camera", _board_half_hidden, "only 14 of 24 board corners seen"),
    ("camera", _person_touches(lambda p: p[[1, 0, 2, 3, 4]]), "above the 15 mm limit"),
    ("robot", _person_touches(lambda p: p[[1, 0, 2, 3, 4]]), "above the 5 mm limit"),
    ("camera", _person_touches(lambda p: p[:3]), "3 point(s) touched, need at least 4"),
    ("camera", _person_touches(lambda p: p[0] + np.linspace(0, 1, 5)[:, None] * (p[1] - p[0])),
     "on one line"),
])  # fmt: skip
def test_a_failed_calibration_says_why_and_stores_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
    what: str, mishap: Callable[[pytest.MonkeyPatch], None], message: str,
) -> None:
    mishap(monkeypatch)
    rc, out, _ = calibrate(tmp_path, capsys, what, "touch", NOISE_FREE)
    assert rc == 1
    assert message in out["error"] and "nothing stored" in out["error"]
    assert not calibrations.folder(tmp_path / "data").exists() or stored(tmp_path) == []


def test_an_unreachable_robot_is_one_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, _ = calibrate(tmp_path, capsys, "robot", "touch",
                           '[hal.robot]\ntype = "ur"\nhost = "127.0.0.1"\n' + HIDDEN)  # fmt: skip
    assert rc == 2 and "unreachable" in out["error"]
    assert stored(tmp_path) == []
