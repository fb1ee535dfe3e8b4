"""Teleoperation: the operator's hand drives the real arm, every command through the safety gate.

The paper's baseline. The session solves IK for the hand's TCP target as in a ``robot`` session
(``sessions.tracking.RobotTracker``: branch, limits, speed, self-collision), but instead of drawing
a virtual arm it moves the real one there: each sample the command steps from the last one sent
towards that target at no more than ``RATE_LIMIT`` of the gate's speed limit and leads the
measured q by at most ``RATE_LIMIT`` of the gate's deviation limit (a hand faster than the arm is
followed late, not refused), then passes ``core.safety.SafetyGate`` (the deployment gate: joint
limits, speed, lead, table plane, workspace box, self-collision, and the depth environment when
one is set). A refused command is not sent: the arm holds where it is and the sample reports
``infeasible`` with reason ``safety:<reason>``, so recording pauses and the operator, watching
the arm, comes back to it. The gripper follows the binary pinch command.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from core.safety import ClearanceCheck, SafetyConfig, SafetyDecision, SafetyGate
from hal.base import RobotArm
from hal.types import FloatArray
from sessions.tracking import TrackResult

#: Commands are slowed to this fraction of the gate's speed and lead limits (as deployment's
#: ``learning.deploy.loop.RATE_LIMIT``), so a fast hand is followed at the arm's pace.
RATE_LIMIT = 0.9
SAFETY_PREFIX = "safety:"


def teleop_safety(dt_s: float, table_z_m: float | None) -> SafetyConfig:
    """The gate's limits for teleoperation commands sent every ``dt_s`` [s] (one headset
    sample), with the table top at ``table_z_m`` [m, base frame] (None: no table plane)."""
    return SafetyConfig(dt=dt_s, table_z=table_z_m)


@dataclass(frozen=True)
class TeleopCommand:
    """What one sample sent: sent (6,) [rad] the joint command given to the arm (None when
    nothing was sent), decision: the gate's (None when there was no target to send)."""

    sent: FloatArray | None
    decision: SafetyDecision | None


class TeleopDriver:
    """Moves ``robot`` to each feasible IK target through ``gate`` (module docstring)."""

    def __init__(self, robot: RobotArm, gate: SafetyGate) -> None:
        self.robot = robot
        self.gate = gate
        self.last: TeleopCommand = TeleopCommand(None, None)
        self._last_sent: FloatArray | None = None

    def set_environment(self, environment: ClearanceCheck | None) -> None:
        """The obstacles the gate checks commands against (robot base frame)."""
        self.gate.set_environment(environment)

    def drive(self, result: TrackResult, t_ns: int) -> TrackResult:
        """Send the step towards ``result.q`` (when tracking) and the gripper command; returns
        ``result``, marked infeasible when the gate refused the command."""
        if result.gripper_opening is not None:
            self.robot.set_gripper(0.0 if result.gripper_closed else 1.0)
        if result.q is None or result.state != "tracking":
            self._last_sent = None
            self.gate.reset()
            self.last = TeleopCommand(None, None)
            return result
        q_now = np.asarray(self.robot.read_state().q, dtype=np.float64)
        cmd = self._rate_limited(np.asarray(result.q, dtype=np.float64), q_now)
        decision = self.gate.check(cmd, q_now, t_ns)
        if not decision.ok:
            self._last_sent = None
            self.last = TeleopCommand(None, decision)
            reason = f"{SAFETY_PREFIX}{decision.reason.value if decision.reason else 'refused'}"
            return dataclasses.replace(result, state="infeasible", reason=reason,
                                       recording_allowed=False)  # fmt: skip
        self._last_sent = np.asarray(self.robot.servo_j(cmd), dtype=np.float64)
        self.last = TeleopCommand(self._last_sent, decision)
        return result

    def _rate_limited(self, q: FloatArray, q_now: FloatArray) -> FloatArray:
        g = self.gate.config
        ref = q_now if self._last_sent is None else self._last_sent
        step = RATE_LIMIT * g.qd_max * g.dt
        out = ref + np.clip(q - ref, -step, step)
        lead = RATE_LIMIT * g.max_deviation
        return np.asarray(q_now + np.clip(out - q_now, -lead, lead), dtype=np.float64)


def teleop_driver(robot: RobotArm, dt_s: float, table_z_m: float | None) -> TeleopDriver:
    """A driver with the deployment gate's self-collision check (``core.collision``)."""
    from core.collision import RobotCollision

    gate = SafetyGate(teleop_safety(dt_s, table_z_m), self_collision=RobotCollision())
    return TeleopDriver(robot, gate)
