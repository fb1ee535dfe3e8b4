"""The safety gate's hard limits (table plane, workspace box) and its step bound (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from core.environment import Environment, capsules_in_base
from core.ik import ik_solutions
from core.kinematics import joint_frames
from core.robot import DEFAULT_TCP, GRIPPER, LINK_CAPSULES, Q_HOME, QD_MAX
from core.safety import (
    SafetyConfig,
    SafetyGate,
    SafetyReason,
    finger_envelope,
    hard_limit_violation,
)

DT = 0.04
#: TCP pointing straight down in the base frame.
R_DOWN = np.diag([1.0, -1.0, -1.0])
TIP = GRIPPER.body_length + GRIPPER.finger_length - GRIPPER.tcp_depth  # fingertips below the TCP


def q_at(x: float, y: float, z_tcp: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_DOWN, (x, y, z_tcp)
    sols = ik_solutions(T, DEFAULT_TCP, q_ref=Q_HOME)
    return np.asarray(sols[int(np.argmin(np.abs(sols - Q_HOME).max(axis=1)))])


def test_fingers_below_the_table_top_are_refused_with_the_depth_in_the_detail() -> None:
    gate = SafetyGate(SafetyConfig(dt=DT))
    above = q_at(0.3, 0.0, TIP + 0.002)
    assert gate.check(above, above).ok
    gate.reset()
    below = q_at(0.3, 0.0, TIP - 0.008)
    d = gate.check(below, below)
    assert d.reason is SafetyReason.TABLE
    assert "8.0 mm below the table top" in d.detail and "finger" in d.detail
    raised = SafetyGate(SafetyConfig(dt=DT, table_z=0.01))  # a table top 1 cm above the mount
    assert raised.check(above, above).reason is SafetyReason.TABLE
    assert SafetyGate(SafetyConfig(dt=DT, table_z=None)).check(below, below).ok


def test_the_base_and_shoulder_standing_on_the_table_are_no_violation() -> None:
    p0, p1, r = capsules_in_base(Q_HOME)
    base = [c.name for c in LINK_CAPSULES].index("base")
    assert min(p0[base, 2], p1[base, 2]) - r[base] < 0.0  # the base capsule dips below z = 0
    assert hard_limit_violation(SafetyConfig(), Q_HOME) is None


def test_leaving_the_workspace_box_is_refused_naming_the_side() -> None:
    box = SafetyConfig(dt=DT, workspace_min=(-0.6, -0.35, -0.1), workspace_max=(0.6, 0.35, 0.8))
    inside, outside = q_at(0.3, 0.2, 0.15), q_at(0.3, 0.36, 0.15)
    assert SafetyGate(box).check(inside, inside).ok
    d = SafetyGate(box).check(outside, outside)
    assert d.reason is SafetyReason.WORKSPACE
    assert "outside the workspace box (y > 0.350 m" in d.detail, d.detail
    with pytest.raises(ValueError, match="both or neither"):
        SafetyConfig(workspace_min=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="below workspace_max"):
        SafetyConfig(workspace_min=(0.0, 0.0, 0.0), workspace_max=(1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="not capsules"):
        SafetyConfig(hard_limit_exempt=("pedestal",))


@pytest.mark.parametrize("speed_scale", [0.5, 1.0])
def test_a_target_leading_a_stuck_arm_is_refused_within_two_ticks_of_motion(
    speed_scale: float,
) -> None:
    """Commands creeping at 90 % of the speed limit while the arm does not move: each passes the
    speed check against the previous command, and the lead over the measured q is refused
    before it is twice what the base joint moves in one tick (the old fixed 0.25 rad passed
    2.2 ticks at full speed)."""
    c = SafetyConfig(dt=DT, speed_scale=speed_scale)
    gate = SafetyGate(c)
    q_now = Q_HOME.copy()
    step = np.zeros(6)
    step[0] = 0.9 * c.qd_max[0] * DT
    q, reason = q_now.copy(), None
    for _ in range(5):
        q = q + step
        d = gate.check(q, q_now)
        if not d.ok:
            reason = d.reason
            break
    assert reason is SafetyReason.STEP_LIMIT, reason
    lead = abs(q[0] - q_now[0])
    assert lead < 2 * c.qd_max[0] * DT <= 2 * QD_MAX[0] * DT
    assert np.allclose(c.max_deviation, c.qd_max * DT * c.lag_ticks)
    assert c.max_deviation[0] < 0.25


def test_finger_capsules_follow_the_opening_they_are_given() -> None:
    names = [c.name for c in LINK_CAPSULES]
    left, right = names.index("finger_left"), names.index("finger_right")
    full = capsules_in_base(Q_HOME)
    for opening in (0.0, 0.045, GRIPPER.stroke):
        p0, p1, r = capsules_in_base(Q_HOME, opening_m=opening)
        pads = np.linalg.norm(p0[left] - p0[right]) - r[left] - r[right]
        assert pads == pytest.approx(opening, abs=1e-9)
        assert np.allclose(p0[:left], full[0][:left]) and np.allclose(p1[:left], full[1][:left])
    assert np.allclose(capsules_in_base(Q_HOME, opening_m=GRIPPER.stroke)[0], full[0])
    with pytest.raises(ValueError, match="opening_m"):
        capsules_in_base(Q_HOME, opening_m=0.2)


def test_the_environment_is_checked_with_the_fingers_where_they_can_be() -> None:
    """A point 5.5 cm out along the closing axis at the finger pads: inside a fully open finger,
    clear of closed ones; the gate checks the opening it is given."""
    T = joint_frames(Q_HOME)[6]
    point = (T @ np.array([0.055, 0.0, GRIPPER.tcp_depth, 1.0]))[:3]
    env = Environment(point[None, :], grasp_zone_radius=0.0)
    assert env.query(Q_HOME, 0.0)[1]
    assert env.query(Q_HOME, 0.0, opening_m=GRIPPER.stroke)[1]
    clear, hit = env.query(Q_HOME, 0.0, opening_m=0.0)
    assert not hit and clear["finger_left"] > 0.005 and clear["finger_right"] > 0.005
    gate = SafetyGate(SafetyConfig(), environment=env)
    assert gate.check(Q_HOME, Q_HOME).reason is SafetyReason.ENVIRONMENT_COLLISION
    gate.reset()
    assert gate.check(Q_HOME, Q_HOME, opening_m=0.0).ok
    with pytest.raises(ValueError, match="opening_m"):
        env.query(Q_HOME, 0.0, opening_m=0.2)


def test_the_finger_envelope_is_narrow_only_for_fingers_closed_on_nothing() -> None:
    assert finger_envelope(0.0, True, 0.0, 0.04) == GRIPPER.stroke
    grow = GRIPPER.stroke * 0.04 / GRIPPER.full_stroke_s
    assert finger_envelope(0.0, False, 0.0, 0.04) == pytest.approx(grow)
    assert finger_envelope(0.01, False, 0.1, 0.04) == pytest.approx(
        0.01 * GRIPPER.stroke + GRIPPER.stroke * 0.14 / GRIPPER.full_stroke_s)
    assert finger_envelope(0.0, False, 0.5, 0.04) == GRIPPER.stroke  # capped
    assert finger_envelope(0.3, False, 0.0, 0.04) == GRIPPER.stroke  # closed on an object
