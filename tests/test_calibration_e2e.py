"""End to end with the truth hidden from the session (issue 15): a mock world with
``reveal_calibration = false`` → calibrate the camera (touch routine, the scripted operator
touching the board's rings) and the robot (TCP touch, the scripted freedrive) → record pick-place
episodes with the depth collision check on → ``armimic process`` accepts them → replay succeeds.

The issue's full version (20 episodes, >= 90 % replay) is ``run_e2e(..., episodes=20)``:
``python -c "from tests.test_calibration_e2e import main; main()"`` (see docs/recording.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from console.cli import main as cli
from core.board import DEFAULT_BOARD, touch_points
from hal.config import load_hal_config
from hal.factory import Devices
from hal.mock.calibration import board_points_world
from hal.mock.robot import MockRobot
from hal.mock.world import MockWorld
from sessions.align import AlignConfig, read_aligned
from sessions.anchor import pose_difference
from sessions.builder import session_devices
from sessions.calibrate import (
    CalibrationResult,
    RobotTouchRoutine,
    TouchRoutine,
    board_in_frames,
    run_touch,
)
from sessions.calibrations import current, save_calibration
from sessions.collect import record_episodes
from sessions.episode import EpisodeMeta

#: One set-up for every episode, as in a lab: the base stays where it was calibrated.
HIDDEN_HAL = "[hal.world]\nreveal_calibration = false\nbase_jitter_m = 0.0\nbase_jitter_deg = 0.0\n"
DT_S = 1.0 / 72.0


def _world(devices: Devices) -> MockWorld:
    assert isinstance(devices.world, MockWorld)
    return devices.world


def _rings(world: MockWorld) -> np.ndarray:
    """The board's rings in world [m]: the mock person sees where the sheet lies."""
    points = np.array([p.p_board for p in touch_points(DEFAULT_BOARD)])
    return board_points_world(world.truth().T_world_board, points)


def calibrate_camera(devices: Devices) -> CalibrationResult:
    """The touch routine: the board in the camera, the operator's fingertip on each ring."""
    world = _world(devices)
    assert devices.camera is not None
    routine = TouchRoutine(board_in_frames([devices.camera.read_latest()]))
    world.operator.begin_touch_routine(_rings(world))
    end_ns = world.t_ns + int(120e9)
    run_touch(devices.headset, routine, lambda: world.step(DT_S), lambda _e: None,
              lambda: world.t_ns > end_ns)  # fmt: skip
    return routine.result()


def calibrate_robot(devices: Devices) -> CalibrationResult:
    """The TCP touch routine: the person guides the arm's pointer onto each ring in freedrive,
    the joint angles read from the robot at each confirmation."""
    from hal.mock.calibration import POINTER_TCP

    world = _world(devices)
    assert devices.camera is not None
    routine = RobotTouchRoutine(board_in_frames([devices.camera.read_latest()]),
                                T_tool0_tip=POINTER_TCP)  # fmt: skip
    robot = MockRobot(world=world)
    robot.connect()
    try:
        world.freedrive.begin(_rings(world), robot.read_state().q)
        end_ns = world.t_ns + int(120e9)
        while not routine.done and world.t_ns < end_ns:
            world.step(DT_S)
            if world.freedrive.take_confirmation() is not None:
                routine.confirm(robot.read_state().q)
    finally:
        robot.disconnect()
    return routine.result()


def calibrate(hal: str, root: Path) -> dict[str, float]:
    """Calibrate camera and robot on the hidden world, store both; their errors against the
    truth [mm, deg] for the report (only a test may look at the truth)."""
    devices = session_devices(load_hal_config(hal), images=False)
    for d in devices.present():
        d.connect()
    try:
        cam, base = calibrate_camera(devices), calibrate_robot(devices)
        t = _world(devices).truth()
    finally:
        for d in devices.present():
            d.disconnect()
    save_calibration(root, cam.to_file())
    save_calibration(root, base.to_file())
    cam_mm, cam_deg = pose_difference(cam.T, t.T_world_cam)
    base_mm, base_deg = pose_difference(base.T, np.linalg.inv(t.T_world_base) @ t.T_world_cam)
    return {"camera_residual_mm": cam.residual_mm, "camera_error_mm": cam_mm,
            "camera_error_deg": cam_deg, "robot_residual_mm": base.residual_mm,
            "robot_error_mm": base_mm, "robot_error_deg": base_deg}  # fmt: skip


def run_e2e(workdir: Path, episodes: int, seed: int = 0) -> dict[str, object]:
    """Calibrate, record ``episodes`` with the collision check on, process, replay."""
    hal = workdir / "hidden.toml"
    hal.write_text(HIDDEN_HAL)
    data = workdir / "data"
    report: dict[str, object] = dict(calibrate(str(hal), data))
    results = record_episodes("pickplace", episodes, hal_config=str(hal), seed=seed,
                              data_dir=str(data))  # fmt: skip
    report["recorded"] = len(results)
    report["demo_success"] = sum(bool(r.human_success) for r in results)
    report["environment_off"] = [r.record.id for r in results
                                 if _meta(data, r.record.file).no_environment]  # fmt: skip
    report["camera_calibration"] = sorted({_meta(data, r.record.file).camera_calibration["source"]
                                           for r in results})  # fmt: skip
    process = cli(["process", "--data-dir", str(data), "--out", "e2e", "--json"])
    replay = _replay(data)
    report.update(process_rc=process, replay=replay)
    return report


def _meta(data: Path, file: str) -> EpisodeMeta:
    return read_aligned(data / file, AlignConfig(images=False)).meta


def _replay(data: Path) -> dict[str, object]:
    from io import StringIO

    out, saved = StringIO(), sys.stdout
    sys.stdout = out
    try:
        rc = cli(["replay", "--all", "--data-dir", str(data), "--json"])
    finally:
        sys.stdout = saved
    final = json.loads(out.getvalue().strip().splitlines()[-1])
    return {"rc": rc, "rate": final["rate"], "n": len(final["results"])}


def test_calibrate_record_process_replay_with_the_truth_hidden(tmp_path: Path) -> None:
    r = run_e2e(tmp_path, episodes=2)
    assert r["camera_error_mm"] < 10.0 and r["robot_error_mm"] < 5.0  # type: ignore[operator]
    assert current(tmp_path / "data", "track_cam") is not None
    assert r["recorded"] == 2 and r["environment_off"] == []   # collision checks on
    assert r["camera_calibration"] == ["stored"]
    assert r["process_rc"] == 0
    replay = r["replay"]
    assert isinstance(replay, dict) and replay["rc"] == 0 and replay["n"] == 2
    assert replay["rate"] >= 0.5


def main() -> None:
    """The issue's full acceptance run: 20 episodes, printed as one JSON line."""
    import tempfile

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    with tempfile.TemporaryDirectory() as d:
        print(json.dumps(run_e2e(Path(d), episodes=n)), flush=True)
