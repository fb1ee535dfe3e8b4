"""Scenario tests of the feasibility monitor: every reason, the realign rule, the events."""

from __future__ import annotations

import numpy as np
import pytest

from core.collision import Environment
from core.feasibility import (
    FeasibilityConfig,
    FeasibilityEvent,
    FeasibilityMonitor,
    FeasibilityReason,
    FeasibilityState,
)
from core.kinematics import fk
from core.robot import DEFAULT_TCP, GRIPPER, Q_HOME, QD_MAX

DT = 11_000_000  # ~90 Hz [ns]
TRACKING, INFEASIBLE, AWAITING = (FeasibilityState.TRACKING, FeasibilityState.INFEASIBLE,
                                  FeasibilityState.AWAITING_REALIGN)


class Clock:
    def __init__(self) -> None:
        self.t = 1_000_000_000

    def __call__(self, dt: int = DT) -> int:
        self.t += dt
        return self.t


def _pose(q: np.ndarray) -> np.ndarray:
    return fk(q, DEFAULT_TCP)


def _walk(mon: FeasibilityMonitor, clock: Clock, q0: np.ndarray, q1: np.ndarray,
          n: int, dt: int = DT):  # type: ignore[no-untyped-def]
    """Step along the joint-space line q0 -> q1; return (results, the q of each target)."""
    out, qs = [], []
    for s in np.linspace(0.0, 1.0, n):
        q = (1 - s) * q0 + s * q1
        qs.append(q)
        out.append(mon.step(_pose(q), clock(dt)))
    return out, qs


def _first_infeasible(results):  # type: ignore[no-untyped-def]
    return next(i for i, r in enumerate(results) if r.state is not TRACKING)


def _check_pause(results, qs, reason: FeasibilityReason, t_first: int | None = None):  # type: ignore[no-untyped-def]
    i = _first_infeasible(results)
    r = results[i]
    assert r.state is INFEASIBLE and r.reason is reason and not r.recording_allowed
    assert len(r.events) == 1
    ev = r.events[0]
    assert (ev.from_state, ev.to_state, ev.reason) == (TRACKING, INFEASIBLE, reason)
    assert i > 0, "the walk must start feasible"
    # the robot holds the last valid configuration
    np.testing.assert_allclose(r.q, qs[i - 1], atol=1e-9)
    return i


def test_tracking_follows_the_hand_and_allows_recording() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    q1 = Q_HOME + np.array([0.3, 0.2, -0.2, 0.1, 0.2, 0.4])
    results, qs = _walk(mon, clock, Q_HOME, q1, 40)
    for r, q in zip(results, qs, strict=True):
        assert r.state is TRACKING and r.recording_allowed and r.reason is None
        assert r.events == () and r.realign_distance is None
        np.testing.assert_allclose(r.q, q, atol=1e-9)
        assert r.n_solutions in (2, 4, 6, 8) and 0 <= r.solution_index < r.n_solutions


def test_unreachable_then_awaiting_realign_then_tracking_with_events() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    held = mon.step(_pose(Q_HOME), clock())
    far = _pose(Q_HOME)
    far[:3, 3] = (0.9, 0.0, 0.3)
    r = mon.step(far, t_far := clock())
    assert r.state is INFEASIBLE and r.reason is FeasibilityReason.UNREACHABLE
    assert r.events == (FeasibilityEvent(t_far, TRACKING, INFEASIBLE,
                                         FeasibilityReason.UNREACHABLE),)
    np.testing.assert_allclose(r.q, held.q)
    assert r.realign_distance == pytest.approx(np.linalg.norm(far[:3, 3] - _pose(Q_HOME)[:3, 3]))
    # still unreachable: no new event, still held
    assert mon.step(far, clock()).events == ()
    # reachable again but 10 cm away from the held pose: waiting for the hand to come back
    near = _pose(Q_HOME)
    near[:3, 3] += (0.1, 0.0, 0.0)
    r = mon.step(near, t_near := clock())
    assert r.state is AWAITING and not r.recording_allowed
    assert r.events == (FeasibilityEvent(t_near, INFEASIBLE, AWAITING,
                                         FeasibilityReason.UNREACHABLE),)
    np.testing.assert_allclose(r.q, held.q)
    # within tolerance in position but turned 0.5 rad: not yet
    turned = _pose(Q_HOME + np.array([0, 0, 0, 0, 0, 0.5]))
    assert mon.step(turned, clock()).state is AWAITING
    # back within 1 cm: tracking resumes, recording allowed, one event
    back = _pose(Q_HOME)
    back[:3, 3] += (0.01, 0.0, 0.0)
    r = mon.step(back, t_back := clock())
    assert r.state is TRACKING and r.recording_allowed and r.reason is None
    assert r.events == (FeasibilityEvent(t_back, AWAITING, TRACKING,
                                         FeasibilityReason.UNREACHABLE),)
    np.testing.assert_allclose(_pose(r.q), back, atol=1e-9)


def test_returning_straight_to_the_held_pose_passes_through_awaiting() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    mon.step(_pose(Q_HOME), clock())
    far = np.eye(4)
    far[:3, 3] = (0.0, 0.0, 2.0)
    mon.step(far, clock())
    r = mon.step(_pose(Q_HOME), clock())
    assert [(e.from_state, e.to_state) for e in r.events] == [(INFEASIBLE, AWAITING),
                                                             (AWAITING, TRACKING)]
    assert r.state is TRACKING


def _hold_home(mon: FeasibilityMonitor, clock: Clock) -> None:
    """Track Q_HOME, then hold it (stale link): AWAITING_REALIGN on the next feasible target."""
    mon.step(_pose(Q_HOME), clock())
    mon.force_infeasible(FeasibilityReason.STALE, clock())


def test_realign_waits_until_resuming_is_no_jump() -> None:
    """Inside the pose tolerance is not enough: the shown q stays held until the target's
    solution is a step tracking would allow, so resuming never jumps the arm."""
    mon, clock = FeasibilityMonitor(), Clock()
    _hold_home(mon, clock)
    # wrist 3 turned 0.2 rad: within the 0.25 rad tolerance, but more than one 11 ms step
    r = mon.step(_pose(Q_HOME + np.array([0, 0, 0, 0, 0, 0.2])), clock())
    assert r.state is AWAITING and not r.recording_allowed
    np.testing.assert_allclose(r.q, Q_HOME, atol=1e-9)
    cfg = FeasibilityConfig()
    limit = QD_MAX * (DT * 1e-9) * cfg.speed_tolerance
    shown = [r.q]
    for a in np.linspace(0.2, 0.0, 9)[1:]:  # the hand turns back gradually
        r = mon.step(_pose(Q_HOME + np.array([0, 0, 0, 0, 0, a])), clock())
        assert np.all(np.abs(r.q - shown[-1]) <= limit + 1e-12)
        shown.append(r.q)
    assert r.state is TRACKING and r.recording_allowed
    resumed = next(i for i, q in enumerate(shown) if not np.allclose(q, Q_HOME))
    assert 0.0 < shown[resumed][5] - Q_HOME[5] <= limit[5]


def test_realign_step_stays_one_frame_after_a_gap() -> None:
    """After a long gap (stale link) the resuming step is still bounded by one nominal sample
    (realign_step_s), not by the gap; the pose tolerance applies however slow the stream."""
    target = _pose(Q_HOME + np.array([0, 0, 0, 0, 0, 0.2]))
    mon, clock = FeasibilityMonitor(), Clock()
    _hold_home(mon, clock)
    assert mon.step(target, clock(2_000_000_000)).state is AWAITING  # > one 72 Hz step
    loose, clock = FeasibilityMonitor(config=FeasibilityConfig(realign_step_s=0.1)), Clock()
    _hold_home(loose, clock)
    assert loose.step(target, clock(100_000_000)).state is TRACKING  # 0.2 rad in 0.1 s is fine
    loose.force_infeasible(FeasibilityReason.STALE, clock())
    turned = _pose(Q_HOME + np.array([0, 0, 0, 0, 0, 0.8]))  # outside the 0.25 rad tolerance
    assert loose.step(turned, clock(1_000_000_000)).state is AWAITING
    with pytest.raises(ValueError, match="realign_step_s"):
        FeasibilityConfig(realign_step_s=0.0)


def test_realign_within_millimetres_resumes_whatever_the_joint_step() -> None:
    """A hand back within resume_position_tol / resume_orientation_tol on the held branch
    resumes even when the joint step beats the speed limit (tremor near a singularity)."""
    far = np.eye(4)
    far[:3, 3] = (0.0, 0.0, 2.0)
    for shift, expected in ((0.003, TRACKING), (0.013, AWAITING)):
        mon, clock = FeasibilityMonitor(), Clock()
        mon.step(_pose(Q_HOME), clock())
        mon.step(far, clock())  # unreachable: held at Q_HOME
        nudged = _pose(Q_HOME)
        nudged[:3, 3] += (shift, 0.0, 0.0)
        r = mon.step(nudged, clock(1_000_000))  # 1 ms later: the joint step is too fast
        assert r.state is expected, shift
        if expected is TRACKING:
            np.testing.assert_allclose(_pose(r.q), nudged, atol=1e-9)


def test_joint_limit() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    start = Q_HOME.copy()
    start[0] = 2 * np.pi - 0.05
    mon.reset(start)
    results, qs = _walk(mon, clock, start, start + np.array([0.1, 0, 0, 0, 0, 0]), 11)
    i = _check_pause(results, qs, FeasibilityReason.JOINT_LIMIT)
    assert qs[i][0] > 2 * np.pi >= qs[i - 1][0]


@pytest.mark.parametrize(
    ("start", "end"),
    [
        pytest.param([0.3, -1.0, 1.2, -0.5, 0.3, 0.4], [0.3, -1.0, 1.2, -0.5, 0.0, 0.4],
                     id="wrist"),
        pytest.param([0.3, -1.4, 0.4, -0.5, 1.0, 0.4], [0.3, -1.4, 0.0, -0.5, 1.0, 0.4],
                     id="elbow"),
        pytest.param([0.3, -1.5708, -0.6, 2.0, 1.0, 0.4], [0.3, -1.5708, -0.1, 1.4188, 1.0, 0.4],
                     id="shoulder"),
    ],
)
def test_singularity(start: list[float], end: list[float]) -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    mon.reset(np.array(start))
    results, qs = _walk(mon, clock, np.array(start), np.array(end), 40, dt=50_000_000)
    _check_pause(results, qs, FeasibilityReason.SINGULARITY)


def test_self_collision() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    start = np.array([0.0, -1.2, 1.6, -2.0, 1.0, 0.0])
    folded = np.array([0.0, -1.2, 2.9, -2.0, 1.0, 0.0])
    mon.reset(start)
    results, qs = _walk(mon, clock, start, folded, 30, dt=50_000_000)
    _check_pause(results, qs, FeasibilityReason.SELF_COLLISION)


def test_environment_collision_and_clearance() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    # a block of points whose top is 11 cm under the TCP at home (the tool points down)
    tip = _pose(Q_HOME)[:3, 3]
    g = np.mgrid[-0.1:0.1:0.01, -0.1:0.1:0.01, -0.05:0.0:0.01].reshape(3, -1).T
    mon.set_environment(Environment(g + tip - (0.0, 0.0, 0.1)))
    r0 = mon.step(_pose(Q_HOME), clock())
    assert r0.state is TRACKING
    # fingertips reach 1 cm past the TCP: 10 cm to go (sampled: at most voxel/2 high)
    fingertip_past_tcp = GRIPPER.body_length + GRIPPER.finger_length - GRIPPER.tcp_depth
    assert r0.clearance["finger_left"] == pytest.approx(0.11 - fingertip_past_tcp, abs=0.005)
    qs, results = [], []
    for dz in np.linspace(0.0, 0.12, 25):
        T = _pose(Q_HOME)
        T[2, 3] -= dz
        results.append(mon.step(T, clock(50_000_000)))
        qs.append(results[-1].q)
    i = _first_infeasible(results)
    r = results[i]
    assert r.reason is FeasibilityReason.ENVIRONMENT_COLLISION
    np.testing.assert_allclose(r.q, qs[i - 1])
    assert min(results[i - 1].clearance.values()) >= 0.0
    mon.set_environment(None)
    assert mon.step(_pose(r.q), clock()).clearance == {}


def test_speed_limit_depends_on_the_sample_interval() -> None:
    jump = Q_HOME + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    mon, clock = FeasibilityMonitor(), Clock()
    mon.step(_pose(Q_HOME), clock())
    r = mon.step(_pose(jump), clock(DT))  # 0.3 rad in 11 ms > 2 pi rad/s * 11 ms * 1.5
    assert r.state is INFEASIBLE and r.reason is FeasibilityReason.SPEED_LIMIT
    np.testing.assert_allclose(r.q, Q_HOME, atol=1e-9)
    slow, clock2 = FeasibilityMonitor(), Clock()
    slow.step(_pose(Q_HOME), clock2())
    assert slow.step(_pose(jump), clock2(100_000_000)).state is TRACKING


def test_stale_is_forced_and_realigns_like_any_other_reason() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    mon.step(_pose(Q_HOME), clock())
    r = mon.force_infeasible(FeasibilityReason.STALE, t := clock())
    assert r.state is INFEASIBLE and r.reason is FeasibilityReason.STALE
    assert r.events == (FeasibilityEvent(t, TRACKING, INFEASIBLE, FeasibilityReason.STALE),)
    assert mon.force_infeasible(FeasibilityReason.STALE, clock()).events == ()
    r = mon.step(_pose(Q_HOME), clock())
    assert r.state is TRACKING and [e.reason for e in r.events] == [FeasibilityReason.STALE] * 2


def test_next_solution_cycles_branches_for_the_same_pose() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    r = mon.step(_pose(Q_HOME), clock())
    seen = {r.solution_index}
    pose = _pose(r.q)
    for _ in range(r.n_solutions + 1):
        r = mon.next_solution(clock.t)
        np.testing.assert_allclose(_pose(r.q), pose, atol=1e-9)
        assert r.state is TRACKING and r.events == ()
        seen.add(r.solution_index)
    # every branch that is feasible (collision-free, not singular) was offered
    assert 2 <= len(seen) <= 8
    # the chosen branch is kept while the hand moves on
    index = r.solution_index
    moved = pose.copy()
    moved[:3, 3] += (0.005, 0.0, 0.0)
    assert mon.step(moved, clock(50_000_000)).solution_index == index


def test_bad_input_raises_value_error() -> None:
    mon, clock = FeasibilityMonitor(), Clock()
    with pytest.raises(ValueError, match="finite"):
        mon.step(np.full((4, 4), np.nan), clock())
    with pytest.raises(ValueError, match="4x4"):
        mon.step(np.eye(3), clock())
    with pytest.raises(ValueError, match="rotation"):
        mon.step(np.diag([1.0, 2.0, 1.0, 1.0]), clock())
    mon.step(_pose(Q_HOME), t := clock())
    with pytest.raises(ValueError, match="advance"):
        mon.step(_pose(Q_HOME), t)
    with pytest.raises(ValueError, match="integer"):
        mon.step(_pose(Q_HOME), 1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="limits"):
        mon.reset(np.array([7.0, 0, 0, 0, 1.0, 0]))
    with pytest.raises(ValueError, match="FeasibilityReason"):
        mon.force_infeasible("stale", clock())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="speed_tolerance"):
        FeasibilityConfig(speed_tolerance=0.0)
    with pytest.raises(ValueError, match="Environment"):
        mon.set_environment(np.zeros((3, 3)))  # type: ignore[arg-type]


def test_table_plane_from_calibration_is_an_environment_collision() -> None:
    # the table top 12 cm under the TCP at home, known from calibration; no depth cloud at all
    # (an object hides the table there): fingertips reach 1 cm past the TCP
    tip_z = float(_pose(Q_HOME)[2, 3])
    mon, clock = FeasibilityMonitor(config=FeasibilityConfig(table_z=tip_z - 0.12)), Clock()
    plain = FeasibilityMonitor()
    assert mon.step(_pose(Q_HOME), clock()).state is TRACKING
    qs, results = [], []
    for dz in np.linspace(0.0, 0.14, 29):
        T = _pose(Q_HOME)
        T[2, 3] -= dz
        results.append(mon.step(T, clock(50_000_000)))
        qs.append(results[-1].q)
        assert plain.step(T, clock.t).state is TRACKING  # without the plane nothing stops it
    i = _first_infeasible(results)
    assert results[i].reason is FeasibilityReason.ENVIRONMENT_COLLISION
    # it stops where the fingertips (radius included) would touch the plane: dz ~ 11 cm
    assert 0.105 <= float(np.linspace(0.0, 0.14, 29)[i]) <= 0.12
    np.testing.assert_allclose(results[i].q, qs[i - 1])
    with pytest.raises(ValueError, match="table_z"):
        FeasibilityConfig(table_z=float("nan"))
    with pytest.raises(ValueError, match="table_exempt_links"):
        FeasibilityConfig(table_z=0.0, table_exempt_links=("plinth",))


def test_hold_at_moves_the_realign_target_to_the_given_arm() -> None:
    """Teleoperation: the arm stopped short of the hand's last target, and the operator comes
    back to the arm. hold_at makes that the pose to come back to; the old target no longer is."""
    clock = Clock()
    mon = FeasibilityMonitor()
    q0 = Q_HOME.copy()
    mon.step(_pose(q0), clock())
    ahead = q0 + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0])  # a jump: over the speed limit
    r = mon.step(_pose(ahead), clock())
    assert r.state is INFEASIBLE and r.reason is FeasibilityReason.SPEED_LIMIT
    arm = q0 + np.array([-0.15, 0.05, 0.0, 0.0, 0.0, 0.0])  # where the real arm stopped
    mon.hold_at(arm)
    assert np.allclose(mon.step(_pose(q0), clock()).q, arm)  # the old held pose: no resume
    assert mon.state is not TRACKING
    for _ in range(3):
        r = mon.step(_pose(arm), clock())
    assert r.state is TRACKING and np.allclose(r.q, arm, atol=1e-6)
    # while tracking it changes nothing
    mon.hold_at(q0)
    assert np.allclose(mon.step(_pose(arm), clock()).q, arm, atol=1e-6)
    mon.step(_pose(ahead), clock())
    assert mon.state is not TRACKING
    with pytest.raises(ValueError, match="joint limits"):
        mon.hold_at(np.full(6, 10.0))
