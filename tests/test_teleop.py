"""Teleop modality: the hand drives the (mock) arm through the safety gate; measured joints are
recorded; mixed robot + hand datasets mask what each modality lacks."""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from core.environment import Environment
from core.kinematics import fk
from core.robot import DEFAULT_TCP, Q_HOME
from hal.mock.operator import TaskOperator
from hal.mock.robot import MockRobot
from hal.mock.world import MockWorld
from hal.mock.world_config import WorldConfig
from learning import features
from learning.act.model import masked_l1
from learning.normalization import Normalizer
from sessions.align import AlignConfig, read_aligned
from sessions.collect import record_episodes
from sessions.teleop import SAFETY_PREFIX, teleop_driver
from sessions.tracking import TrackResult


def test_teleop_episode_records_the_measured_joints_and_takes_longer_than_overlay(
        tmp_path):
    (r,) = record_episodes("pickplace", 1, modality="teleop", seed=3, data_dir=str(tmp_path),
                           images=False)  # fmt: skip
    assert r.record.modality == "teleop" and r.record.frames > 20
    ep = read_aligned(tmp_path / r.record.file, AlignConfig(images=False))
    assert ep.q is not None
    assert np.abs(ep.q - np.asarray(Q_HOME)).max() > 0.3  # the arm moved from home
    # the recorded TCP is the arm's FK of the recorded joints: measured, not the hand's IK
    np.testing.assert_allclose(ep.T_base_tcp[-1][:3, 3], fk(ep.q[-1], DEFAULT_TCP)[:3, 3],
                               atol=0.01)  # fmt: skip
    assert r.human_success  # in teleop the robot's gripper moved the object
    # the same take with the overlay: the teleoperator, waiting for the arm, took longer
    (overlay,) = record_episodes("pickplace", 1, modality="robot", seed=3,
                                 data_dir=str(tmp_path), images=False)  # fmt: skip
    assert overlay.human_success
    assert r.record.duration_s > 1.3 * overlay.record.duration_s


def _tracking(q: np.ndarray) -> TrackResult:
    return TrackResult("tracking", None, True, q=q, gripper_opening=1.0, gripper_closed=False)


def test_a_teleop_command_into_an_obstacle_is_refused_and_the_arm_does_not_go_there():
    world = MockWorld(WorldConfig(mode="teleop", depth_noise=False))
    robot = MockRobot(world=world)
    robot.connect()
    driver = teleop_driver(robot, 1 / 72, table_z_m=None)
    q0 = robot.read_state().q.copy()
    q_goal = q0 + np.array([0.0, 0.15, 0.0, 0.0, 0.0, 0.0])
    # an obstacle where the commanded motion takes the flange: a cloud along its path
    path = [fk(q0 + s * (q_goal - q0), np.eye(4))[:3, 3] for s in np.linspace(0.3, 1.0, 8)]
    cloud = np.concatenate([p + np.random.default_rng(0).normal(0, 0.004, (40, 3))
                            for p in path])  # fmt: skip
    driver.set_environment(Environment(cloud, grasp_zone_radius=0.0))
    reached = []
    for k in range(150):
        out = driver.drive(_tracking(q_goal), k * 13_888_889)
        world.step(1 / 72)
        reached.append(robot.read_state().q.copy())
    assert out.state == "infeasible" and out.reason == f"{SAFETY_PREFIX}environment_collision"
    assert driver.gate.refusals, "the gate saw the command"
    far = np.abs(np.array(reached) - q_goal).max(axis=1)
    assert far.min() > 0.02  # it never got to the obstacle's configuration
    # without the obstacle the same target is reached
    driver.set_environment(None)
    for k in range(150, 400):
        out = driver.drive(_tracking(q_goal), k * 13_888_889)
        world.step(1 / 72)
    assert out.state == "tracking"
    np.testing.assert_allclose(robot.read_state().q, q_goal, atol=0.01)


def test_mixed_dataset_hand_episode_joint_targets_do_not_reach_the_joint_loss():
    d = len(features.NAMES)
    robot_steps = np.random.default_rng(1).normal(0, 1, (30, d))
    hand_steps = np.random.default_rng(2).normal(0, 1, (30, d))
    hand_steps[:, features.Q] = 1e6  # garbage where a hand episode has no joints
    valid_robot = np.ones(d, bool)
    valid_hand = np.ones(d, bool)
    valid_hand[features.Q] = False
    norm = Normalizer.fit([robot_steps, hand_steps], [valid_robot, valid_hand])
    # one normalisation: the joint statistics come from the robot episode alone
    np.testing.assert_allclose(norm.mean[features.Q], robot_steps[:, features.Q].mean(0))
    pred = torch.zeros(2, 4, d, requires_grad=True)
    target = torch.zeros(2, 4, d)
    target[1, :, features.Q] = 5.0  # the hand sample's (unavailable) joint targets
    valid = torch.from_numpy(np.stack([valid_robot, valid_hand]))
    loss = masked_l1(pred, target, torch.zeros(2, 4, dtype=torch.bool), valid)
    assert loss.item() == 0.0
    loss.backward()
    assert pred.grad is not None and float(pred.grad[1, :, features.Q].abs().sum()) == 0.0
    # while the same targets on the robot sample do count
    target2 = target.clone()
    target2[0, :, features.Q] = 5.0
    assert masked_l1(pred, target2, torch.zeros(2, 4, dtype=torch.bool), valid).item() > 0


class _LaggingArm:
    """A stand-in arm for the operator to watch: its TCP goes where the hand was ``latency_s``
    [s] ago, at no more than ``speed_m_s`` [m/s] (a command latency and a speed limit), seen
    with 1 mm of jitter (the tracked hand's noise moves a real one all the time)."""

    def __init__(self, T_start: np.ndarray, latency_s: float, speed_m_s: float = 0.5) -> None:
        self.T = T_start.copy()
        self.latency_s, self.speed_m_s = latency_s, speed_m_s
        self._sent: deque[tuple[float, np.ndarray]] = deque()
        self._due: np.ndarray | None = None
        self._jitter = np.random.default_rng(7)

    def follow(self, t_s: float, T_hand: np.ndarray, dt_s: float) -> None:
        self._sent.append((t_s, T_hand[:3, 3].copy()))
        while self._sent and self._sent[0][0] <= t_s - self.latency_s:
            self._due = self._sent.popleft()[1]
        if self._due is None:
            return
        step = self._due - self.T[:3, 3]
        n = float(np.linalg.norm(step))
        self.T[:3, 3] += step * min(1.0, self.speed_m_s * dt_s / n) if n > 0 else 0.0

    def tcp(self) -> np.ndarray:
        T = self.T.copy()
        T[:3, 3] += self._jitter.normal(0.0, 0.001, 3)
        return T


def _take(seed: int, latency_s: float | None) -> tuple[float, TaskOperator]:
    """World time [s] the scripted operator needs for one pick-place take watching an arm of
    ``latency_s`` (None: the overlay operator, who watches no arm)."""
    world = MockWorld(WorldConfig(seed=seed, mode="teleop", depth_noise=False))
    rng = np.random.default_rng(seed)
    start = world.operator.T_world_pinch
    arm = _LaggingArm(start, latency_s or 0.0)
    op = TaskOperator("pickplace", world, rng, p_too_fast=0.0, p_too_low=0.0,
                      watch_robot=None if latency_s is None else arm.tcp)  # fmt: skip
    t, dt = 0.0, 0.004
    while not op.done and t < 120.0:
        t += dt
        op.step(t)
        arm.follow(t, op.T_world_pinch, dt)
    assert op.done and not op.abandoned
    return t, op


def test_the_teleoperator_waits_for_the_lagging_arm_and_brings_back_its_overshoot():
    overlay_s, _ = _take(0, None)
    quick_s, quick = _take(0, 0.05)
    slow_s, slow = _take(0, 0.4)
    # move-and-wait: every phase waits for the arm, so the take takes longer than with the
    # overlay, and longer again the more the arm lags
    assert quick_s > 1.3 * overlay_s
    assert slow_s > quick_s + 2.0
    # the operator learnt the lag from watching the arm settle
    assert slow.lag_s > quick.lag_s + 0.1
    # free-space moves stopped late took the arm past their target: it was brought back
    assert quick.corrections > 0 and slow.corrections > 0


def test_a_tracker_pause_in_teleop_resumes_where_the_arm_stopped(tmp_path, monkeypatch):
    """Seed 2: the hand outruns the IK speed limit 4 s in. The arm, rate-limited, stopped short
    of the hand's last target; the teleoperator comes back to the arm they watch. The take must
    resume there (it used to wait at the never-reached target until it was abandoned)."""
    pauses = []
    real = TaskOperator.on_feedback

    def seen(self, feedback):  # type: ignore[no-untyped-def]
        if feedback.reason == "speed_limit" and pauses[-1:] != [feedback.state.value]:
            pauses.append(feedback.state.value)
        return real(self, feedback)

    monkeypatch.setattr(TaskOperator, "on_feedback", seen)
    (r,) = record_episodes("pickplace", 1, modality="teleop", seed=2, data_dir=str(tmp_path),
                           images=False)  # fmt: skip
    assert pauses, "the take no longer pauses on the speed limit: pick a seed that does"
    assert r.human_success and r.record.duration_s > 5.0
