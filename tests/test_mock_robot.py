"""Mock UR3e: speed/acceleration limits, protective stop on the table, grasp/release, tipping."""

from __future__ import annotations

import numpy as np
import pytest

from core.ik import ik_solutions
from core.robot import DEFAULT_TCP, Q_HOME, QD_MAX, QDD_MAX
from hal.errors import DeviceConnectionError, ProtectiveStopError
from hal.mock.geometry import inv, pose
from hal.mock.objects import grasp_offsets
from hal.mock.robot import MockRobot
from hal.mock.world import MockWorld, WorldConfig


@pytest.fixture
def robot():
    world = MockWorld(WorldConfig(mode="robot", depth_noise=False))
    with MockRobot(world=world) as r:
        yield r


def _q_for(world: MockWorld, T_world_tcp: np.ndarray, ref: np.ndarray) -> np.ndarray:
    sols = ik_solutions(inv(world.T_world_base) @ T_world_tcp, DEFAULT_TCP, q_ref=ref)
    assert len(sols), "test target must be reachable"
    return sols[int(np.argmin(np.abs(sols - ref).max(axis=1)))]


def test_servo_respects_speed_and_acceleration(robot):
    world = robot.world
    target = Q_HOME + np.array([1.5, -0.5, 0.8, 1.0, -1.2, 2.0])
    q_prev, qd_prev = world.robot_sim.q.copy(), np.zeros(6)
    dt = 0.004
    for _ in range(300):
        sent = robot.servo_j(target)
        assert np.all(np.abs(sent - world.robot_sim.q) <= np.pi * robot.config.servo_dt_s + 1e-9)
        world.step(dt)
        qd = (world.robot_sim.q - q_prev) / dt
        assert np.all(np.abs(qd) <= QD_MAX * (1 + 1e-9))
        assert np.all(np.abs(qd - qd_prev) <= QDD_MAX * dt * (1 + 1e-6) + 1e-9)
        q_prev, qd_prev = world.robot_sim.q.copy(), qd
    assert np.allclose(world.robot_sim.q, target, atol=1e-3)


def test_move_j_blocks_until_there(robot):
    target = Q_HOME + 0.3
    sent = robot.move_j(target, speed=0.5, acceleration=1.0)
    assert np.allclose(sent, target)
    assert np.allclose(robot.read_state().q, target, atol=1e-3)


def test_protective_stop_on_table(robot):
    world = robot.world
    below = pose(np.diag([1.0, -1.0, -1.0]), (-0.05, -0.05, -0.03))
    q = _q_for(world, below, world.robot_sim.q)
    with pytest.raises(ProtectiveStopError, match="table"):
        robot.move_j(q, speed=1.0, acceleration=2.0)
    assert robot.read_state().protective_stop
    with pytest.raises(ProtectiveStopError):
        robot.servo_j(q)
    robot.unlock_protective_stop()
    assert not robot.read_state().protective_stop


def test_disconnect_fault(robot):
    robot.inject_fault("disconnect")
    with pytest.raises(DeviceConnectionError):
        robot.read_state()
    with pytest.raises(ValueError, match="valid choices: disconnect"):
        robot.inject_fault("explode")
    with pytest.raises(DeviceConnectionError):
        robot.connect()
    robot.clear_faults()
    robot.connect()
    assert robot.read_state().q.shape == (6,)


def _pick(robot: MockRobot, lift: float, place_xy, release_dz: float, tilt: float = 0.0):
    """Grasp the block from above, move it to place_xy and let go release_dz above the table."""
    world = robot.world
    block = world.object_pose("block")
    G = next(g for g in grasp_offsets(world.objects[0].shape))
    T_grasp = block @ G
    q = world.robot_sim.q.copy()
    robot.open_gripper()
    for dz in (0.10, 0.0):
        T = T_grasp.copy()
        T[2, 3] += dz
        q = _q_for(world, T, q)
        robot.move_j(q, 1.0, 3.0)
    robot.close_gripper()
    world.step(0.6)
    assert robot.read_state().gripper_object == "block"
    assert robot.read_state().gripper == pytest.approx(0.045 / 0.085, abs=0.02)
    T = T_grasp.copy()
    T[2, 3] += lift
    q = _q_for(world, T, q)
    robot.move_j(q, 1.0, 3.0)
    from hal.mock.geometry import rot_x

    T_place = pose(
        T_grasp[:3, :3] @ rot_x(tilt), (place_xy[0], place_xy[1], T_grasp[2, 3] + release_dz)
    )
    q = _q_for(world, T_place, q)
    robot.move_j(q, 1.0, 3.0)
    robot.open_gripper()
    world.step(1.0)
    assert robot.read_state().gripper_object is None


def test_grasp_and_place_upright_succeeds(robot):
    _pick(robot, lift=0.1, place_xy=(-0.08, -0.18), release_dz=0.004)
    assert robot.world.success()


def test_dropped_from_high_tips_over(robot):
    _pick(robot, lift=0.15, place_xy=(-0.08, -0.18), release_dz=0.12)
    R = robot.world.object_pose("block")[:3, :3]
    assert R[2, 2] < 0.5  # lying on its side
    assert not robot.world.success()


def test_released_tilted_tips_over(robot):
    _pick(robot, lift=0.1, place_xy=(-0.08, -0.18), release_dz=0.03, tilt=0.6)
    assert not robot.world.success()


def test_move_j_in_realtime_mode_waits_for_the_world_thread():
    world = MockWorld(WorldConfig(mode="robot", realtime=True))
    world.start()
    try:
        with MockRobot(world=world) as robot:
            target = Q_HOME + 0.2
            robot.move_j(target, speed=2.0, acceleration=8.0)
            assert np.allclose(robot.read_state().q, target, atol=1e-3)
    finally:
        world.stop()


def _over_block(robot: MockRobot, dz: float, q: np.ndarray) -> np.ndarray:
    world = robot.world
    T = world.object_pose("block") @ grasp_offsets(world.objects[0].shape)[0]
    T[2, 3] += dz
    q = _q_for(world, T, q)
    robot.move_j(q, 1.0, 3.0)
    return q


def test_a_closed_gripper_running_into_an_object_does_not_pick_it_up(robot):
    q = _over_block(robot, 0.10, robot.world.robot_sim.q.copy())
    robot.close_gripper()
    robot.world.step(0.6)  # fully closed over nothing
    _over_block(robot, 0.0, q)  # now down into the grasp pose, closed
    robot.world.step(0.3)
    assert robot.read_state().gripper_object is None
    robot.open_gripper()
    robot.world.step(0.6)
    robot.close_gripper()  # closing around it grasps
    robot.world.step(0.6)
    state = robot.read_state()
    assert state.gripper_object == "block"
    # the fingers stopped at the block's width; the state still says a close was commanded
    assert state.gripper > 0.5 and state.gripper_command == 0.0


def test_a_held_object_is_never_pushed_below_the_table_top(robot):
    q = _over_block(robot, 0.10, robot.world.robot_sim.q.copy())
    q = _over_block(robot, 0.0, q)
    robot.close_gripper()
    robot.world.step(0.6)
    assert robot.read_state().gripper_object == "block"
    # press down 1.5 cm (the fingers stay above the table: no protective stop)
    _over_block(robot, -0.015, q)
    assert robot.read_state().gripper_object == "block"
    assert robot.world.object_pose("block")[2, 3] >= 0.0
    assert not robot.read_state().protective_stop
