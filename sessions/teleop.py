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
the arm, comes back to it. When the IK tracker itself pauses (speed, limits, collision of the
hand's target), it holds the measured arm, not its last target: commands lag that target, so the
arm stopped short of it, and the operator comes back to the arm they see; after an
``environment_collision`` the arm stays until the hand's
target is out of the cloud or back at the arm. The gripper follows the binary pinch command.

The environment is the external camera's depth with the measured robot removed
(``sessions.robot_environment``, as in deployment), the operator's tracked hand and arm cut out
and remembered behind (:meth:`TeleopDriver.see`, per camera frame). Without one the session
holds the arm (``drive(hold=...)``, reason ``safety:no_environment``) unless told to go without.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from core.camera import Capsule, View
from core.safety import ClearanceCheck, SafetyConfig, SafetyDecision, SafetyGate, SafetyReason
from hal.base import RobotArm
from hal.types import FloatArray, RgbdFrame, RobotState
from sessions.robot_environment import DepthFrame, SceneMemory, robot_environment
from sessions.tracking import TrackResult

#: Commands are slowed to this fraction of the gate's speed and lead limits (as deployment's
#: ``learning.deploy.loop.RATE_LIMIT``), so a fast hand is followed at the arm's pace.
RATE_LIMIT = 0.9
SAFETY_PREFIX = "safety:"
#: Measured states kept to remove the robot from a camera frame at the q it was taken at (a few
#: frame periods of headset samples).
STATE_HISTORY = 64
#: After an environment refusal the arm waits until the hand's target is clear of the cloud or
#: the hand came back to the arm (the IK target within this of the measured q on every joint
#: [rad]). Stepping on from a refusal instead let a hand held inside a box creep the arm into it
#: by what one cloud rebuild misses at a time (on the mock, 17 mm in over 8 s; 3.5 mm with this).
REALIGN_RAD = 0.05
#: The reason (after SAFETY_PREFIX) of a sample whose command was held: no environment to check.
NO_ENVIRONMENT = "no_environment"


def teleop_safety(dt_s: float, table_z_m: float | None) -> SafetyConfig:
    """The gate's limits for teleoperation commands sent every ``dt_s`` [s] (one headset
    sample), with the table top at ``table_z_m`` [m, base frame] (None: no table plane)."""
    return SafetyConfig(dt=dt_s, table_z=table_z_m)


@dataclass(frozen=True)
class TeleopCommand:
    """What one sample sent: sent (6,) [rad] the joint command given to the arm (None when
    nothing was sent), decision: the gate's (None when there was no target to send or it was
    held); hold: why the command was held back unchecked (None: it was not)."""

    sent: FloatArray | None
    decision: SafetyDecision | None
    hold: str | None = None


class TeleopDriver:
    """Moves ``robot`` to each feasible IK target through ``gate`` (module docstring)."""

    def __init__(self, robot: RobotArm, gate: SafetyGate) -> None:
        self.robot = robot
        self.gate = gate
        self.last: TeleopCommand = TeleopCommand(None, None)
        self.memory = SceneMemory()
        self._last_sent: FloatArray | None = None
        self._states: deque[RobotState] = deque(maxlen=STATE_HISTORY)
        self._blocked = False  # an environment refusal: wait until _target_clear

    def set_environment(self, environment: ClearanceCheck | None) -> None:
        """The obstacles the gate checks commands against (robot base frame)."""
        self.gate.set_environment(environment)

    @property
    def has_environment(self) -> bool:
        """Whether the gate checks commands against obstacles."""
        return self.gate.environment is not None

    def see(self, frame: RgbdFrame, T_world_cam: FloatArray, T_world_base: FloatArray,
            exclude: list[Capsule], voxel_m: float) -> None:  # fmt: skip
        """Rebuild the gate's environment from the external camera's ``frame`` (pose
        T_world_cam, 4x4 [m]) with the robot removed at the state measured nearest the frame's
        time (a frame is up to a period old: the arm has moved on since); exclude: the
        operator's capsules (p0, p1, radius) [m, base]; voxel_m: cloud voxel [m]."""
        k = frame.intrinsics
        view = View(k.K, (k.height, k.width), np.asarray(T_world_cam, dtype=np.float64))
        depth = frame.depth.astype(np.float64) * frame.depth_scale
        obs = DepthFrame(depth, view, self._state_at(frame.t_ns), T_world_base)
        self.gate.set_environment(robot_environment(obs, self.memory, voxel_m, exclude))

    def _read_state(self) -> RobotState:
        state = self.robot.read_state()
        self._states.append(state)
        return state

    def measured_q(self) -> FloatArray:
        """The arm's joints now [rad] (read from it)."""
        return np.asarray(self._read_state().q, dtype=np.float64)

    def _state_at(self, t_ns: int) -> RobotState:
        """The measured state nearest ``t_ns`` [ns, session clock], this one's reading included."""
        self._read_state()
        return min(self._states, key=lambda s: abs(s.t_ns - t_ns))

    def drive(self, result: TrackResult, t_ns: int, hold: str | None = None) -> TrackResult:
        """Send the step towards ``result.q`` (when tracking) and the gripper command; returns
        ``result``, marked infeasible when the gate refused the command. hold: why nothing may
        move now (no environment to check against): nothing is sent and a tracking result is
        marked infeasible with reason ``safety:no_environment``."""
        if hold is not None:
            self._last_sent = None
            self.gate.reset()
            self.last = TeleopCommand(None, None, hold)
            if result.q is None or result.state != "tracking":
                return result
            return _refused(result, NO_ENVIRONMENT)
        if result.gripper_opening is not None:
            self.robot.set_gripper(0.0 if result.gripper_closed else 1.0)
        if result.q is None or result.state != "tracking":
            self._last_sent = None
            self.gate.reset()
            self.last = TeleopCommand(None, None)
            return result
        q_now = np.asarray(self._read_state().q, dtype=np.float64)
        q = np.asarray(result.q, dtype=np.float64)
        if self._blocked and not self._target_clear(q, q_now):
            self.last = TeleopCommand(None, None)
            return _refused(result, SafetyReason.ENVIRONMENT_COLLISION.value)
        self._blocked = False
        decision = self.gate.check(self._rate_limited(q, q_now), q_now, t_ns)
        if not decision.ok:
            self._last_sent = None
            self.last = TeleopCommand(None, decision)
            self._blocked = decision.reason is SafetyReason.ENVIRONMENT_COLLISION
            return _refused(_with_clearance(result, decision),
                            decision.reason.value if decision.reason else "refused")  # fmt: skip
        self._last_sent = np.asarray(self.robot.servo_j(decision.q), dtype=np.float64)
        self.last = TeleopCommand(self._last_sent, decision)
        return _with_clearance(result, decision)

    def _target_clear(self, q: FloatArray, q_now: FloatArray) -> bool:
        """Whether the hand's target q is out of the cloud, or back at the arm (REALIGN_RAD)."""
        env = self.gate.environment
        return (env is None or not env.query(q, 0.0)[1]
                or float(np.abs(q - q_now).max()) <= REALIGN_RAD)  # fmt: skip

    def _rate_limited(self, q: FloatArray, q_now: FloatArray) -> FloatArray:
        g = self.gate.config
        ref = q_now if self._last_sent is None else self._last_sent
        step = RATE_LIMIT * g.qd_max * g.dt
        out = ref + np.clip(q - ref, -step, step)
        lead = RATE_LIMIT * g.max_deviation
        return np.asarray(q_now + np.clip(out - q_now, -lead, lead), dtype=np.float64)


def _with_clearance(result: TrackResult, decision: SafetyDecision) -> TrackResult:
    """``result`` with the gate's clearance of the command it checked (the arm's own: a teleop
    tracker checks no environment, the gate does), when the gate got that far."""
    if not decision.clearance:
        return result
    return dataclasses.replace(result, clearance=dict(decision.clearance))


def _refused(result: TrackResult, why: str) -> TrackResult:
    """``result`` marked infeasible for the safety reason ``why`` (recording pauses)."""
    return dataclasses.replace(result, state="infeasible", reason=SAFETY_PREFIX + why,
                               recording_allowed=False)  # fmt: skip


def teleop_driver(robot: RobotArm, dt_s: float, table_z_m: float | None) -> TeleopDriver:
    """A driver with the deployment gate's self-collision check (``core.collision``)."""
    from core.collision import RobotCollision

    gate = SafetyGate(teleop_safety(dt_s, table_z_m), self_collision=RobotCollision())
    return TeleopDriver(robot, gate)
