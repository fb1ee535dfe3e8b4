"""``URRobot``: a UR3e over RTDE, its control loop in a process of its own (``control_loop``)."""

from __future__ import annotations

import itertools
import multiprocessing as mp
import queue
import socket
import time
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from core.robot import Q_MAX, Q_MIN
from hal.base import RobotArm, clip_joint_target
from hal.errors import (
    DeviceConnectionError,
    DeviceError,
    DeviceTimeoutError,
    ProtectiveStopError,
)
from hal.extras import require
from hal.types import FloatArray, RobotMode, RobotState, SafetyMode
from hal.ur import control_loop as cl
from hal.ur.config import DASHBOARD_PORT, RTDE_PORT, SCRIPT_PORT, URConfig

#: RTDE safety_mode -> hal SafetyMode (1 normal, 2 reduced; 3 protective, 5 safeguard stop,
#: 12 automatic-mode safeguard stop, 13 three-position enabling stop; everything else
#: - emergency stops, violation, fault - needs an operator at the robot).
_PROTECTIVE = frozenset({3, 5, 12, 13})
_ROBOT_MODE_RUNNING = 7


def safety_mode_from_ur(mode: int) -> SafetyMode:
    if mode in (1, 2):
        return SafetyMode.NORMAL
    return SafetyMode.PROTECTIVE_STOP if mode in _PROTECTIVE else SafetyMode.EMERGENCY_STOP


def _pose_to_matrix(pose: list[float]) -> FloatArray:
    """UR pose [x, y, z, rx, ry, rz] (m, rotation vector in rad) -> 4x4 T_base_tcp."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(pose[3:6]).as_matrix()
    T[:3, 3] = pose[:3]
    return T


class URRobot(RobotArm):
    """A UR3e: ``servo_j`` streams targets, ``move_j`` homes, ``stop`` halts (stopJ).

    Every command is clipped to the joint limits (``core.robot``) and, for servo_j, to
    ``config.max_step_rad`` from the measured q; each returns what was actually sent. While the
    arm is in a protective or emergency stop, motion commands raise ProtectiveStopError;
    ``recover()`` releases a protective stop and restarts the control script.
    """

    def __init__(self, config: URConfig) -> None:
        super().__init__()
        self.config = config
        self._proc: Any = None
        self._ch: cl.Channels | None = None
        self._ids = itertools.count(1)
        self._failure: str | None = None

    # --- lifecycle ------------------------------------------------------------------------
    def _connect(self) -> None:
        for module in ("rtde_receive", "rtde_control", "rtde_io", "dashboard_client"):
            require(module, "ur", "ur")
        self._probe()
        self._failure = None
        ctx = mp.get_context("spawn")
        self._ch = cl.Channels(
            commands=ctx.Queue(),
            replies=ctx.Queue(),
            doubles=ctx.RawArray("d", cl.N_DOUBLES),
            ints=ctx.RawArray("q", cl.N_INTS),
            lock=ctx.Lock(),
        )
        self._proc = ctx.Process(
            target=cl.run, args=(self.config, self._ch), name="ur-control", daemon=True
        )
        self._proc.start()
        try:
            self._await_reply(0, self.config.connect_timeout_s, "connecting")
        except DeviceError as exc:  # ur_rtde refused (e.g. remote control off) or timed out
            self._terminate()
            raise DeviceConnectionError(str(exc)) from exc

    def _probe(self) -> None:
        """Fail fast, naming host and port, when nothing listens there."""
        host = self.config.host
        for port in (RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT):
            try:
                socket.create_connection(
                    (host, port), timeout=min(2.0, self.config.connect_timeout_s)
                ).close()
            except OSError as exc:
                raise DeviceConnectionError(
                    f"UR controller at {host}:{port} is unreachable ({exc}); check the address, "
                    "the network cable and that the robot is powered on"
                ) from exc

    def _disconnect(self) -> None:
        if self._ch is not None and self._proc is not None and self._proc.is_alive():
            self._ch.commands.put(("shutdown", 0))
            self._proc.join(timeout=10.0)
        self._terminate()

    def _terminate(self) -> None:
        if self._proc is not None:
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=5.0)
            self._proc = None
        self._ch = None

    def reconnect(self) -> None:
        """Drop the link (if any) and connect again: a new control process, script and clients."""
        if self.is_connected:
            self.disconnect()
        self.connect()

    # --- state ----------------------------------------------------------------------------
    def _channels(self) -> cl.Channels:
        self._require_connected()
        if self._ch is None or self._proc is None or not self._proc.is_alive():
            raise DeviceConnectionError(
                f"UR at {self.config.host}: the control process ended ({self._last_error()}); "
                "call reconnect()"
            )
        return self._ch

    def _last_error(self) -> str:
        """The control process's last error report (kept once read)."""
        while self._ch is not None:
            try:
                _, status, detail = self._ch.replies.get_nowait()
            except (queue.Empty, OSError, ValueError):
                break
            if status == "error":
                self._failure = str(detail)
        return self._failure or "no detail"

    def read_state(self) -> RobotState:
        ch = self._channels()
        with ch.lock:
            d, i = list(ch.doubles), list(ch.ints)
        connected = bool(i[cl.I_CONNECTED])
        if not connected:
            robot_mode = RobotMode.DISCONNECTED
        elif i[cl.I_ROBOT_MODE] == _ROBOT_MODE_RUNNING and i[cl.I_PROGRAM]:
            robot_mode = RobotMode.RUNNING
        else:
            robot_mode = RobotMode.IDLE
        return RobotState(
            t_ns=int(i[cl.I_T_NS]),
            q=np.array(d[cl.D_Q : cl.D_QD]),
            qd=np.array(d[cl.D_QD : cl.D_TCP]),
            T_base_tcp=_pose_to_matrix(d[cl.D_TCP : cl.D_GRIPPER]),
            gripper=float(d[cl.D_GRIPPER]),
            robot_mode=robot_mode,
            # the gripper is a digital output: its reading is the command itself
            gripper_command=float(d[cl.D_GRIPPER]) if self.config.gripper_output is not None
            else None,
            safety_mode=safety_mode_from_ur(int(i[cl.I_SAFETY_MODE])),
        )

    def _check_can_move(self) -> RobotState:
        state = self.read_state()
        if state.safety_mode is not SafetyMode.NORMAL:
            raise ProtectiveStopError(
                f"UR at {self.config.host} is in {state.safety_mode.value}; "
                + (
                    "call recover()"
                    if state.safety_mode is SafetyMode.PROTECTIVE_STOP
                    else "release the emergency stop at the robot, then call recover()"
                )
            )
        if state.robot_mode is RobotMode.DISCONNECTED:
            raise DeviceConnectionError(
                f"UR at {self.config.host}: RTDE link lost; call reconnect()"
            )
        return state

    # --- commands -------------------------------------------------------------------------
    def _await_reply(self, request_id: int, timeout_s: float, what: str) -> Any:
        assert self._ch is not None
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceTimeoutError(
                    f"UR at {self.config.host}: no answer to {what} in {timeout_s} s"
                )
            try:
                rid, status, detail = self._ch.replies.get(timeout=min(remaining, 0.2))
            except queue.Empty:
                if self._proc is None or not self._proc.is_alive():
                    raise DeviceConnectionError(f"control process ended while {what}") from None
                continue
            if rid != request_id and rid != -1:
                continue  # a late reply to a request that already timed out
            if status == "ok":
                return detail
            if status == "protective_stop":
                raise ProtectiveStopError(f"UR at {self.config.host}: {detail}")
            raise DeviceError(f"UR at {self.config.host}: {what} failed: {detail}")

    def _request(self, kind: str, *args: Any, timeout_s: float = 10.0) -> Any:
        """Send a blocking command; return once it is done and a newer state is published."""
        ch = self._channels()
        request_id = next(self._ids)
        ch.commands.put((kind, request_id, *args))
        detail = self._await_reply(request_id, timeout_s, kind)
        with ch.lock:
            seq = ch.ints[cl.I_SEQ]
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and self._proc is not None and self._proc.is_alive():
            with ch.lock:
                if ch.ints[cl.I_SEQ] > seq:
                    break
            time.sleep(0.001)
        return detail

    def servo_j(self, q: FloatArray) -> FloatArray:
        """Stream a joint target [rad]; clipped to the limits and ``max_step_rad`` from the
        measured q. Returns the target sent; the control process interpolates toward it."""
        state = self._check_can_move()
        target = clip_joint_target(
            np.asarray(q, dtype=np.float64), state.q, Q_MIN, Q_MAX, self.config.max_step_rad
        )
        self._channels().commands.put(("servo", 0, target.tolist()))
        return target

    def move_j(self, q: FloatArray, speed: float = 1.0, acceleration: float = 1.4) -> FloatArray:
        """Blocking joint move [rad] at speed [rad/s] / acceleration [rad/s^2], both capped by
        the config; returns the target used (clipped to the joint limits)."""
        state = self._check_can_move()
        target = np.clip(np.asarray(q, dtype=np.float64), Q_MIN, Q_MAX)
        speed = float(np.clip(speed, 0.01, self.config.move_speed))
        acceleration = float(np.clip(acceleration, 0.01, self.config.move_acceleration))
        distance = float(np.max(np.abs(target - state.q)))
        timeout = 10.0 + 2.0 * (distance / speed + speed / acceleration)
        self._request("move", target.tolist(), speed, acceleration, timeout_s=timeout)
        return target

    def stop(self) -> None:
        """stopJ at ``config.stop_deceleration``; also ends a servo stream."""
        self._request("stop")

    def set_gripper(self, opening: float) -> float:
        """Binary gripper on a standard digital output: opening < 0.5 closes. Returns 0.0 or 1.0."""
        if self.config.gripper_output is None:
            raise DeviceError(f"UR at {self.config.host}: no gripper configured (gripper_output)")
        self._check_can_move()
        closed = float(opening) < 0.5
        self._request("gripper", closed)
        return 0.0 if closed else 1.0

    def recover(self) -> None:
        """Release a protective stop (dashboard ``unlock protective stop``), restart the script."""
        self._request("unlock", timeout_s=20.0)
