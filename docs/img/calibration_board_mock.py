"""Render docs/img/calibration-board-mock.png: one frame of the mock world's external camera,
the calibration board on the table (``python docs/img/calibration_board_mock.py``)."""

from pathlib import Path

import cv2

from hal.mock.world import MockWorld, WorldConfig

if __name__ == "__main__":
    frame = MockWorld(WorldConfig(seed=0, depth_noise=False)).render_external()
    out = Path(__file__).with_name("calibration-board-mock.png")
    cv2.imwrite(str(out), cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
    print(f"wrote {out}")
