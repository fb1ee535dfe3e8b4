"""Robot-side replay of a scripted human episode: the check that mock demonstrations are
physically doable by the mock UR3e.

1. Record: the scripted operator does the task with its hand (human mode) while a
   ``core.feasibility.FeasibilityMonitor`` follows the hand's pinch frame as the TCP target, as a
   live session does; its feedback goes back to the operator (who realigns when told), and
   samples are kept only while recording is allowed (between Y and X, while tracking).
2. Replay: a fresh world with the same seed in robot mode; the mock robot moves to the first
   recorded configuration, then servo_j's through the recorded joint configurations at their
   recorded times, with the gripper closed/opened from the thumb–index distance.
3. Success: the task predicate on the objects the robot moved.

The environment given to the monitor is the table top (a 1 cm grid of points, as a depth camera
would see it with the objects excluded), so skimming the table is caught as a collision.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from core.environment import Environment
from core.feasibility import (
    FeasibilityConfig,
    FeasibilityMonitor,
    FeasibilityState,
    StepResult,
)
from core.gripper import GripperMapper
from core.ik import ik_solutions, start_solution
from core.kinematics import fk
from core.robot import DEFAULT_TCP, Q_HOME
from hal.mock.geometry import inv
from hal.mock.hand import aperture_of, pinch_pose
from hal.mock.robot import MockRobot
from hal.mock.scene import TABLE_HALF
from hal.mock.world import MockWorld, WorldConfig
from hal.types import Feedback, FeedbackState, FloatArray, HeadsetSample, RecordingState

#: Gripper command from the thumb–index distance [m]: close below, open above (hysteresis); the
#: same thresholds as the session engine's default, so the replay grasps where a recording would.
PINCH_CLOSE_M, PINCH_OPEN_M = 0.055, 0.07
MAX_EPISODE_S = 90.0
#: Clearance [m] the monitor keeps from the table: resuming after a pause jumps up to the
#: realign tolerance in joint space, and that path must not dip into the table.
ENV_MARGIN_M = 0.01
SETTLE_S = 1.0
#: Before the gripper changes state the arm must be this close [rad] to the recorded
#: configuration; it waits at most CATCH_UP_S [s] for that.
CATCH_UP_RAD, CATCH_UP_S = 0.01, 2.0


@dataclass
class RecordedEpisode:
    """What the replay needs of a human episode: per recorded sample t [s], q [rad] and the
    binary gripper command (True = closed); plus the human-side outcome."""

    task: str
    seed: int
    t_s: list[float] = field(default_factory=list)
    q: list[FloatArray] = field(default_factory=list)
    closed: list[bool] = field(default_factory=list)
    human_success: bool = False
    realigns: int = 0
    infeasible_events: int = 0


@dataclass(frozen=True)
class HumanReplayResult:
    """One scripted human episode replayed on the mock robot (see the module doc)."""

    task: str
    seed: int
    human_success: bool
    robot_success: bool
    samples: int
    realigns: int
    infeasible_events: int
    protective_stop: bool


def table_environment(T_world_base: FloatArray) -> Environment:
    """The table top as obstacle points in the base frame (1 cm grid within reach)."""
    xs = np.arange(-TABLE_HALF[0], TABLE_HALF[0], 0.01)
    ys = np.arange(-TABLE_HALF[1], TABLE_HALF[1], 0.01)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    near = np.linalg.norm(pts[:, :2] - T_world_base[:2, 3], axis=1) < 0.65
    T_base_world = inv(T_world_base)
    base_pts = pts[near] @ T_base_world[:3, :3].T + T_base_world[:3, 3]
    # no grasp-zone exclusion: the grid holds no object points, and the exclusion would hide
    # the fingertips digging into the table right under the TCP
    return Environment(
        base_pts, voxel=0.01, grasp_zone_radius=0.0, ignore_links=("base", "shoulder")
    )


def tcp_target(world: MockWorld, sample: HeadsetSample) -> FloatArray:
    """TCP target in the base frame: the hand's pinch frame (hal.mock.hand) in the robot base."""
    assert sample.T_wrist is not None
    return inv(world.T_world_base) @ pinch_pose(sample.T_wrist, sample.hand_joints)


def initial_q(T_base_tcp: FloatArray) -> FloatArray:
    """Where a session starts tracking the first target (``core.ik.start_solution``), or home
    when it is unreachable."""
    q = start_solution(T_base_tcp, DEFAULT_TCP)
    return Q_HOME.copy() if q is None else q


def record_human_episode(seed: int, task: str) -> RecordedEpisode:
    """Run the scripted operator under a feasibility monitor; keep the recordable samples."""
    world = MockWorld(WorldConfig(task=task, seed=seed, depth_noise=False))
    monitor = FeasibilityMonitor(config=FeasibilityConfig(environment_margin=ENV_MARGIN_M))
    T_world_base = world.T_world_base  # the mock headset's track frame is the world
    monitor.set_environment(table_environment(T_world_base))
    ep = RecordedEpisode(task, seed)
    period = 1.0 / world.config.headset_rate_hz
    grip = GripperMapper.from_thresholds_m(PINCH_CLOSE_M, PINCH_OPEN_M)
    started = False
    last_seq = -1
    while not world.operator.done and world.t_ns * 1e-9 < MAX_EPISODE_S + 1.0:
        world.step(period)
        sample = world.headset_sample()
        if sample.seq == last_seq or sample.hand_joints is None:
            continue
        last_seq = sample.seq
        T = tcp_target(world, sample)
        if not started:
            # a session starts tracking once the hand is somewhere the robot can reach
            if len(ik_solutions(T, DEFAULT_TCP, q_ref=Q_HOME)) == 0:
                continue
            monitor.reset(initial_q(T))
            started = True
        res = monitor.step(T, sample.t_ns)
        ep.infeasible_events += sum(e.to_state is FeasibilityState.INFEASIBLE for e in res.events)
        world.operator.on_feedback(_feedback(res, T_world_base, world.operator.recording_started))
        closed = grip.update(aperture_of(sample.hand_joints)).closed
        if world.operator.recording_started and res.recording_allowed:
            ep.t_s.append(sample.t_ns * 1e-9)
            ep.q.append(res.q.copy())
            ep.closed.append(closed)
    ep.human_success = world.success()
    ep.realigns = world.operator.realign_count
    return ep


def _feedback(res: StepResult, T_world_base: FloatArray, recording: bool) -> Feedback:
    """What a live session answers after ``res``, with the held TCP pose spelled out."""
    tracking = res.state is FeasibilityState.TRACKING
    return Feedback(
        state=FeedbackState(res.state.value),
        q=res.q,
        reason=None if res.reason is None else res.reason.value,
        recording=RecordingState.RECORDING if recording else RecordingState.IDLE,
        T_track_base=T_world_base,
        held_T_track_tcp=None if tracking else T_world_base @ fk(res.q, DEFAULT_TCP),
    )


def replay_on_robot(ep: RecordedEpisode) -> tuple[bool, bool]:
    """Replay ``ep`` on the mock robot in a fresh world; returns (success, protective stop)."""
    world = MockWorld(WorldConfig(task=ep.task, seed=ep.seed, mode="robot", depth_noise=False))
    robot = MockRobot(world=world)
    if not ep.q:
        return False, False
    with robot:
        robot.open_gripper()
        robot.move_j(ep.q[0], speed=1.0, acceleration=2.0)
        t_prev = ep.t_s[0]
        was_closed = False
        for t, q, closed in zip(ep.t_s, ep.q, ep.closed, strict=True):
            world.step(max(t - t_prev, 0.0))
            t_prev = t
            if world.robot_sim.safety_mode.value != "normal":
                return False, True
            robot.servo_j(q)
            if closed != was_closed:
                # grasp and release where the demonstration did: let the arm catch up first
                _settle_at(robot, world, q)
                was_closed = closed
            robot.set_gripper(0.0 if closed else 1.0)
        world.step(SETTLE_S)
        return world.success(), world.robot_sim.safety_mode.value != "normal"


def _settle_at(robot: MockRobot, world: MockWorld, q: FloatArray) -> None:
    """Keep servoing ``q`` until the arm is within CATCH_UP_RAD of it (at most CATCH_UP_S)."""
    for _ in range(int(CATCH_UP_S / 0.01)):
        if float(np.max(np.abs(world.robot_sim.q - q))) < CATCH_UP_RAD:
            return
        world.step(0.01)
        robot.servo_j(q)


def replay_human_episode(seed: int, task: str) -> HumanReplayResult:
    """Record a scripted human episode and replay it on the mock robot (see module doc)."""
    ep = record_human_episode(seed, task)
    ok, stopped = replay_on_robot(ep)
    return HumanReplayResult(task, seed, ep.human_success, ok, len(ep.q), ep.realigns,
                        ep.infeasible_events, stopped)  # fmt: skip


@dataclass(frozen=True)
class ReplayCheck:
    """One task's replay check over seeds: how many the human and the robot succeeded in."""

    seeds: int
    human_success: int
    robot_success: int
    realigns: int
    infeasible_events: int
    failed_seeds: tuple[int, ...]

    @property
    def robot_rate(self) -> float:
        return self.robot_success / max(self.seeds, 1)

    def to_dict(self) -> dict[str, object]:
        return {**dataclasses.asdict(self), "robot_rate": self.robot_rate,
                "failed_seeds": list(self.failed_seeds)}  # fmt: skip


def replay_check(tasks: Iterable[str], seeds: Iterable[int]) -> dict[str, ReplayCheck]:
    """Replay every (task, seed); per task: counts, the robot success rate and failed seeds."""
    seed_list = list(seeds)
    report: dict[str, ReplayCheck] = {}
    for task in tasks:
        results = [replay_human_episode(s, task) for s in seed_list]
        report[task] = ReplayCheck(
            seeds=len(results),
            human_success=sum(r.human_success for r in results),
            robot_success=sum(r.robot_success for r in results),
            realigns=sum(r.realigns for r in results),
            infeasible_events=sum(r.infeasible_events for r in results),
            failed_seeds=tuple(r.seed for r in results if not r.robot_success),
        )
    return report


class RobotFollower:
    """Makes a world's robot follow the operator's hand through IK (for previews)."""

    def __init__(self, world: MockWorld) -> None:
        self.world = world
        self.q: FloatArray | None = None
        self._gripper = GripperMapper.from_thresholds_m(PINCH_CLOSE_M, PINCH_OPEN_M)

    def follow(self, sample: HeadsetSample) -> None:
        if sample.T_wrist is None:
            return
        T = tcp_target(self.world, sample)
        ref = initial_q(T) if self.q is None else self.q
        sols = ik_solutions(T, DEFAULT_TCP, q_ref=ref)
        if len(sols):
            self.q = np.asarray(sols[int(np.argmin(np.abs(sols - ref).max(axis=1)))])
            self.world.robot_sim.servo(self.q)
            if self.world.robot_sim.safety_mode.value == "normal":
                self.world.robot_sim.gripper_target = self._gripper_target(sample)

    def _gripper_target(self, sample: HeadsetSample) -> float:
        """Closed while the binary command is, else the continuous opening; open untracked."""
        if sample.hand_joints is None:
            return 1.0
        cmd = self._gripper.update(aperture_of(sample.hand_joints))
        return 0.0 if cmd.closed else cmd.opening
