"""MockRobot: the RobotArm of the mock world (its kinematic UR3e, see hal.mock.robot_sim)."""

from __future__ import annotations

import threading

import numpy as np

from core.robot import Q_MAX, Q_MIN, QD_MAX
from hal.base import RobotArm, clip_joint_target
from hal.errors import DeviceConnectionError, ProtectiveStopError
from hal.mock.config import MockRobotConfig
from hal.mock.world import MockWorld
from hal.types import FloatArray, RobotMode, RobotState

FAULTS = ("disconnect",)
#: move_j gives up waiting after this much world time [s] (a real arm's move would time out).
MOVE_TIMEOUT_S = 30.0


def _as_q(q: object, what: str) -> FloatArray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: expected 6 finite joint angles [rad], got {arr!r}")
    return arr


class MockRobot(RobotArm):
    """A UR3e + gripper over the shared world's RobotSim.

    servo_j clips the target to the joint limits and to ``QD_MAX * servo_dt_s`` from the current
    position and returns the clipped target. move_j blocks until the arm arrives: in realtime mode
    by waiting for the world thread, otherwise by stepping the world itself. A protective stop
    (table collision) makes motion commands raise ProtectiveStopError until
    ``unlock_protective_stop``.
    ``inject_fault("disconnect")`` drops the link: every call then raises DeviceConnectionError.
    """

    def __init__(self, config: MockRobotConfig | None = None, world: MockWorld | None = None):
        super().__init__()
        self.config = config or MockRobotConfig()
        self.world = world or MockWorld()
        self._fault: str | None = None
        self._done = threading.Event()

    # -------------------------------------------------------------- lifecycle
    def _connect(self) -> None:
        if self._fault == "disconnect":
            raise DeviceConnectionError("robot: mock controller unreachable (injected fault)")

    def _disconnect(self) -> None:
        pass

    def inject_fault(self, fault: str) -> None:
        """Simulate a fault; 'disconnect' drops the connection (reconnect after clear_faults)."""
        if fault not in FAULTS:
            raise ValueError(
                f"inject_fault: unknown fault {fault!r}; valid choices: {', '.join(FAULTS)}"
            )
        self._fault = fault
        self._connected = False

    def clear_faults(self) -> None:
        self._fault = None

    def _check(self) -> None:
        if self._fault == "disconnect":
            raise DeviceConnectionError(
                "robot: connection to the mock controller lost (injected fault)"
            )
        self._require_connected()

    def _check_motion(self) -> None:
        self._check()
        sim = self.world.robot_sim
        if sim.safety_mode.value != "normal":
            where = (
                f" ({sim.contact.capsule} in the table by {sim.contact.depth_m * 1000:.1f} mm)"
                if sim.contact
                else ""
            )
            raise ProtectiveStopError(f"robot: protective stop{where}; unlock it first")

    # ------------------------------------------------------------------ state
    def read_state(self) -> RobotState:
        self._check()
        w = self.world
        with w.lock:
            sim = w.robot_sim
            held = next((o.name for o in w.objects if o.holder.value == "gripper"), None)
            return RobotState(
                t_ns=w.t_ns, q=sim.q.copy(), qd=sim.qd.copy(), T_base_tcp=sim.T_base_tcp,
                gripper=sim.gripper, robot_mode=sim.robot_mode, safety_mode=sim.safety_mode,
                gripper_object=held, gripper_command=float(sim.gripper_target),
            )  # fmt: skip

    # ----------------------------------------------------------------- motion
    def servo_j(self, q: FloatArray) -> FloatArray:
        self._check_motion()
        target = _as_q(q, "servo_j q")
        with self.world.lock:
            sim = self.world.robot_sim
            max_step = float(np.min(QD_MAX)) * self.config.servo_dt_s
            sent = clip_joint_target(target, sim.q, Q_MIN, Q_MAX, max_step)
            sim.servo(sent)
        return sent

    def move_j(self, q: FloatArray, speed: float = 1.0, acceleration: float = 1.4) -> FloatArray:
        self._check_motion()
        target = np.clip(_as_q(q, "move_j q"), Q_MIN, Q_MAX)
        if not (speed > 0 and acceleration > 0):
            raise ValueError(
                f"move_j: speed and acceleration must be > 0, got {speed}, {acceleration}"
            )
        w = self.world
        with w.lock:
            w.robot_sim.move(target, speed, acceleration)
            t_end = w.t_ns + int(MOVE_TIMEOUT_S * 1e9)
        while True:
            with w.lock:
                sim = w.robot_sim
                arrived = bool(
                    np.all(np.abs(sim.q - target) < 1e-4) and np.all(np.abs(sim.qd) < 1e-3)
                )
                if arrived or sim.safety_mode.value != "normal" or w.t_ns > t_end:
                    break
                if not w.running:
                    w.step(0.02)
            if w.running:
                self._done.wait(0.005)
        if w.robot_sim.safety_mode.value != "normal":
            self._check_motion()
        return target

    def stop(self) -> None:
        self._check()
        with self.world.lock:
            self.world.robot_sim.halt()

    def set_gripper(self, opening: float) -> float:
        self._check_motion()
        value = float(np.clip(opening, 0.0, 1.0))
        if not np.isfinite(opening):
            raise ValueError(f"set_gripper: opening must be a number in [0, 1], got {opening}")
        with self.world.lock:
            self.world.robot_sim.gripper_target = value
        return value

    def unlock_protective_stop(self) -> None:
        """Clear a protective stop (the dashboard's 'unlock protective stop')."""
        self._check()
        with self.world.lock:
            self.world.robot_sim.unlock()

    @property
    def mode(self) -> RobotMode:
        return self.world.robot_sim.robot_mode
