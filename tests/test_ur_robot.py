"""URRobot (control process + ur_rtde) against the fake UR controller on loopback."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from core.robot import Q_HOME, Q_MAX
from hal.errors import DeviceConnectionError, ProtectiveStopError
from hal.types import RobotMode, SafetyMode
from hal.ur import FakeURProcess, URConfig, URRobot
from tests.polling import wait_until

pytestmark = pytest.mark.ur


@pytest.fixture(scope="module")
def fake() -> Iterator[FakeURProcess]:
    with FakeURProcess("127.0.0.31") as controller:
        yield controller


@pytest.fixture
def robot(fake: FakeURProcess) -> Iterator[URRobot]:
    with URRobot(URConfig(host=fake.host, max_step_rad=0.05)) as arm:
        yield arm


def test_connect_reads_the_state_stream(robot: URRobot, fake: FakeURProcess) -> None:
    state = robot.read_state()
    np.testing.assert_allclose(state.q, fake.q(), atol=1e-6)
    assert state.robot_mode is RobotMode.RUNNING
    assert state.safety_mode is SafetyMode.NORMAL
    assert state.T_base_tcp.shape == (4, 4)
    np.testing.assert_allclose(state.T_base_tcp[3], [0, 0, 0, 1])
    assert wait_until(lambda: robot.read_state().t_ns > state.t_ns)


def test_move_j_reaches_the_clipped_target(robot: URRobot, fake: FakeURProcess) -> None:
    wanted = np.array(Q_HOME) + np.array([0.3, 0.1, -0.1, 0.0, 0.0, 0.2])
    sent = robot.move_j(wanted, speed=1.0, acceleration=1.4)
    np.testing.assert_allclose(sent, wanted)
    np.testing.assert_allclose(fake.q(), wanted, atol=1e-6)
    # the receive interface's newest packet may be a cycle older than the end of the move
    assert wait_until(lambda: np.allclose(robot.read_state().q, wanted, atol=1e-6))
    beyond = wanted.copy()
    beyond[2] = 10.0
    sent = robot.move_j(beyond)
    assert sent[2] == pytest.approx(Q_MAX[2])
    np.testing.assert_allclose(fake.q(), sent, atol=1e-6)
    robot.move_j(Q_HOME)


def test_servo_j_stream_is_clipped_and_followed(robot: URRobot, fake: FakeURProcess) -> None:
    q0 = robot.read_state().q
    jump = q0 + np.array([0.5, 0, 0, 0, 0, 0])
    sent = robot.servo_j(jump)
    np.testing.assert_allclose(sent, q0 + np.array([0.05, 0, 0, 0, 0, 0]))
    target = sent
    for _ in range(20):  # a 25 Hz stream of small steps
        target = robot.servo_j(target + np.array([0.0, 0.01, 0.0, 0.0, 0.0, -0.01]))
        time.sleep(0.04)
    assert wait_until(lambda: np.allclose(robot.read_state().q, target, atol=1e-5))
    np.testing.assert_allclose(fake.q(), target, atol=1e-5)
    robot.stop()
    q_stopped = robot.read_state().q
    time.sleep(0.05)
    np.testing.assert_allclose(robot.read_state().q, q_stopped, atol=1e-6)


def test_gripper_drives_the_standard_digital_output(robot: URRobot, fake: FakeURProcess) -> None:
    assert robot.close_gripper() == 0.0
    assert fake.digital_output(0)
    assert wait_until(lambda: robot.read_state().gripper == 0.0)
    assert robot.read_state().gripper_command == 0.0  # a digital output: reading = command
    assert robot.set_gripper(0.7) == 1.0
    assert not fake.digital_output(0)
    assert wait_until(lambda: robot.read_state().gripper == 1.0)


def test_protective_stop_is_typed_and_recoverable(robot: URRobot, fake: FakeURProcess) -> None:
    fake.trigger_protective_stop()
    assert wait_until(lambda: robot.read_state().safety_mode is SafetyMode.PROTECTIVE_STOP)
    q = robot.read_state().q
    with pytest.raises(ProtectiveStopError, match="recover"):
        robot.servo_j(q + 0.01)
    with pytest.raises(ProtectiveStopError):
        robot.move_j(q + 0.1)
    robot.recover()
    assert robot.read_state().safety_mode is SafetyMode.NORMAL
    np.testing.assert_allclose(robot.move_j(q + 0.05), q + 0.05)


def test_protective_stop_during_move_j_raises(robot: URRobot, fake: FakeURProcess) -> None:
    q0 = robot.read_state().q
    timer = threading.Timer(0.3, fake.trigger_protective_stop)
    timer.start()
    try:
        with pytest.raises(ProtectiveStopError):
            robot.move_j(q0 + np.array([1.5, 0, 0, 0, 0, 0]), speed=0.5)  # ~3 s move
    finally:
        timer.join()
    assert robot.read_state().safety_mode is SafetyMode.PROTECTIVE_STOP
    assert 0.0 < fake.q()[0] - q0[0] < 1.5  # stopped part way
    robot.recover()
    robot.move_j(Q_HOME)


def test_emergency_stop_is_typed(fake: FakeURProcess) -> None:
    with FakeURProcess("127.0.0.32") as estop_fake, URRobot(URConfig(host=estop_fake.host)) as arm:
        estop_fake.trigger_emergency_stop()
        assert wait_until(lambda: arm.read_state().safety_mode is SafetyMode.EMERGENCY_STOP)
        with pytest.raises(ProtectiveStopError, match="emergency stop"):
            arm.move_j(Q_HOME)


def test_disconnect_and_reconnect(fake: FakeURProcess) -> None:
    arm = URRobot(URConfig(host=fake.host))
    arm.connect()
    arm.disconnect()
    assert not arm.is_connected
    with pytest.raises(DeviceConnectionError):
        arm.read_state()
    arm.connect()
    np.testing.assert_allclose(arm.read_state().q, fake.q(), atol=1e-6)
    fake.drop_connections()  # a pulled cable: the control process reports it and ends

    def link_lost() -> bool:
        try:
            arm.read_state()
        except DeviceConnectionError as exc:
            assert "lost" in str(exc) and "reconnect()" in str(exc)
            return True
        return False

    assert wait_until(link_lost)
    arm.reconnect()
    assert arm.read_state().robot_mode is RobotMode.RUNNING
    np.testing.assert_allclose(arm.servo_j(arm.read_state().q), fake.q(), atol=1e-6)
    arm.disconnect()
