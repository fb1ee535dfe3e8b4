"""The scripted operator whatever the console answers: every take ends (finished or abandoned).

Simulated world time only (the world is stepped explicitly); deterministic per seed.
"""

from __future__ import annotations

import collections
from collections.abc import Callable

import numpy as np
import pytest

from core.feasibility import FeasibilityConfig, FeasibilityMonitor, FeasibilityState
from core.ik import ik_solutions
from core.robot import DEFAULT_TCP, Q_HOME
from hal.mock.operator import ABANDON_AFTER_S, TaskOperator
from hal.mock.operator_plan import REST_PINCH_XYZ
from hal.mock.replay import ENV_MARGIN_M, initial_q, table_environment, tcp_target
from hal.mock.world import MockWorld, WorldConfig
from hal.types import Feedback, FeedbackState, RecordingState

#: A take without trouble lasts 10-25 s of world time; giving up and going home adds a few.
TAKE_BOUND_S = ABANDON_AFTER_S + 30.0
#: Home joint angles [rad] whose TCP the adversarial consoles claim to hold.
Q_HELD = np.array(Q_HOME, dtype=np.float64)

Console = Callable[[MockWorld, int], Feedback]


def _world(seed: int, task: str = "pickplace", too_fast: float = 0.0) -> MockWorld:
    return MockWorld(WorldConfig(task=task, seed=seed, depth_noise=False, p_too_fast=too_fast,
                                 p_too_low=0.0))  # fmt: skip


def _recording(op: TaskOperator) -> RecordingState:
    return RecordingState.RECORDING if op.recording_started else RecordingState.IDLE


def tracking_first(trouble: Console, samples: int = 200) -> Console:
    """Tracking for the first ``samples`` samples (Y gets pressed), then ``trouble``."""

    def console(world: MockWorld, k: int) -> Feedback:
        if k < samples:
            return Feedback(FeedbackState.TRACKING, recording=_recording(world.operator))
        return trouble(world, k)

    return console


def stuck_awaiting_a_millimetre_away() -> Console:
    """Awaiting realign for good, the held pose 1 mm from where the hand first was told."""
    held: list[np.ndarray] = []

    def console(world: MockWorld, k: int) -> Feedback:
        if not held:
            T = world.operator.T_world_pinch.copy()
            T[:3, 3] += (0.001, 0.0, 0.0)
            held.append(T)
        return Feedback(FeedbackState.AWAITING_REALIGN, reason="speed_limit",
                        held_T_track_tcp=held[0], recording=RecordingState.PAUSED)  # fmt: skip

    return console


def stuck_infeasible_self_collision() -> Console:
    """Infeasible (self collision) for good, the robot drawn at home."""

    def console(world: MockWorld, k: int) -> Feedback:
        return Feedback(FeedbackState.INFEASIBLE, q=Q_HELD, reason="self_collision",
                        T_track_base=world.T_world_base,
                        recording=RecordingState.PAUSED)  # fmt: skip

    return console


def alternating() -> Console:
    """Tracking, awaiting realign and infeasible in turn, one per sample."""
    states = [FeedbackState.TRACKING, FeedbackState.AWAITING_REALIGN, FeedbackState.INFEASIBLE]

    def console(world: MockWorld, k: int) -> Feedback:
        return Feedback(states[k % 3], q=Q_HELD, T_track_base=world.T_world_base,
                        recording=_recording(world.operator))  # fmt: skip

    return console


def always_stale() -> Console:
    def console(world: MockWorld, k: int) -> Feedback:
        return Feedback(FeedbackState.STALE, recording=_recording(world.operator))

    return console


def random_states(seed: int) -> Console:
    """Every documented state in random stretches of 1-150 samples, with and without poses."""
    rng = np.random.default_rng(seed)
    current: list[Feedback] = []
    left = [0]

    def console(world: MockWorld, k: int) -> Feedback:
        if left[0] == 0:
            state = FeedbackState(rng.choice([s.value for s in FeedbackState]))
            with_pose = bool(rng.random() < 0.5)
            current[:] = [Feedback(state, q=Q_HELD if with_pose else None,
                                   T_track_base=world.T_world_base if with_pose else None,
                                   recording=RecordingState(rng.choice(["idle", "recording",
                                                                        "paused"])))]  # fmt: skip
            left[0] = int(rng.integers(1, 150))
        left[0] -= 1
        return current[0]

    return console


def play_take(world: MockWorld, console: Console) -> tuple[bool, bool]:
    """Step the world at the headset rate, answering every sample; returns (Y seen, X seen
    after Y). Fails if the take does not end within TAKE_BOUND_S of world time."""
    period = 1.0 / world.config.headset_rate_hz
    t_end = world.t_ns * 1e-9 + TAKE_BOUND_S
    y_seen = x_after_y = False
    k = 0
    while not world.operator.done:
        assert world.t_ns * 1e-9 < t_end, f"take still going in phase {world.operator.phase}"
        world.step(period)
        controller = world.headset_sample().controller
        y_seen |= controller.y
        x_after_y |= y_seen and controller.x
        world.operator.on_feedback(console(world, k))
        k += 1
    return y_seen, x_after_y


@pytest.mark.parametrize(
    "make_console",
    [stuck_awaiting_a_millimetre_away, stuck_infeasible_self_collision, alternating],
    ids=["awaiting-1mm", "infeasible-self-collision", "alternating"],
)
def test_a_take_stuck_in_trouble_is_abandoned_home_with_x(make_console: Callable[[], Console]):
    world = _world(seed=3)
    y_seen, x_after_y = play_take(world, tracking_first(make_console()))
    op = world.operator
    assert op.done and op.abandoned and op.phase == "done"
    assert op.not_tracking_s >= ABANDON_AFTER_S
    assert y_seen and x_after_y  # the recording it started is ended
    assert np.linalg.norm(op.T_world_pinch[:3, 3] - REST_PINCH_XYZ) < 0.01  # hand back home


def test_operator_survives_stale_feedback_and_finishes_the_take():
    world = _world(seed=4)
    y_seen, x_after_y = play_take(world, always_stale())
    op = world.operator
    assert op.done and not op.abandoned and y_seen and x_after_y
    assert op.realign_count == 0  # no robot to go back to while the link is stale
    assert world.success()


def test_every_state_in_random_order_take_after_take():
    world = _world(seed=5)
    for take in range(3):
        if take:
            world.reset(world.seed + 1)
        y_seen, x_after_y = play_take(world, random_states(take))
        assert world.operator.done and (x_after_y or not y_seen), f"take {take}"


def test_abandoning_before_y_presses_no_x():
    world = _world(seed=6)
    world.operator.abandon_after_s = 0.2  # gives up while getting ready, before pressing Y
    y_seen, x_seen = play_take(
        world,
        lambda w, k: Feedback(FeedbackState.INFEASIBLE, q=Q_HELD, T_track_base=w.T_world_base),
    )
    assert world.operator.abandoned and not y_seen and not x_seen
    assert not world.operator.recording_started


@pytest.mark.parametrize(("task", "seed"), [("pickplace", 0), ("stack", 2)])
def test_realign_lands_under_the_engines_tolerance_without_a_held_pose(task: str, seed: int):
    """The engine's feedback carries q and T_track_base but no held pose, and reaches the
    headset three samples late: the operator must come back to the TCP drawn at q, close
    enough for core.feasibility to resume (resume_position_tol / orientation tol), not to
    where its hand was when the late 'tracking' arrived (it sat 'awaiting realign' for good)."""
    world = _world(seed, task, too_fast=1.0)
    monitor = FeasibilityMonitor(config=FeasibilityConfig(environment_margin=ENV_MARGIN_M))
    monitor.set_environment(table_environment(world.T_world_base))
    period = 1.0 / world.config.headset_rate_hz
    in_flight: collections.deque[Feedback] = collections.deque()
    pauses = resumes = 0
    started = False
    last_seq = -1
    while not world.operator.done:
        assert world.t_ns * 1e-9 < TAKE_BOUND_S
        world.step(period)
        sample = world.headset_sample()
        if sample.seq == last_seq:  # the headset's grid is not the stepping grid
            continue
        last_seq = sample.seq
        T = tcp_target(world, sample)
        if not started:
            if len(ik_solutions(T, DEFAULT_TCP, q_ref=Q_HOME)) == 0:
                continue
            monitor.reset(initial_q(T))
            started = True
        res = monitor.step(T, sample.t_ns)
        pauses += sum(e.to_state is FeasibilityState.INFEASIBLE for e in res.events)
        resumes += sum(e.to_state is FeasibilityState.TRACKING for e in res.events)
        in_flight.append(Feedback(FeedbackState(res.state.value), q=res.q,
                                  T_track_base=world.T_world_base,
                                  recording=_recording(world.operator)))  # fmt: skip
        if len(in_flight) > 3:
            world.operator.on_feedback(in_flight.popleft())
    assert pauses >= 1 and resumes == pauses  # the too-fast carry paused, and every pause ended
    assert not world.operator.abandoned and world.success()
