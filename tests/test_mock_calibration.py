"""The mock world's side of calibration (issue 15): hidden truth, the board in both views, hand
tracking noise, the scripted touch routine, the freedrive routine and the gripper plate."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from core.board import (
    DEFAULT_BOARD,
    FINGERTIP_RADIUS_M,
    GRIPPER_PLATE,
    BoardNotFound,
    detect_board,
    detect_plate,
    touch_points,
)
from core.kinematics import fk
from hal.errors import ConfigError
from hal.factory import Devices
from hal.mock.calibration import (
    board_footprint,
    board_points_world,
    handeye_poses,
    pointer_tip_world,
)
from hal.mock.hand import hand_joints_world
from hal.mock.headset import MockHeadset
from hal.mock.robot import MockRobot
from hal.mock.world import MockWorld, WorldConfig
from hal.types import INDEX_TIP, HeadsetSample
from sessions.live import LiveConfig, LiveSession

NOISE_FREE: dict[str, Any] = {"depth_noise": False, "hand_noise_mm": 0.0}


def pose_error(T: np.ndarray, G: np.ndarray) -> tuple[float, float]:
    """(translation [mm], rotation [deg]) between two poses."""
    R = T[:3, :3].T @ G[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    return float(np.linalg.norm(T[:3, 3] - G[:3, 3]) * 1000), float(angle)


def board_touch_points_world(world: MockWorld) -> np.ndarray:
    pts = np.array([p.p_board for p in touch_points(DEFAULT_BOARD)])
    return board_points_world(world.truth().T_world_board, pts)


def test_hidden_calibration_reaches_no_session(tmp_path):
    hidden = MockWorld(WorldConfig(reveal_calibration=False))
    shown = MockWorld(WorldConfig())
    assert hidden.revealed is None
    assert shown.revealed is not None
    np.testing.assert_allclose(shown.revealed.T_world_cam, shown.truth().T_world_cam)
    # the truth is still there for the CLI's report, and the mock renders with it
    np.testing.assert_allclose(hidden.truth().T_world_cam, shown.truth().T_world_cam)
    session = LiveSession(Devices(MockHeadset(world=hidden), world=hidden),
                          LiveConfig(data_dir=str(tmp_path)))  # fmt: skip
    assert session.world is not None and session.world.revealed is None
    assert session.T_world_cam is None


def test_world_config_validates_the_calibration_options():
    with pytest.raises(ConfigError, match="hand_noise_mm"):
        WorldConfig(hand_noise_mm=-1.0)
    with pytest.raises(ConfigError, match="reveal_calibration"):
        WorldConfig.from_dict({"reveal_calibration": "no"})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_board_is_detected_in_the_external_camera_at_its_true_pose(seed):
    world = MockWorld(WorldConfig(seed=seed, **NOISE_FREE))
    frame = world.render_external()
    det = detect_board(frame.color, frame.intrinsics, DEFAULT_BOARD)
    truth = world.truth()
    dt_mm, dr_deg = pose_error(det.T_cam_board, np.linalg.inv(truth.T_world_cam)
                               @ truth.T_world_board)  # fmt: skip
    assert det.n_corners >= DEFAULT_BOARD.n_corners - 2  # the whole board in view
    assert dt_mm < 2.0 and dr_deg < 0.2


@pytest.mark.parametrize("seed", [0, 3])
def test_board_is_detected_in_a_headset_image_when_the_operator_looks_at_it(seed):
    world = MockWorld(WorldConfig(seed=seed, **NOISE_FREE))
    truth = world.truth()
    centre = board_points_world(truth.T_world_board, np.array([[0.075, 0.105, 0.0]]))[0]
    world.operator.begin_look_routine([centre], dwell_s=1.0)
    world.step(1.2)
    img = world.render_egocentric(quality=95)
    assert img.intrinsics is not None and img.T_head_cam is not None and img.T_head is not None
    bgr = cv2.imdecode(np.frombuffer(img.jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert bgr is not None
    det = detect_board(np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), np.uint8),
                       img.intrinsics, DEFAULT_BOARD)  # fmt: skip
    dt_mm, dr_deg = pose_error(img.T_head @ img.T_head_cam @ det.T_cam_board,
                               truth.T_world_board)  # fmt: skip
    assert dt_mm < 2.0 and dr_deg < 0.2


def test_the_hand_occludes_the_board():
    world = MockWorld(WorldConfig(**NOISE_FREE))
    pts = board_touch_points_world(world)
    full = world.render_external().color
    world.operator.begin_touch_routine(pts[:1])
    world.step(2.6)  # on the first ring, settling
    covered = world.render_external().color
    assert np.abs(full.astype(int) - covered.astype(int)).sum(axis=2).astype(bool).sum() > 200


def run_touch_routine(world: MockWorld, pts: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Step through the routine; for each trigger rising edge: (mean reported index tip of the
    last 5 samples, true index tip) [m]."""
    world.operator.begin_touch_routine(pts)
    samples: list[HeadsetSample] = []
    touches = []
    prev = world.headset_sample()
    for _ in range(int(60 / 0.01)):
        world.step(0.01)
        s = world.headset_sample()
        if s.seq == prev.seq:
            continue
        samples.append(s)
        if s.controller.trigger > 0.5 >= prev.controller.trigger:
            assert s.hand_joints is not None
            tips = np.array([x.hand_joints[INDEX_TIP] for x in samples[-5:]])  # type: ignore[index]
            op = world.operator
            touches.append((tips.mean(axis=0), hand_joints_world(op.T_world_wrist,
                                                                   op.aperture)[INDEX_TIP]))
        prev = s
        if not world.operator.routine_active:
            break
    assert not world.operator.routine_active
    return touches


def test_touch_routine_presses_once_per_point_with_the_tip_on_it():
    world = MockWorld(WorldConfig(**NOISE_FREE))
    pts = board_touch_points_world(world)
    touches = run_touch_routine(world, pts)
    assert len(touches) == len(pts)
    for (reported, true), p in zip(touches, pts, strict=True):
        want = p + np.array([0.0, 0.0, FINGERTIP_RADIUS_M])  # the board lies face up: its -z is up
        assert np.linalg.norm(reported - want) < 0.0015  # tremor only
        np.testing.assert_allclose(reported, true, atol=0.001)


def test_touch_routine_with_tracking_noise_reports_noisy_but_close_tips():
    world = MockWorld(WorldConfig(hand_noise_mm=3.0, depth_noise=False))
    pts = board_touch_points_world(world)
    touches = run_touch_routine(world, pts)
    assert len(touches) == len(pts)
    errors = [np.linalg.norm(rep - p - np.array([0.0, 0.0, FINGERTIP_RADIUS_M]))
              for (rep, _), p in zip(touches, pts, strict=True)]  # fmt: skip
    assert max(errors) < 0.012 and max(errors) > 0.0003


def test_after_the_touch_routine_the_operator_does_the_task():
    world = MockWorld(WorldConfig(**NOISE_FREE))
    run_touch_routine(world, board_touch_points_world(world)[:2])
    pressed_y = False
    for _ in range(300):
        world.step(0.01)
        pressed_y |= world.headset_sample().controller.y
    assert pressed_y  # the take starts: Y is pressed to record


def test_hand_noise_is_what_the_headset_reports_not_the_true_hand():
    errs = []
    world = MockWorld(WorldConfig(hand_noise_mm=3.0))
    for _ in range(400):
        world.step(1 / 72)
        s = world.headset_sample()
        op = world.operator
        assert s.hand_joints is not None
        errs.append(s.hand_joints - hand_joints_world(op.T_world_wrist, op.aperture))
    rms_mm = float(np.sqrt(np.mean(np.sum(np.concatenate(errs) ** 2, axis=1)))) * 1000
    assert 1.5 < rms_mm < 5.0
    exact = MockWorld(WorldConfig(hand_noise_mm=0.0))
    exact.step(0.5)
    op = exact.operator
    reported = exact.headset_sample().hand_joints
    assert reported is not None
    assert np.array_equal(reported, hand_joints_world(op.T_world_wrist, op.aperture))


def test_freedrive_puts_the_pointer_on_each_point_and_confirms_it_once():
    world = MockWorld(WorldConfig(mode="robot", **NOISE_FREE))
    robot = MockRobot(world=world)
    robot.connect()
    pts = board_touch_points_world(world)
    world.freedrive.begin(pts, robot.read_state().q)
    seen = []
    for _ in range(int(60 / 0.02)):
        world.step(0.02)
        i = world.freedrive.take_confirmation()
        if i is not None:
            seen.append(i)
            tip = pointer_tip_world(world.truth().T_world_base, robot.read_state().q)
            assert np.linalg.norm(tip - pts[i]) < 1e-4
        if not world.freedrive.active:
            break
    assert seen == list(range(len(pts)))
    assert world.robot_sim.contact is None  # it touched the sheet, never pushed into the table


def test_gripper_plate_is_seen_at_every_handeye_pose():
    """At the RealSense's default 640x480 the plate's corners are found at all 10 poses, where
    the truth projects them to a fraction of a pixel (chessboard saddle points), and the poses'
    rotations are spread."""
    world = MockWorld(WorldConfig(mode="robot", **NOISE_FREE))
    robot = MockRobot(world=world)
    robot.connect()
    truth = world.truth()
    qs = handeye_poses(truth.T_world_base, truth.T_world_cam, n=10)
    assert len(qs) == 10
    rotations = []
    for q in qs:
        robot.move_j(q, speed=2.0)
        assert world.robot_sim.contact is None
        frame = world.render_external()
        assert frame.color.shape[:2] == (480, 640)
        det = detect_plate(frame.color, frame.intrinsics, GRIPPER_PLATE)
        assert det.n_corners == GRIPPER_PLATE.n_corners
        T_cam_plate = (np.linalg.inv(truth.T_world_cam) @ truth.T_world_base
                       @ fk(robot.read_state().q) @ truth.T_tool0_plate)  # fmt: skip
        cam_pts = det.object_points @ T_cam_plate[:3, :3].T + T_cam_plate[:3, 3]
        uv = (frame.intrinsics.K @ cam_pts.T).T
        uv = uv[:, :2] / uv[:, 2:]
        assert np.abs(det.image_points - uv).max() < 0.5
        rotations.append(T_cam_plate[:3, :3])
    # distinct orientations: every pair differs by more than 5 deg
    for i in range(len(rotations)):
        for j in range(i + 1, len(rotations)):
            c = (np.trace(rotations[i].T @ rotations[j]) - 1) / 2
            assert np.degrees(np.arccos(np.clip(c, -1, 1))) > 5.0


def test_gripper_plate_ids_are_not_the_boards():
    """The table board and the gripper plate share a dictionary: neither is taken for the
    other (the board's markers alone are no plate, and the reverse)."""
    world = MockWorld(WorldConfig(mode="robot", **NOISE_FREE))
    frame = world.render_external()  # the arm at home: its plate faces away
    with pytest.raises(BoardNotFound, match="no gripper plate markers seen"):
        detect_plate(frame.color, frame.intrinsics, GRIPPER_PLATE)
    assert detect_board(frame.color, frame.intrinsics, DEFAULT_BOARD).n_corners >= 20


def test_clutter_keeps_off_the_board():
    for seed in range(10):
        world = MockWorld(WorldConfig(seed=seed, clutter=12))
        lo, hi = board_footprint(world.truth().T_world_board, DEFAULT_BOARD)
        for c in world.clutter:
            xy = c.T_world[:2, 3]
            reach = 0.5 * float(np.hypot(c.size[0], c.size[1]))  # the box's half diagonal
            assert not (np.all(xy > lo - reach) and np.all(xy < hi + reach)), (seed, xy)
