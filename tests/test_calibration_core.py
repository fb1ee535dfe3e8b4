"""core.board (print, detect) and core.rigid_fit, against synthetic images and known poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.board import (
    DEFAULT_BOARD,
    FINGERTIP_RADIUS_M,
    GRIPPER_PLATE,
    BoardNotFound,
    board_texture,
    detect_board,
    detect_plate,
    plate_origin_m,
    plate_texture,
    texture_homography,
    texture_origin_m,
    touch_points,
)
from core.frames import rpy_to_matrix
from core.poses import FloatArray, rotation_angle
from core.rigid_fit import CalibrationError, fit_rigid
from hal.types import CameraIntrinsics

INTR = CameraIntrinsics(1280, 720, 900.0, 900.0, 639.5, 359.5)
PPM = 3000.0


def board_pose(roll: float, pitch: float, yaw: float, dist_m: float = 0.6) -> FloatArray:
    """Board centred in front of the camera at dist_m, tilted by roll/pitch/yaw [rad]."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(roll, pitch, yaw)
    centre = np.array([DEFAULT_BOARD.squares_x, DEFAULT_BOARD.squares_y, 0.0]) * 0.5
    T[:3, 3] = -T[:3, :3] @ (centre * DEFAULT_BOARD.square_m) + (0.02, 0.01, dist_m)
    return T


def render(T_cam_board: FloatArray, texture: np.ndarray | None = None) -> np.ndarray:
    tex = board_texture(DEFAULT_BOARD, PPM) if texture is None else texture
    H = texture_homography(PPM, texture_origin_m(DEFAULT_BOARD), INTR.K, T_cam_board)
    return cv2.warpPerspective(tex, H, (INTR.width, INTR.height), borderValue=110)


def errors(T: FloatArray, T_true: FloatArray) -> tuple[float, float]:
    """Translation error [mm] and rotation error [deg]."""
    dt = float(np.linalg.norm(T[:3, 3] - T_true[:3, 3])) * 1000
    return dt, float(np.degrees(rotation_angle(T[:3, :3], T_true[:3, :3])))


POSES = [(0.0, 0.0, 0.0), (0.3, 0.2, 0.4), (-0.5, 0.1, 2.0), (0.7, -0.3, 3.0)]


@pytest.mark.parametrize("rpy", POSES)
def test_detect_board_recovers_a_known_pose(rpy: tuple[float, float, float]) -> None:
    T_true = board_pose(*rpy)
    det = detect_board(render(T_true), INTR)
    dt, dr = errors(det.T_cam_board, T_true)
    assert dt < 2.0 and dr < 0.2, (dt, dr)
    assert det.n_corners == DEFAULT_BOARD.n_corners
    assert det.reprojection_rms_px < 0.5


def test_detect_board_takes_rgb_images() -> None:
    T_true = board_pose(0.2, -0.1, 0.3)
    rgb = np.repeat(render(T_true)[:, :, None], 3, axis=2)
    assert errors(detect_board(rgb, INTR).T_cam_board, T_true)[0] < 2.0


def test_board_point_frame_matches_the_texture_convention() -> None:
    """A touch ring's centre projects onto the dark dot drawn at that ring in the rendered image:
    the texture, the board frame and touch_points agree."""
    T = board_pose(0.0, 0.0, 0.0, 0.4)
    img = render(T)
    for p in touch_points(DEFAULT_BOARD):
        uvw = INTR.K @ (T[:3, :3] @ p.p_board + T[:3, 3])
        u, v = (uvw[:2] / uvw[2]).round().astype(int)
        assert img[v, u] < 60, f"{p.label}: no dot at its projection ({u}, {v})"


def test_a_boardless_image_is_refused_with_a_reason() -> None:
    with pytest.raises(BoardNotFound, match="no board markers seen"):
        detect_board(np.full((INTR.height, INTR.width), 128, np.uint8), INTR)


def test_a_half_occluded_board_is_refused_with_a_reason() -> None:
    T = board_pose(0.1, 0.1, 0.2)
    img = render(T)
    centre = np.array([DEFAULT_BOARD.squares_x, DEFAULT_BOARD.squares_y, 0.0]) * 0.5 * 0.03
    uvw = INTR.K @ (T[:3, :3] @ centre + T[:3, 3])
    img[: int(uvw[1] / uvw[2])] = 90  # something covers the top half of the board
    with pytest.raises(BoardNotFound, match=r"only \d+ of 24 board corners seen.*partly hidden"):
        detect_board(img, INTR)


def test_board_texture_scale_and_size() -> None:
    tex = board_texture(DEFAULT_BOARD, 4000.0)
    w_m, h_m = DEFAULT_BOARD.size_m
    assert tex.shape == (round(h_m * 4000), round(w_m * 4000))
    assert w_m <= 0.210 and h_m <= 0.297  # fits A4
    # the first square (black) starts exactly margin_m in: pixel centres left of it are white
    m = round(DEFAULT_BOARD.margin_m * 4000)
    row = m + 20
    assert tex[row, m - 2] > 200 and tex[row, m + 2] < 50


def test_touch_points_are_numbered_in_the_margin_and_not_collinear() -> None:
    pts = touch_points(DEFAULT_BOARD)
    assert [p.name for p in pts] == ["1", "2", "3", "4", "5"]
    assert len({p.label for p in pts}) == len(pts)
    P = np.array([p.p_board for p in pts])
    assert np.all(P[:, 2] == 0.0)
    w = DEFAULT_BOARD.squares_x * DEFAULT_BOARD.square_m
    h = DEFAULT_BOARD.squares_y * DEFAULT_BOARD.square_m
    outside = (P[:, 0] < 0) | (P[:, 0] > w) | (P[:, 1] < 0) | (P[:, 1] > h)
    assert outside.all()
    assert np.linalg.svd(P - P.mean(axis=0), compute_uv=False)[1] > 0.05
    assert 0.005 < FINGERTIP_RADIUS_M < 0.012


def test_detect_plate_recovers_a_known_pose() -> None:
    tex = plate_texture(GRIPPER_PLATE, PPM)
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(0.3, 0.2, 0.5)
    T[:3, 3] = (0.05, 0.02, 0.5)
    H = texture_homography(PPM, plate_origin_m(GRIPPER_PLATE), INTR.K, T)
    img = cv2.warpPerspective(tex, H, (INTR.width, INTR.height), borderValue=110)
    det = detect_plate(np.asarray(img, np.uint8), INTR)
    assert det.n_corners == GRIPPER_PLATE.n_corners == 6
    np.testing.assert_allclose(det.object_points, GRIPPER_PLATE.corners_m)
    dt, dr = errors(det.T_cam_board, T)
    assert dt < 2.0 and dr < 1.0
    with pytest.raises(BoardNotFound, match="no gripper plate markers seen"):
        detect_plate(render(board_pose(0, 0, 0)), INTR)


def random_pose(rng: np.random.Generator) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(*rng.uniform(-np.pi, np.pi, 3))
    T[:3, 3] = rng.uniform(-1, 1, 3)
    return T


def test_fit_rigid_is_exact_on_noise_free_points() -> None:
    rng = np.random.default_rng(0)
    T = random_pose(rng)
    src = rng.uniform(-0.2, 0.2, (6, 3))
    fit = fit_rigid(src, src @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_allclose(fit.T_dst_src, T, atol=1e-12)
    assert fit.rms_m < 1e-12


def test_fit_rigid_is_exact_on_coplanar_points() -> None:
    T = random_pose(np.random.default_rng(1))
    src = np.array([p.p_board for p in touch_points(DEFAULT_BOARD)])
    fit = fit_rigid(src, src @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_allclose(fit.T_dst_src, T, atol=1e-12)


def test_fit_rigid_residuals_follow_the_noise() -> None:
    rng = np.random.default_rng(2)
    sigma = 0.003
    rms = []
    for _ in range(50):
        T = random_pose(rng)
        src = rng.uniform(-0.15, 0.15, (8, 3))
        dst = src @ T[:3, :3].T + T[:3, 3] + rng.normal(0, sigma, src.shape)
        fit = fit_rigid(src, dst)
        assert np.isclose(fit.rms_m, np.sqrt(np.mean(fit.residuals_m**2)))
        rms.append(fit.rms_m)
    # 3D noise of sigma per axis: E||e||^2 = 3 sigma^2, less the 6 dof the fit absorbs of 24
    expected = sigma * np.sqrt(3 * (8 * 3 - 6) / (8 * 3))
    assert 0.85 * expected < np.mean(rms) < 1.15 * expected


@pytest.mark.parametrize(
    ("src", "match"),
    [
        (np.zeros((3, 3)) + np.arange(3)[:, None], "3 point.*at least 4"),
        (np.outer(np.arange(5), (1.0, 2.0, 0.5)) * 0.05, "on one line"),
        (np.ones((5, 3)), "coincident"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 1]], float), r"\[3\].*not finite"),
        (np.zeros((4, 2)), r"shape \(N, 3\)"),
    ],
)
def test_fit_rigid_refuses_bad_input(src: np.ndarray, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        fit_rigid(src, np.zeros_like(src))


def test_fit_rigid_refuses_unpaired_points() -> None:
    with pytest.raises(CalibrationError, match="pair up"):
        fit_rigid(np.eye(4, 3), np.eye(5, 3))
