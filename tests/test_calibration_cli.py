"""`armimic calibrate board` and `armimic calibrate list` (in process, console.cli.main)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from console.cli import main
from core.board import DEFAULT_BOARD
from sessions import calibrations


def test_calibrate_board_writes_a_png_at_the_stated_scale(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "board.png"
    assert main(["calibrate", "board", "--out", str(out), "--dpi", "200", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["sheet_mm"] == [200.0, 260.0] and info["square_mm"] == 30.0
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    w_m, h_m = DEFAULT_BOARD.size_m
    assert img.shape == (round(h_m * info["px_per_m"]), round(w_m * info["px_per_m"]))
    assert main(["calibrate", "board", "--out", str(tmp_path / "b.pdf")]) == 2
    assert "write a .png" in capsys.readouterr().err


def test_calibrate_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate", "list", "--data-dir", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["calibrations"] == []
    calibrations.save_calibration(tmp_path, calibrations.CalibrationFile(
        "track_cam", np.eye(4), "touch", residual_mm=3.2, points=5))  # fmt: skip
    assert main(["calibrate", "list", "--data-dir", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "track_cam" in text and "touch" in text and "3.2 mm" in text
