"""`armimic doctor`: findings name the problem and the fix; exit status says whether to act."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np

from console.cli import main
from console.commands.doctor import Check, TickWork, check_machine, run_checks, summary_line
from sessions.calibrations import MAX_AGE_DAYS, CalibrationFile, save_calibration


def test_mock_world_passes(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["doctor", "--data-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "problem(s) to fix" not in out
    # the machine check ran (its verdict depends on this machine's load, not asserted here)
    assert "deploy loop" in out and "live loop" in out and "cpu load" in out


def test_a_machine_too_slow_or_too_busy_for_the_loop_rates_is_warned_about() -> None:
    slow = {c.name: c for c in check_machine(TickWork(deploy_s=0.03, live_s=0.02), 5.2, 2)}
    assert (
        slow["deploy loop"].status == "warn"
        and "cannot hold the rate" in slow["deploy loop"].detail
    )
    assert "30.0 ms of work per 40 ms tick" in slow["deploy loop"].detail
    assert slow["live loop"].status == "ok"
    assert slow["cpu load"].status == "warn" and "5.2 on 2 core(s)" in slow["cpu load"].detail
    quiet = check_machine(TickWork(deploy_s=0.004, live_s=0.02), 0.3, 2)
    assert all(c.status == "ok" for c in quiet)
    assert summary_line(list(slow.values())).startswith("no problem to fix; 2 warning(s)")
    assert summary_line(quiet) == "all checks passed"


def test_real_devices_without_a_camera_calibration_do_not_pass(tmp_path: Path) -> None:
    """It said "all checks passed" with no calibration at all for real devices."""
    hal = tmp_path / "hal.toml"
    hal.write_text('[hal.camera]\ntype = "realsense"\nserial = "123"\n')
    checks = {c.name: c for c in run_checks(str(hal), tmp_path, machine=False)}
    cam, robot = checks["calibration track_cam"], checks["calibration base_cam"]
    assert cam.status == "fail" and "armimic calibrate camera --method touch|board" in cam.fix
    assert robot.status == "warn" and "armimic calibrate robot" in robot.fix
    assert summary_line([cam, Check("disk space", "ok", "")]) != "all checks passed"
    save_calibration(tmp_path, CalibrationFile("track_cam", np.eye(4), "touch", residual_mm=4.1,
                                               devices={"camera": "123"}))  # fmt: skip
    save_calibration(tmp_path, CalibrationFile("base_cam", np.eye(4), "touch", residual_mm=0.8))
    checks = {c.name: c for c in run_checks(str(hal), tmp_path, machine=False)}
    assert checks["calibration track_cam"].status == "ok"
    assert "4.1 mm" in checks["calibration track_cam"].detail
    assert checks["calibration base_cam"].status == "ok"
    assert {c.name for c in run_checks(None, tmp_path, machine=False)} >= {"calibration"}


def test_old_foreign_or_poor_calibrations_say_what_to_run(tmp_path: Path) -> None:
    hal = tmp_path / "hal.toml"
    hal.write_text('[hal.camera]\ntype = "realsense"\nserial = "123"\n')
    old = time.time() - (MAX_AGE_DAYS + 1) * 86400
    save_calibration(tmp_path, CalibrationFile("track_cam", np.eye(4), "board", residual_mm=2.0,
                                               created=old))  # fmt: skip
    save_calibration(tmp_path, CalibrationFile("base_cam", np.eye(4), "touch", residual_mm=1.0,
                                               devices={"camera": "999"}))  # fmt: skip
    checks = {c.name: c for c in run_checks(str(hal), tmp_path, machine=False)}
    cam, robot = checks["calibration track_cam"], checks["calibration base_cam"]
    assert cam.status == "fail" and "days old" in cam.detail and "calibrate camera" in cam.fix
    assert robot.status == "fail" and "camera 999" in robot.detail and "123" in robot.detail
    assert "calibrate robot" in robot.fix


def test_a_mock_world_that_hides_its_set_up_needs_calibrations(tmp_path: Path) -> None:
    hal = tmp_path / "hal.toml"
    hal.write_text("[hal.world]\nreveal_calibration = false\n")
    checks = {c.name: c for c in run_checks(str(hal), tmp_path, machine=False)}
    assert checks["calibration track_cam"].status == "fail"
    assert "no camera calibration" in checks["calibration track_cam"].detail
    revealed = {c.name: c for c in run_checks(None, tmp_path, machine=False)}
    assert revealed["calibration"].status == "ok" and "reveals" in revealed["calibration"].detail


def test_unreachable_robot_and_busy_port_say_what_to_fix(tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        hal = tmp_path / "hal.toml"
        hal.write_text(f'[hal.robot]\ntype = "ur"\nhost = "127.0.0.9"\n'
                       f'[hal.headset]\ntype = "quest"\nport = {port}\n')  # fmt: skip
        checks = {c.name: c for c in run_checks(str(hal), tmp_path, machine=False)}
    rtde = checks["robot RTDE"]
    assert rtde.status == "fail" and "127.0.0.9:30004" in rtde.detail
    assert checks["headset port"].status == "fail" and "port" in checks["headset port"].fix


def test_bad_config_is_one_clear_failure(tmp_path: Path) -> None:
    hal = tmp_path / "hal.toml"
    hal.write_text('[hal.robot]\ntype = "kuka"\n')
    (check,) = run_checks(str(hal), tmp_path, machine=False)
    assert check.status == "fail" and "kuka" in check.detail and "mock" in check.detail
