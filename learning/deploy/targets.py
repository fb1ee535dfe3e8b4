"""Action chunk -> joint targets: the joint actions, or the pose actions through IK.

A policy trained only on hand-only data has no joint actions; its TCP poses are turned into joint
targets by IK, each on the solution nearest the previous one. A pose without an IK solution gives
NaN, which the safety gate refuses (the robot stops) rather than guessing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from core.ik import ik_solutions
from learning import features
from learning.deploy.policy import Observation, T_base_frame

FloatArray = NDArray[np.float64]


def nearest_ik(T_base_tcp: FloatArray, T_tool0_tcp: FloatArray,
               q_ref: FloatArray) -> FloatArray | None:  # fmt: skip
    """The IK solution [rad] for the TCP pose ``T_base_tcp`` (4x4, base frame) nearest ``q_ref``
    (largest joint difference), or None when the pose is out of reach."""
    sols = ik_solutions(T_base_tcp, T_tool0_tcp, q_ref)
    if not len(sols):
        return None
    return np.asarray(sols[int(np.argmin(np.abs(sols - q_ref).max(axis=1)))], np.float64)


def joint_targets(chunk: FloatArray, obs: Observation | None = None) -> FloatArray:
    """(h, 16) actions -> (h, 7) [q (6) rad, gripper opening] from the joint actions."""
    return np.hstack([chunk[:, features.Q], chunk[:, features.GRIPPER : features.GRIPPER + 1]])


def pose_targets(chunk: FloatArray, obs: Observation, pose_frame: str = "base") -> FloatArray:
    """(h, 16) actions -> (h, 7) by IK of the TCP poses, starting from the observed q. The poses
    are in ``pose_frame`` (the policy's), taken to the base frame with the live calibration.
    Raises ValueError naming the first pose with no IK solution (the loop stops on it)."""
    T_base_f = T_base_frame(obs, pose_frame)
    q_prev = np.asarray(obs.robot.q, np.float64)
    out = np.full((len(chunk), 7), np.nan)
    for k, row in enumerate(chunk):
        T_base_tcp = T_base_f @ features.pose_from_vector(row)
        q = nearest_ik(T_base_tcp, obs.T_tool0_tcp, q_prev)
        if q is None:
            x, y, z = T_base_tcp[:3, 3]
            raise ValueError(
                f"the policy's TCP pose {k + 1} of {len(chunk)} in its chunk has no IK solution: "
                f"({x:.3f}, {y:.3f}, {z:.3f}) m in the base frame is out of the arm's reach "
                "(a wrong calibration, or a policy far from its data; --actions joint commands "
                "its joints instead)"
            )
        q_prev = q
        out[k, :6] = q_prev
        out[k, 6] = row[features.GRIPPER]
    return out
