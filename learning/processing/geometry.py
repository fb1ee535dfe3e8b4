"""Where the robot and the operator's arm are, as capsules in world, and their red-line endpoints.

Robot: ``core.robot.LINK_CAPSULES`` at the recorded q. Operator: finger bones from the tracked
hand joints, a forearm and an upper arm from the wrist to a shoulder estimated from the head pose.
Head frame (tracking): x forward, y left, z up.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from core.kinematics import joint_frames
from core.robot import LINK_CAPSULES
from hal.types import HAND_JOINT_NAMES

FloatArray = NDArray[np.float64]
Segment = tuple[FloatArray, FloatArray, float]

#: Right shoulder relative to the head [m], in a frame with the head's yaw and z up:
#: a little behind, to the right, and below the eyes (adult average).
SHOULDER_IN_HEAD_YAW = np.array([-0.05, -0.18, -0.22])
FINGER_RADIUS = 0.011
PALM_RADIUS = 0.03
FOREARM_RADIUS = 0.04
UPPER_ARM_RADIUS = 0.05
#: Elbow sag below the wrist-shoulder midpoint [m] (the arm hangs a little).
ELBOW_DROP = 0.06

_J = {n: i for i, n in enumerate(HAND_JOINT_NAMES)}
_FINGERS = ("thumb", "index-finger", "middle-finger", "ring-finger", "pinky-finger")


def _transform(T: FloatArray, p: FloatArray) -> FloatArray:
    return np.asarray(T[:3, :3] @ np.asarray(p, np.float64) + T[:3, 3])


def robot_capsules(q: FloatArray, T_world_base: FloatArray) -> list[Segment]:
    """Every LINK_CAPSULE of the robot at joint angles q [rad], in world."""
    frames = joint_frames(q)
    out = []
    for c in LINK_CAPSULES:
        T = T_world_base @ frames[c.frame]
        out.append((_transform(T, np.asarray(c.p0)), _transform(T, np.asarray(c.p1)), c.radius))
    return out


def robot_red_line(q: FloatArray, T_world_base: FloatArray, T_tool0_tcp: FloatArray) -> Segment:
    """End effector (TCP) -> third-last joint (wrist 1, DH frame 3 origin), in world."""
    frames = joint_frames(q)
    ee = (T_world_base @ frames[6] @ T_tool0_tcp)[:3, 3]
    j = (T_world_base @ frames[3])[:3, 3]
    return ee, j, 0.0


def shoulder_from_head(T_world_head: FloatArray) -> FloatArray:
    """Estimated right shoulder position [m, world] from the head pose (yaw only)."""
    fwd = T_world_head[:3, 0].copy()
    fwd[2] = 0.0
    n = np.linalg.norm(fwd)
    fwd = fwd / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])
    left = np.cross([0.0, 0.0, 1.0], fwd)
    R = np.stack([fwd, left, [0.0, 0.0, 1.0]], axis=1)
    return np.asarray(T_world_head[:3, 3] + R @ SHOULDER_IN_HEAD_YAW)


def human_red_line(wrist: FloatArray, T_world_head: FloatArray) -> Segment:
    """Wrist -> estimated shoulder, in world."""
    return np.asarray(wrist, np.float64), shoulder_from_head(T_world_head), 0.0


def hand_arm_capsules(joints: FloatArray, T_world_head: FloatArray) -> list[Segment]:
    """Finger bones, palm, forearm and upper arm as capsules in world.

    joints: (25, 3) hand joint positions [m, world] in HAND_JOINT_NAMES order; NaN joints skipped.
    """
    j = np.asarray(joints, np.float64)
    out: list[Segment] = []

    def add(a: int, b: int, r: float) -> None:
        if np.all(np.isfinite(j[a])) and np.all(np.isfinite(j[b])):
            out.append((j[a], j[b], r))

    for finger in _FINGERS:
        chain = [i for n, i in _J.items() if n.startswith(finger)]
        add(_J["wrist"], chain[0], PALM_RADIUS if finger != "thumb" else FINGER_RADIUS)
        for a, b in itertools.pairwise(chain):
            add(a, b, FINGER_RADIUS)
    wrist = j[_J["wrist"]]
    if np.all(np.isfinite(wrist)):
        shoulder = shoulder_from_head(T_world_head)
        elbow = 0.5 * (wrist + shoulder) - np.array([0.0, 0.0, ELBOW_DROP])
        out.append((wrist, elbow, FOREARM_RADIUS))
        out.append((elbow, shoulder, UPPER_ARM_RADIUS))
    return out
