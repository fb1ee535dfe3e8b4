"""The session side of calibration (issue 15): a live session uses the stored calibrations of a
world that hides its set-up, says where its camera pose came from, refuses to record a robot
episode without one (unless --no-environment, stored in the episode), keeps the base relative to
the camera, and deployment refuses to arm without a robot calibration."""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from console.cli import main
from core.poses import invert
from hal.config import load_hal_config
from hal.factory import Devices
from hal.mock.world import MockWorld
from hal.mock.world_config import WorldConfig
from learning.deploy.runner import deploy_calibration, placement_from_calibrations
from sessions.align import AlignConfig, read_aligned
from sessions.anchor import CameraAnchor, age_text, is_drift, pose_difference
from sessions.base_calibration import save_base
from sessions.builder import session_devices
from sessions.calibrations import CalibrationFile, current, list_calibrations, save_calibration
from sessions.episode import EpisodeMeta
from sessions.errors import CalibrationMissingError, RecordingRefusedError
from sessions.events import CalibrationDrift, CameraAnchored, SessionEvent
from sessions.live import LiveConfig, LiveSession
from sessions.store import EpisodeStore

REFUSAL = "armimic calibrate camera --method touch|board"


@pytest.fixture
def hidden_hal(tmp_path: Path) -> str:
    """A mock world that keeps its camera and base poses to itself, as real devices do."""
    path = tmp_path / "hidden.toml"
    path.write_text("[hal.world]\nreveal_calibration = false\n")
    return str(path)


@pytest.fixture
def hidden_devices(hidden_hal: str) -> Iterator[Devices]:
    devices = session_devices(load_hal_config(hidden_hal), images=False)
    for d in devices.present():
        d.connect()
    yield devices
    for d in devices.present():
        d.disconnect()


def truth(devices: Devices) -> tuple[np.ndarray, np.ndarray]:
    """(T_world_cam, T_world_base) of the hidden mock world: what a calibration would measure."""
    assert isinstance(devices.world, MockWorld)
    t = devices.world.truth()
    return t.T_world_cam, t.T_world_base


def known(T: np.ndarray | None) -> np.ndarray:
    assert T is not None
    return T


def session(devices: Devices, data: Path, **config: object) -> LiveSession:
    return LiveSession(devices, LiveConfig(data_dir=str(data), **config))  # type: ignore[arg-type]


def test_a_hidden_camera_without_calibration_refuses_to_record(hidden_devices: Devices,
                                                               tmp_path: Path) -> None:  # fmt: skip
    s = session(hidden_devices, tmp_path / "data")
    st = s.status()
    assert st.calibration is None and st.T_world_cam is None
    assert REFUSAL in st.calibration_text
    assert st.environment_off == "no calibration of camera 'camera'"
    with pytest.raises(RecordingRefusedError, match="armimic calibrate camera --method"):
        s.start_recording()
    assert s.capture is None and not list((tmp_path / "data" / "recordings").glob("*.mcap"))
    ok = session(hidden_devices, tmp_path / "data", no_environment=True)
    assert ok.recording_refusal() is None
    assert ok.status().environment_off == "off by request (--no-environment)"


def test_the_cli_refuses_then_records_with_no_environment_stored_in_the_episode(
        hidden_hal: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    data = str(tmp_path / "data")
    common = ["record", "--hal", hidden_hal, "--no-ego", "--data-dir", data, "--json"]
    assert main(common) == 2
    assert REFUSAL in json.loads(capsys.readouterr().out.strip().splitlines()[-1])["error"]
    assert EpisodeStore(data).episodes() == []
    # no camera pose: only an old-format base file (tracking frame) can place the base
    world = MockWorld(WorldConfig(reveal_calibration=False))
    save_base(Path(data), "default", world.truth().T_world_base)
    assert main([*common, "--no-environment"]) == 0
    (rec,) = EpisodeStore(data).episodes()
    ep = read_aligned(Path(data) / rec.file, AlignConfig(images=False))
    assert ep.meta.no_environment is True and ep.meta.camera_calibration == {}


def test_stored_calibrations_place_camera_base_and_table(hidden_devices: Devices,
                                                         tmp_path: Path) -> None:  # fmt: skip
    T_world_cam, T_world_base = truth(hidden_devices)
    made = time.time() - 2 * 3600 - 30
    save_calibration(tmp_path, CalibrationFile("track_cam", T_world_cam, "touch",
                                               residual_mm=4.1, created=made))  # fmt: skip
    save_calibration(tmp_path, CalibrationFile("cam_base", invert(T_world_cam) @ T_world_base,
                                               "joystick"))  # fmt: skip
    s = session(hidden_devices, tmp_path)
    st = s.status()
    assert st.calibration is not None and st.calibration.source == "stored"
    assert st.calibration_text == "calibration: touch 4.1 mm, 2 h ago"
    assert st.environment_off is None and s.recording_refusal() is None
    np.testing.assert_allclose(known(s._T_track_cam), T_world_cam, atol=1e-9)
    np.testing.assert_allclose(known(s._T_track_base), T_world_base, atol=1e-9)
    # the board lies on the table: its plane seen by the camera is the table top (z = 0 of the
    # mock world), here in the base frame
    table = s.tracker.monitor.config.table_z  # type: ignore[attr-defined]
    assert table == pytest.approx(-T_world_base[2, 3], abs=0.005)
    cap = s.start_recording()
    assert cap.recorder.meta.camera_calibration["source"] == "stored"
    assert cap.recorder.meta.camera_calibration["residual_mm"] == 4.1
    assert cap.recorder.meta.no_environment is False
    s.stop_recording()


def test_an_old_track_base_file_is_migrated_once_to_cam_base(hidden_devices: Devices,
                                                             tmp_path: Path) -> None:  # fmt: skip
    T_world_cam, T_world_base = truth(hidden_devices)
    save_calibration(tmp_path, CalibrationFile("track_cam", T_world_cam, "board", residual_mm=2.0))
    save_base(tmp_path, "default", T_world_base)  # the old format: base in the tracking frame
    s = session(hidden_devices, tmp_path)
    np.testing.assert_allclose(known(s._T_track_base), T_world_base, atol=1e-9)
    migrated = current(tmp_path, "cam_base")
    assert migrated is not None
    np.testing.assert_allclose(T_world_cam @ migrated.T, T_world_base, atol=1e-9)
    session(hidden_devices, tmp_path)
    assert [c.kind for c in list_calibrations(tmp_path)].count("cam_base") == 1


def test_a_robot_calibration_places_the_base_for_collection(hidden_devices: Devices,
                                                            tmp_path: Path) -> None:  # fmt: skip
    T_world_cam, T_world_base = truth(hidden_devices)
    save_calibration(tmp_path, CalibrationFile("track_cam", T_world_cam, "touch", residual_mm=3.0))
    save_calibration(tmp_path, CalibrationFile("base_cam", invert(T_world_base) @ T_world_cam,
                                               "touch", residual_mm=0.5))  # fmt: skip
    s = session(hidden_devices, tmp_path)
    np.testing.assert_allclose(known(s._T_track_base), T_world_base, atol=1e-9)


def test_the_revealed_world_needs_no_calibration(tmp_path: Path) -> None:
    devices = session_devices(load_hal_config(None), images=False)
    s = session(devices, tmp_path)
    st = s.status()
    assert st.calibration is not None and st.calibration.source == "revealed"
    assert s.recording_refusal() is None and st.environment_off is None


def test_anchor_texts_and_drift_thresholds() -> None:
    T = np.eye(4)
    board = CameraAnchor("board", T, "board", 3.04, made_unix_s=100.0)
    assert board.text(112.0) == "re-anchored from board 3.0 mm, 12 s ago"
    assert CameraAnchor("stored", T, "touch", None, None).text(0.0) == "calibration: touch"
    assert [age_text(s) for s in (5, 300, 7300, 3 * 86400)] == ["5 s", "5 min", "2 h", "3 d"]
    moved = T.copy()
    moved[:3, 3] = (0.006, 0.008, 0.0)  # 10 mm: at the threshold, not above
    assert pose_difference(T, moved) == pytest.approx((10.0, 0.0))
    assert not is_drift(T, moved)
    moved[0, 3] = 0.012
    assert is_drift(T, moved)
    a = np.deg2rad(1.5)
    turned = T.copy()
    turned[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    assert pose_difference(T, turned)[1] == pytest.approx(1.5) and is_drift(T, turned)


def test_old_episode_meta_reads_with_the_environment_check_on() -> None:
    old = json.dumps({"id": "e1", "task": "pickplace", "modality": "robot", "rate_hz": 10.0})
    meta = EpisodeMeta.from_json(old)
    assert meta.no_environment is False and meta.camera_calibration == {}
    new = EpisodeMeta("e2", "pickplace", "robot", no_environment=True,
                      camera_calibration={"source": "stored"})  # fmt: skip
    assert EpisodeMeta.from_json(new.to_json()) == new


def test_deployment_without_a_robot_calibration_refuses_to_arm(tmp_path: Path) -> None:
    hidden = MockWorld(WorldConfig(reveal_calibration=False))
    with pytest.raises(CalibrationMissingError, match="armimic calibrate robot"):
        deploy_calibration(None, hidden, tmp_path)
    with pytest.raises(CalibrationMissingError, match="armimic calibrate robot"):
        placement_from_calibrations(tmp_path)
    T_base_cam = hidden.truth().T_world_cam.copy()
    save_calibration(tmp_path, CalibrationFile("base_cam", T_base_cam, "handeye", residual_mm=1.0))
    placed = deploy_calibration(None, hidden, tmp_path)
    np.testing.assert_allclose(placed.T_world_base, np.eye(4))
    np.testing.assert_allclose(placed.T_world_cam, T_base_cam)
    revealed = MockWorld(WorldConfig())
    assert revealed.revealed is not None
    np.testing.assert_allclose(deploy_calibration(None, revealed, tmp_path).T_world_cam,
                               revealed.revealed.T_world_cam)  # fmt: skip


def run_until(s: LiveSession, events: queue.Queue[SessionEvent], kind: type,
              sim_s: float) -> SessionEvent | None:  # fmt: skip
    """Tick ``s`` until an event of ``kind`` is published (None after ``sim_s`` of world time)."""
    for _ in range(int(sim_s * 72)):
        s.tick()
        while not events.empty():
            ev = events.get_nowait()
            if isinstance(ev, kind):
                return ev
    return None


@pytest.fixture
def hidden_devices_with_images(tmp_path: Path) -> Iterator[Devices]:
    """Headset images large enough to see the A4 board's markers from the operator's head."""
    path = tmp_path / "hidden-hd.toml"
    path.write_text("[hal.world]\nreveal_calibration = false\nwidth = 1280\nheight = 960\n")
    devices = session_devices(load_hal_config(str(path)), images=True)
    for d in devices.present():
        d.connect()
    yield devices
    for d in devices.present():
        d.disconnect()


def test_the_board_re_anchors_a_session_and_flags_a_stored_pose_that_drifted(
        hidden_devices_with_images: Devices, tmp_path: Path) -> None:  # fmt: skip
    devices = hidden_devices_with_images
    T_world_cam, _ = truth(devices)
    s = session(devices, tmp_path / "none", reanchor_period_s=1.0)
    anchored = run_until(s, s.events.subscribe(), CameraAnchored, 8.0)
    assert isinstance(anchored, CameraAnchored) and anchored.source == "board"
    st = s.status()
    assert st.calibration is not None and st.calibration_text.startswith("re-anchored from board")
    assert pose_difference(known(s._T_track_cam), T_world_cam)[0] < 10.0
    assert s.recording_refusal() is None
    moved = T_world_cam.copy()
    moved[:3, 3] += (0.03, 0.0, 0.0)  # the camera was nudged 3 cm since it was calibrated
    save_calibration(tmp_path / "old", CalibrationFile("track_cam", moved, "touch",
                                                       residual_mm=3.0))  # fmt: skip
    s = session(devices, tmp_path / "old", reanchor_period_s=1.0)
    drift = run_until(s, s.events.subscribe(), CalibrationDrift, 8.0)
    assert isinstance(drift, CalibrationDrift) and 20.0 < drift.distance_mm < 40.0
    assert "DRIFT" in s.status().calibration_text
