"""A kinematic UR3e with a parallel gripper, as the mock world simulates it.

Joint motion follows a target (servo) or a trapezoidal profile (move) without ever exceeding
``core.robot.QD_MAX`` / ``QDD_MAX`` or the joint limits. After every step the arm's capsules
(``core.robot.LINK_CAPSULES``, fingers at their actual opening) are checked against the table
top; penetration puts the arm into protective stop, as a real UR does on a collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.kinematics import fk, joint_frames
from core.robot import DEFAULT_TCP, GRIPPER, LINK_CAPSULES, Q_HOME, Q_MAX, Q_MIN, QD_MAX, QDD_MAX
from hal.mock.scene import on_table
from hal.types import FloatArray, RobotMode, SafetyMode

#: Servo tracking time constant [s]: how quickly servo_j closes the gap to its target.
SERVO_TAU_S = 0.025
#: Gripper finger speed: full stroke in this many seconds (2F-85 class), the fastest the gate's
#: finger envelope allows for (core.safety.finger_envelope).
GRIPPER_STROKE_S = GRIPPER.full_stroke_s
#: Penetration [m] of a capsule into the table top that counts as a collision.
TABLE_CONTACT_M = 0.002
#: Capsules that sit on the table by design (the base housing) are not checked.
_TABLE_EXEMPT = {"base", "shoulder"}


@dataclass(frozen=True, slots=True)
class TableContact:
    """The first capsule found below the table top: its name and penetration depth [m]."""

    capsule: str
    depth_m: float


class RobotSim:
    """Kinematic UR3e state. q/qd [rad, rad/s]; T_world_base places it; gripper opening in [0, 1].

    Call ``servo(q)`` or ``move(q, speed, acceleration)`` and then ``step(dt_s)``.
    """

    def __init__(self, T_world_base: FloatArray, q0: FloatArray | None = None) -> None:
        self.T_world_base = np.asarray(T_world_base, dtype=np.float64)
        self.q = np.array(Q_HOME if q0 is None else q0, dtype=np.float64)
        self.qd = np.zeros(6)
        self.q_target = self.q.copy()
        self._qd_cap = QD_MAX.copy()
        self._qdd_cap = QDD_MAX.copy()
        self.gripper = 1.0
        self.gripper_target = 1.0
        #: Smallest opening allowed while an object is held between the fingers.
        self.gripper_block: float | None = None
        self.safety_mode = SafetyMode.NORMAL
        self.robot_mode = RobotMode.IDLE
        self.contact: TableContact | None = None

    # ------------------------------------------------------------ commands
    def servo(self, q: FloatArray) -> None:
        """Track ``q`` [rad] at the full speed and acceleration limits."""
        self.q_target = np.clip(q, Q_MIN, Q_MAX)
        self._qd_cap, self._qdd_cap = QD_MAX.copy(), QDD_MAX.copy()
        self.robot_mode = RobotMode.RUNNING

    def move(self, q: FloatArray, speed: float, acceleration: float) -> None:
        """Go to ``q`` [rad] with joint speed/acceleration capped at ``speed`` [rad/s] and
        ``acceleration`` [rad/s^2] (and at the arm's limits)."""
        self.q_target = np.clip(q, Q_MIN, Q_MAX)
        self._qd_cap = np.minimum(QD_MAX, speed)
        self._qdd_cap = np.minimum(QDD_MAX, acceleration)
        self.robot_mode = RobotMode.RUNNING

    def halt(self) -> None:
        """Decelerate to standstill (target = where braking at full deceleration ends)."""
        stop_dist = np.sign(self.qd) * self.qd**2 / (2.0 * QDD_MAX)
        self.q_target = np.clip(self.q + stop_dist, Q_MIN, Q_MAX)
        self._qdd_cap = QDD_MAX.copy()

    def unlock(self) -> None:
        """Clear a protective stop (as the dashboard's unlock does)."""
        self.safety_mode = SafetyMode.NORMAL
        self.contact = None
        self.q_target = self.q.copy()

    # ---------------------------------------------------------------- time
    def step(self, dt_s: float) -> None:
        """Integrate ``dt_s`` [s]: speed/acceleration-limited tracking, gripper, table check."""
        opening_before = self.gripper
        self._step_gripper(dt_s)
        if self.safety_mode is not SafetyMode.NORMAL:
            self.qd[:] = 0.0
            return
        err = self.q_target - self.q
        if not np.any(err) and not np.any(self.qd) and self.gripper == opening_before:
            return  # at rest on its target: nothing moves, nothing new can collide
        # fastest speed from which the arm can still stop at the target
        v_brake = np.sqrt(2.0 * self._qdd_cap * np.abs(err))
        v_des = np.clip(err / SERVO_TAU_S, -np.minimum(self._qd_cap, v_brake),
                        np.minimum(self._qd_cap, v_brake))  # fmt: skip
        dv = np.clip(v_des - self.qd, -self._qdd_cap * dt_s, self._qdd_cap * dt_s)
        self.qd = np.clip(self.qd + dv, -QD_MAX, QD_MAX)
        self.q = np.clip(self.q + self.qd * dt_s, Q_MIN, Q_MAX)
        if np.all(np.abs(err) < 1e-5) and np.all(np.abs(self.qd) < 1e-4):
            self.robot_mode = RobotMode.IDLE
        contact = self.table_contact()
        if contact is not None:
            self.safety_mode = SafetyMode.PROTECTIVE_STOP
            self.contact = contact
            self.qd[:] = 0.0
            self.robot_mode = RobotMode.IDLE

    def _step_gripper(self, dt_s: float) -> None:
        target = self.gripper_target
        if self.gripper_block is not None:
            target = max(target, self.gripper_block)
        step = dt_s / GRIPPER_STROKE_S
        self.gripper = float(np.clip(target, self.gripper - step, self.gripper + step))

    # ------------------------------------------------------------ geometry
    @property
    def T_base_tcp(self) -> FloatArray:
        return fk(self.q, DEFAULT_TCP)

    @property
    def T_world_tcp(self) -> FloatArray:
        return self.T_world_base @ fk(self.q, DEFAULT_TCP)

    @property
    def opening_m(self) -> float:
        """Distance between the finger pads [m]."""
        return self.gripper * GRIPPER.stroke

    def capsules_world(self) -> list[tuple[str, FloatArray, FloatArray, float]]:
        """(name, p0, p1, radius) of every arm and gripper capsule in world [m], the fingers at
        their actual opening."""
        frames = self.T_world_base @ joint_frames(self.q)
        out = []
        half = 0.5 * self.opening_m + GRIPPER.finger_radius
        for c in LINK_CAPSULES:
            p0, p1 = np.array(c.p0), np.array(c.p1)
            if c.name.startswith("finger_"):
                sign = 1.0 if c.name == "finger_left" else -1.0
                p0[0] = p1[0] = sign * half
            T = frames[c.frame]
            out.append((c.name, T[:3, :3] @ p0 + T[:3, 3], T[:3, :3] @ p1 + T[:3, 3], c.radius))
        return out

    def table_contact(self) -> TableContact | None:
        """The deepest capsule reaching below the table top (z = 0 over the table), if any."""
        worst: TableContact | None = None
        for name, p0, p1, r in self.capsules_world():
            if name in _TABLE_EXEMPT:
                continue
            low = p0 if p0[2] < p1[2] else p1
            depth = r - float(low[2])
            if (
                depth > TABLE_CONTACT_M
                and on_table(low[:2])
                and (worst is None or depth > worst.depth_m)
            ):
                worst = TableContact(name, depth)
        return worst
