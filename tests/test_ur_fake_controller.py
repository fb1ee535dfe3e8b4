"""The real ur_rtde clients against the fake UR controller (in a child process) on loopback.

ur_rtde's ports are fixed, so every fake here binds its own 127.0.0.x address.
"""

from __future__ import annotations

from collections.abc import Iterator

import dashboard_client  # a missing ur_rtde fails this module loudly; it never skips
import numpy as np
import pytest
import rtde_control
import rtde_receive

from core.robot import Q_HOME
from hal.ur import FakeURProcess
from tests.polling import wait_until

pytestmark = pytest.mark.ur

HOST = "127.0.0.21"


@pytest.fixture(scope="module")
def fake() -> Iterator[FakeURProcess]:
    with FakeURProcess(HOST) as controller:
        yield controller


@pytest.fixture(scope="module")
def receive(fake: FakeURProcess) -> Iterator[object]:
    r = rtde_receive.RTDEReceiveInterface(HOST, 125.0)
    yield r
    r.disconnect()


def test_receive_streams_the_state(receive: object, fake: FakeURProcess) -> None:
    np.testing.assert_allclose(receive.getActualQ(), Q_HOME, atol=1e-9)
    t0 = receive.getTimestamp()
    assert wait_until(lambda: receive.getTimestamp() > t0)
    assert receive.getSafetyMode() == 1
    assert receive.getRobotMode() == 7
    pose = np.array(receive.getActualTCPPose())
    assert pose.shape == (6,) and 0.1 < np.linalg.norm(pose[:3]) < 0.6


def test_control_script_handshake_move_servo_stop(receive: object, fake: FakeURProcess) -> None:
    control = rtde_control.RTDEControlInterface(HOST, 125.0)
    try:
        assert control.isProgramRunning()
        target = np.array(receive.getActualQ()) + np.array([0.2, -0.1, 0.1, 0.0, 0.05, -0.05])
        assert control.moveJ(target.tolist(), 1.0, 1.4)
        assert wait_until(lambda: np.allclose(receive.getActualQ(), target, atol=1e-6))
        q = target.copy()
        for _ in range(25):
            t_cycle = control.initPeriod()
            q[0] += 0.004
            control.servoJ(q.tolist(), 0.0, 0.0, 0.008, 0.1, 300)
            control.waitPeriod(t_cycle)
        assert wait_until(lambda: np.allclose(receive.getActualQ(), q, atol=1e-6))
        np.testing.assert_allclose(fake.q(), q, atol=1e-6)
        assert control.servoStop()
        control.stopJ(2.0)
    finally:
        control.stopScript()
        control.disconnect()
    assert wait_until(lambda: not receive.isConnected() or receive.getRobotStatus() & 2 == 0)


def test_protective_stop_refuses_motion_until_unlocked() -> None:
    host = "127.0.0.22"
    with FakeURProcess(host) as fake:
        receive = rtde_receive.RTDEReceiveInterface(host, 125.0)
        control = rtde_control.RTDEControlInterface(host, 125.0)
        dashboard = dashboard_client.DashboardClient(host)
        dashboard.connect()
        try:
            fake.trigger_protective_stop()
            assert wait_until(receive.isProtectiveStopped)
            assert receive.getSafetyMode() == 3
            assert not control.moveJ((np.array(Q_HOME) + 0.1).tolist(), 1.0, 1.4)
            np.testing.assert_allclose(fake.q(), Q_HOME, atol=1e-9)
            assert "PROTECTIVE_STOP" in dashboard.safetystatus()
            dashboard.unlockProtectiveStop()
            assert wait_until(lambda: receive.getSafetyMode() == 1)
            assert control.reuploadScript()
            assert wait_until(control.isProgramRunning)
            assert control.moveJ((np.array(Q_HOME) + 0.1).tolist(), 1.0, 1.4)
            fake.trigger_emergency_stop()
            assert wait_until(receive.isEmergencyStopped)
        finally:
            dashboard.disconnect()
            control.disconnect()
            receive.disconnect()


def test_dropped_connection_is_seen_and_reconnected(fake: FakeURProcess) -> None:
    receive = rtde_receive.RTDEReceiveInterface(HOST, 125.0)
    fake.drop_connections()
    assert wait_until(lambda: not receive.isConnected())
    assert receive.reconnect()
    assert receive.isConnected()
    np.testing.assert_allclose(receive.getActualQ(), fake.q(), atol=1e-6)
    receive.disconnect()


def test_unreachable_controller_is_a_clear_runtime_error() -> None:
    with pytest.raises(RuntimeError, match=r"127\.0\.0\.98"):
        rtde_receive.RTDEReceiveInterface("127.0.0.98", 125.0)


def test_upper_register_range_at_500_hz() -> None:
    host = "127.0.0.23"
    flags = rtde_control.RTDEControlInterface.FLAG_UPLOAD_SCRIPT
    flags |= rtde_control.RTDEControlInterface.FLAG_UPPER_RANGE_REGISTERS
    with FakeURProcess(host) as fake:
        control = rtde_control.RTDEControlInterface(host, 500.0, flags)
        receive = rtde_receive.RTDEReceiveInterface(host, 500.0, [], False, True)
        try:
            target = np.array(Q_HOME) + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
            assert control.moveJ(target.tolist(), 1.0, 1.0)
            np.testing.assert_allclose(fake.q(), target, atol=1e-6)
            assert wait_until(lambda: np.allclose(receive.getActualQ(), target, atol=1e-6))
        finally:
            control.stopScript()
            control.disconnect()
            receive.disconnect()
