"""sessions.calibrate routines and sessions.calibrations storage, on synthetic data with a known
truth (camera, headset, robot poses chosen by the test)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from core.board import (
    DEFAULT_BOARD,
    FINGERTIP_RADIUS_M,
    GRIPPER_PLATE,
    BoardDetection,
    BoardNotFound,
    board_texture,
    texture_homography,
    texture_origin_m,
    touch_points,
)
from core.frames import rpy_to_matrix
from core.ik import solve_flange
from core.kinematics import fk
from core.poses import FloatArray, invert, rotation_angle
from core.rigid_fit import CalibrationError
from hal.jpeg import encode_jpeg
from hal.types import (
    HAND_JOINT_NAMES,
    INDEX_TIP,
    CameraIntrinsics,
    ControllerState,
    EgocentricImage,
    HeadsetSample,
    RgbdFrame,
)
from sessions import calibrations
from sessions.base_calibration import save_base
from sessions.calibrate import (
    FINGERTIP_WINDOW,
    RobotTouchRoutine,
    TouchRoutine,
    board_track_cam,
    hand_eye,
)

INTR = CameraIntrinsics(1280, 720, 900.0, 900.0, 639.5, 359.5)


def pose(rpy: tuple[float, float, float], xyz: tuple[float, float, float]) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(*rpy)
    T[:3, 3] = xyz
    return T


#: The camera looks down at the board from ~0.7 m; the headset's track frame is somewhere else.
T_CAM_BOARD = pose((-0.6, 0.1, 0.3), (-0.07, -0.05, 0.7))
T_TRACK_CAM = pose((1.9, -0.2, 0.7), (0.4, 1.1, -0.3))
DETECTION = BoardDetection(T_CAM_BOARD, 24, 0.1, np.zeros((24, 2)), np.zeros((24, 3)))


def errors(T: FloatArray, T_true: FloatArray) -> tuple[float, float]:
    return (float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])) * 1000,
            float(np.degrees(rotation_angle(T[:3, :3], T_true[:3, :3]))))  # fmt: skip


def error_at_points_mm(T: FloatArray, T_true: FloatArray, p_cam: FloatArray) -> float:
    """RMS displacement [mm] of points (camera frame) mapped by T instead of T_true."""
    d = p_cam @ (T[:3, :3] - T_true[:3, :3]).T + (T[:3, 3] - T_true[:3, 3])
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) * 1000


def sample(t: int, tip: FloatArray | None, pressed: bool = False) -> HeadsetSample:
    joints = None
    if tip is not None:
        joints = np.full((len(HAND_JOINT_NAMES), 3), np.nan)
        joints[INDEX_TIP] = tip
    return HeadsetSample(t, t, t, np.eye(4), None if tip is None else np.eye(4), joints,
                         0.0 if tip is None else 1.0, ControllerState(trigger=float(pressed)))


def tip_targets_track() -> FloatArray:
    tips = np.array([p.p_board for p in touch_points()]) + np.array([0, 0, -FINGERTIP_RADIUS_M])
    T = T_TRACK_CAM @ T_CAM_BOARD
    return tips @ T[:3, :3].T + T[:3, 3]


def touch_all(routine: TouchRoutine, rng: np.random.Generator | None = None,
              rms_m: float = 0.0) -> list[str]:  # fmt: skip
    """The operator: per point, hold the tip there, then press and release the trigger. Hand
    tracking error as the mock's (hal.mock.hand.HandNoise): rms_m 3D RMS, half its variance a
    per-sample Gaussian, half a whole-hand offset drifting with a 1 s time constant, i.e. a fresh
    offset per touch (touches are seconds apart)."""
    sigma = rms_m / np.sqrt(6.0)
    messages, t = [], 0
    for target in tip_targets_track()[: len(routine.points)]:
        bias = np.zeros(3) if rng is None else rng.normal(0, sigma, 3)
        for k in range(FINGERTIP_WINDOW + 3):
            t += 1
            noise = np.zeros(3) if rng is None else rng.normal(0, sigma, 3)
            ev = routine.feed(sample(t, target + bias + noise, pressed=k == FINGERTIP_WINDOW + 1))
            if ev is not None:
                messages.append(ev.message)
    return messages


def test_touch_routine_noise_free_recovers_the_camera() -> None:
    routine = TouchRoutine(DETECTION)
    routine.feed(sample(0, None))
    assert routine.progress() == "touch point 1 of 5: ring 1, top left"
    messages = touch_all(routine)
    assert messages[-1] == "ring 5, left edge taken (5 of 5)"
    assert routine.done and routine.next_point is None
    res = routine.result()
    dt, dr = errors(res.T, T_TRACK_CAM)
    assert dt < 2.0 and dr < 0.2
    assert (res.kind, res.method, res.points) == ("track_cam", "touch", 5)
    assert res.residual_mm < 0.01


def test_touch_routine_with_hand_noise_is_honest() -> None:
    """The mock's default 3 mm hand noise. Error over the touched area (the RMS displacement of
    the rings, where the hand works) within 1 cm for every seed, rotation within 1 deg for most
    (with 5 rings on an A4 sheet the rotation's tail passes 1 deg in ~2 % of draws, max 1.3 deg
    in 500), and the residual within a factor of 2 of the area error for most seeds, the median
    ratio near 1. The camera origin, ~0.7 m from the board, moves by the rotation error times
    that lever (median ~6 mm); the test bounds it loosely."""
    board_cam = np.array([p.p_board for p in touch_points()]) @ T_CAM_BOARD[:3, :3].T
    board_cam += T_CAM_BOARD[:3, 3]
    ratios, within = [], []
    for seed in range(30):
        routine = TouchRoutine(DETECTION)
        touch_all(routine, np.random.default_rng(seed), 0.003)
        res = routine.result()
        dt, dr = errors(res.T, T_TRACK_CAM)
        area_mm = error_at_points_mm(res.T, T_TRACK_CAM, board_cam)
        assert area_mm < 10.0 and dt < 20.0 and dr < 1.5, (seed, area_mm, dt, dr)
        within.append(dr < 1.0)
        ratios.append(res.residual_mm / area_mm)
    r = np.array(ratios)
    assert np.mean(within) >= 0.9, within
    assert 0.7 < np.median(r) < 1.6, r
    assert np.mean((r > 0.5) & (r < 2.0)) >= 0.8, r


def test_a_confirm_without_a_tracked_hand_is_refused() -> None:
    routine = TouchRoutine(DETECTION)
    routine.feed(sample(1, None))
    ev = routine.feed(sample(2, None, pressed=True))
    assert ev is not None and not ev.accepted
    assert "right hand not tracked" in ev.message and "ring 1" in ev.message
    assert routine.touched == 0 and routine.next_point is not None
    assert routine.next_point.name == "1"


def test_a_held_button_confirms_once_and_not_at_start() -> None:
    routine = TouchRoutine(DETECTION)
    tip = tip_targets_track()[0]
    for t in range(10):  # trigger already held when the routine starts
        assert routine.feed(sample(t, tip, pressed=True)) is None
    routine.feed(sample(10, tip))
    events = [routine.feed(sample(11 + t, tip, pressed=True)) for t in range(5)]
    assert [e is not None for e in events] == [True, False, False, False, False]
    assert routine.touched == 1


def test_fewer_than_four_touches_give_no_result() -> None:
    routine = TouchRoutine(DETECTION)
    routine.points = routine.points[:3]
    touch_all(routine)
    assert routine.done and not routine.can_finish
    with pytest.raises(CalibrationError, match=r"3 point.*at least 4.*nothing stored"):
        routine.result()


def test_collinear_touches_are_refused() -> None:
    """The operator touched points along one line (tracking stuck on one axis): no fit."""
    routine = TouchRoutine(DETECTION)
    t = 0
    for i in range(5):
        tip = np.array([0.1 * i, 0.0, 0.0])
        for k in range(FINGERTIP_WINDOW + 2):
            t += 1
            routine.feed(sample(t, tip, pressed=k == FINGERTIP_WINDOW))
    assert routine.touched == 5
    with pytest.raises(CalibrationError, match="destination points are coincident or on one line"):
        routine.result()


def test_redo_last_touch() -> None:
    routine = TouchRoutine(DETECTION)
    routine.points = routine.points[:2]
    touch_all(routine)
    routine.redo_last()
    assert routine.touched == 1 and routine.next_point is not None
    assert routine.next_point.name == "2"


#: The board lies face up (its z down) on the table 25 cm in front of the robot.
T_BASE_BOARD = pose((np.pi, 0.0, 0.4), (0.15, 0.1, 0.0))
T_BASE_CAM = T_BASE_BOARD @ invert(T_CAM_BOARD)


def test_robot_touch_routine_recovers_the_camera_in_the_base() -> None:
    T_tool0_tip = pose((0.0, 0.0, 0.0), (0.0, 0.0, 0.15))  # a 15 cm pointer
    routine = RobotTouchRoutine(DETECTION, DEFAULT_BOARD, T_tool0_tip)
    for p in touch_points():
        T_tip = T_BASE_BOARD @ pose((0.0, 0.0, 0.0), tuple(p.p_board))  # pointing into the board
        roots = solve_flange(T_tip @ invert(T_tool0_tip))
        assert roots, f"{p.label} out of reach"
        q = np.asarray(roots[0][1], dtype=np.float64)
        np.testing.assert_allclose(fk(q, T_tool0_tip)[:3, 3], T_tip[:3, 3], atol=1e-9)
        ev = routine.confirm(q)
        assert ev is not None and ev.accepted
    assert routine.confirm(q) is None
    res = routine.result()
    dt, dr = errors(res.T, T_BASE_CAM)
    assert dt < 2.0 and dr < 0.2 and res.kind == "base_cam"


#: The RealSense's default colour stream, with some lens distortion (the solver must use it).
INTR_640 = CameraIntrinsics(640, 480, 615.4, 615.4, 319.3, 241.3, (0.08, -0.15, 0.001, -0.001, 0.0))
T_TCP_PLATE = pose((1.4, 0.1, -0.2), (-0.04, -0.05, -0.1))


def plate_view(T_cam_plate: FloatArray, rng: np.random.Generator,
               noise_px: float) -> BoardDetection:  # fmt: skip
    """The plate's corners as a camera (INTR_640) sees them at T_cam_plate, with pixel noise."""
    obj = GRIPPER_PLATE.corners_m
    img, _ = cv2.projectPoints(obj, cv2.Rodrigues(T_cam_plate[:3, :3])[0], T_cam_plate[:3, 3],
                               INTR_640.K, np.asarray(INTR_640.coeffs))  # fmt: skip
    img = img.reshape(-1, 2) + rng.normal(0.0, noise_px, (len(obj), 2))
    return BoardDetection(T_cam_plate.copy(), len(obj), noise_px, img, obj)


def handeye_data(rng: np.random.Generator, n: int, spread_rad: float, noise_px: float,
                 pose_error_deg: float = 0.0) -> tuple[list[FloatArray], list[BoardDetection]]:
    """n robot poses with the plate 0.55-0.9 m in front of the camera, turned towards it and
    tilted up to spread_rad about random axes; each view's plate pose is off by
    pose_error_deg about an axis in the plate (as a small plate's PnP pose is) while its corners
    are exact but for noise_px of pixel noise."""
    A, B = [], []
    centre = np.array([GRIPPER_PLATE.squares_x, GRIPPER_PLATE.squares_y, 0.0]) * (
        GRIPPER_PLATE.square_m / 2)
    for _ in range(n):
        T_cam_plate = pose(tuple(rng.uniform(-spread_rad, spread_rad, 3)), (0.0, 0.0, 0.0))
        T_cam_plate[:3, 3] = rng.uniform((-0.15, -0.1, 0.55), (0.15, 0.1, 0.9)) - (
            T_cam_plate[:3, :3] @ centre)
        view = plate_view(T_cam_plate, rng, noise_px)
        off = pose((np.deg2rad(pose_error_deg) * rng.choice([-1, 1]), 0.0, 0.0), (0, 0, 0))
        A.append(T_BASE_CAM @ T_cam_plate @ invert(T_TCP_PLATE))
        B.append(replace(view, T_cam_board=T_cam_plate @ off))
    return A, B


def test_hand_eye_recovers_the_camera_in_the_base() -> None:
    A, B = handeye_data(np.random.default_rng(0), 10, 0.5, 0.0)
    res = hand_eye(A, B, INTR_640)
    dt, dr = errors(res.T, T_BASE_CAM)
    assert dt < 0.01 and dr < 0.001
    assert res.residual_mm < 0.01 and (res.method, res.points) == ("handeye", 10)
    noisy = hand_eye(*handeye_data(np.random.default_rng(1), 12, 0.5, 0.3), INTR_640)
    dt, dr = errors(noisy.T, T_BASE_CAM)
    assert dt < 2.0 and dr < 0.2
    assert 0.1 < noisy.residual_mm < 1.0  # 0.3 px at ~0.7 m is ~0.35 mm at the plate


def test_hand_eye_refines_with_the_corners_of_every_view() -> None:
    """Per-view plate poses off by 3 deg (a small plate's PnP pose near face-on), corners
    exact: the per-pose solve alone is millimetres off, the joint corner refinement is not."""
    A, B = handeye_data(np.random.default_rng(2), 10, 0.5, 0.0, pose_error_deg=3.0)
    dt, dr = errors(hand_eye(A, B, INTR_640).T, T_BASE_CAM)
    assert dt < 0.01 and dr < 0.001


def test_hand_eye_refuses_too_few_or_too_similar_poses() -> None:
    with pytest.raises(CalibrationError, match=">= 8 robot poses"):
        hand_eye(*handeye_data(np.random.default_rng(0), 7, 0.5, 0.0), INTR_640)
    with pytest.raises(CalibrationError, match="differ by at most"):
        hand_eye(*handeye_data(np.random.default_rng(0), 10, 0.02, 0.0), INTR_640)


def test_hand_eye_residual_shows_robot_poses_that_do_not_match() -> None:
    """One robot pose 1 cm off (the arm moved before the image, a wrong TCP reading): that
    pose's residual stands out."""
    A, B = handeye_data(np.random.default_rng(3), 10, 0.5, 0.0)
    A[4] = A[4].copy()
    A[4][:3, 3] += (0.01, 0.0, 0.0)
    res = hand_eye(A, B, INTR_640)
    assert int(np.argmax(res.residuals_mm)) == 4 and res.residuals_mm[4] > 2.0


def render(T_cam_board: FloatArray, intr: CameraIntrinsics) -> np.ndarray:
    ppm = 3000.0
    H = texture_homography(ppm, texture_origin_m(), intr.K, T_cam_board)
    tex = board_texture(DEFAULT_BOARD, ppm)
    return cv2.warpPerspective(tex, H, (intr.width, intr.height), borderValue=110)


def board_views(ego_intrinsics: bool = True) -> tuple[list[RgbdFrame], list[EgocentricImage]]:
    gray = render(T_CAM_BOARD, INTR)
    frame = RgbdFrame(np.repeat(gray[:, :, None], 3, axis=2), np.zeros(gray.shape, np.uint16),
                      0.001, INTR, 0, "test")  # fmt: skip
    ego_intr = CameraIntrinsics(960, 720, 700.0, 700.0, 479.5, 359.5)
    T_head_cam = pose((0.05, 0.0, 0.0), (0.03, -0.02, 0.0))
    images = []
    for i, rpy in enumerate([(0.2, -0.1, 0.1), (-0.3, 0.2, 0.6), (0.1, 0.3, -0.4)]):
        T_hcam_board = pose(rpy, (-0.08, -0.1, 0.5 + 0.05 * i))
        T_track_head = T_TRACK_CAM @ T_CAM_BOARD @ invert(T_hcam_board) @ invert(T_head_cam)
        rgb = np.repeat(render(T_hcam_board, ego_intr)[:, :, None], 3, axis=2)
        images.append(EgocentricImage(i, i, i, encode_jpeg(rgb, 95), T_track_head,
                                      ego_intr if ego_intrinsics else None, T_head_cam))
    return [frame], images


def test_board_method_recovers_the_camera() -> None:
    frames, images = board_views()
    res = board_track_cam(frames, images)
    dt, dr = errors(res.T, T_TRACK_CAM)
    assert dt < 2.0 and dr < 0.2
    assert (res.method, res.points) == ("board", 3)
    assert res.residual_mm < 2.0 and len(res.residuals_mm) == 3 * DEFAULT_BOARD.n_corners


def test_board_method_says_what_is_missing() -> None:
    frames, images = board_views(ego_intrinsics=False)
    with pytest.raises(BoardNotFound, match=r"0 headset image.*use --method touch"):
        board_track_cam(frames, images)
    blank = RgbdFrame(np.full((720, 1280, 3), 128, np.uint8), np.zeros((720, 1280), np.uint16),
                      0.001, INTR, 0, "test")  # fmt: skip
    with pytest.raises(BoardNotFound, match="camera: no board markers seen"):
        board_track_cam([blank], images)


def test_storage_versions_current_and_refusal(tmp_path: Path) -> None:
    routine = TouchRoutine(DETECTION)
    touch_all(routine)
    cal = routine.result().to_file(devices={"headset": "Q3-1"})
    p1 = calibrations.save_calibration(tmp_path, cal)
    p2 = calibrations.save_calibration(tmp_path, cal)
    assert p1 != p2 and p1.exists() and p2.name.endswith("__v0002.json")
    cur = calibrations.current(tmp_path, "track_cam")
    assert cur is not None and cur.version == 2 and cur.path == p2
    np.testing.assert_allclose(cur.T, cal.T, atol=1e-12)
    assert cur.devices == {"headset": "Q3-1"} and cur.board == DEFAULT_BOARD
    assert json.loads(p1.read_text())["created_iso"].startswith("20")
    assert calibrations.current(tmp_path, "track_cam", "other") is None
    assert calibrations.check(cur) == []
    assert "days old" in calibrations.check(cur, cur.created + 40 * 86400)[0]
    bad = replace(cal, residual_mm=20.0)
    with pytest.raises(CalibrationError, match=r"20\.0 mm is above the 15 mm limit: nothing"):
        calibrations.save_calibration(tmp_path, bad)
    assert len(calibrations.list_calibrations(tmp_path)) == 2


def test_storage_skips_foreign_files_and_lists_old_base_sets(tmp_path: Path) -> None:
    save_base(tmp_path, "lab-a", np.eye(4))
    folder = calibrations.folder(tmp_path)
    (folder / "track_cam__camera__v0001.json").write_text("{not json")
    assert calibrations.list_calibrations(tmp_path) == []
    assert calibrations.legacy_base_sets(tmp_path) == ["lab-a"]


def test_storage_validates_fields() -> None:
    with pytest.raises(CalibrationError, match="kind 'cam_track'"):
        calibrations.CalibrationFile("cam_track", np.eye(4), "touch")
    with pytest.raises(CalibrationError, match="not a rotation"):
        calibrations.CalibrationFile("track_cam", np.diag([2.0, 1, 1, 1]), "touch")
