"""The vector layout of one step: what the policy observes and what one action step is.

Both are ``[q (6) rad, p_F_tcp (3) m, R_F_tcp as 6-D (first two columns, 6), gripper (1)]``
(16 floats): the joint configuration, the TCP pose in the dataset's pose frame F and the gripper.
The gripper entry is the binary gripper *command* (1 = open, 0 = closed) in datasets with
``gripper: command`` (the default): a demonstrator's hand closes to the object's width on the
hand's own scale while a gripper's fingers stop at it on theirs (a 4.5 cm block: hand opening
0.40, mock gripper reading 0.69), so a measured opening means different things in recordings and
at deployment, while the command means the same. Older datasets (``opening``) hold the recorded
continuous opening in [0, 1]. F is the external camera's optical frame (``camera``, the default)
or the robot base frame (``base``). In the camera frame a pose means the same place in the
external image whatever the robot's base pose was in that recording; in the base frame the policy
would have to guess the base pose, which it cannot see (the robot is masked out of the images).
The observation at step t is the vector at t; the action chunk at t is the vectors at t+1 .. t+h.
The continuous 6-D rotation (Zhou et al. 2019) avoids quaternion sign flips. Hand-only episodes
have no joint angles: those entries are 0 and marked unavailable.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from core.robot import JOINT_NAMES

FloatArray = NDArray[np.float64]

NAMES: tuple[str, ...] = (
    *(f"q_{n}" for n in JOINT_NAMES),
    "tcp_x",
    "tcp_y",
    "tcp_z",
    "tcp_r11",
    "tcp_r21",
    "tcp_r31",
    "tcp_r12",
    "tcp_r22",
    "tcp_r32",
    "gripper",
)
DIM = len(NAMES)
Q = slice(0, 6)
POS = slice(6, 9)
ROT = slice(9, 15)
GRIPPER = 15

#: Frames the TCP pose of a step vector can be expressed in (see the module docstring).
POSE_FRAMES = ("camera", "base")

#: What the gripper entry of a step vector holds (see the module docstring).
GRIPPER_FEATURES = ("command", "opening")

#: How the TCP positions of an action chunk are expressed: in the pose frame (``absolute``) or
#: as offsets from the observed TCP position (``relative``; rotation, joints and gripper stay
#: absolute). A relative target near the object is a small offset the images show locally
#: (gripper line end next to the object), which a convolutional backbone reads the same way
#: anywhere in the image; an absolute one must be read off the object's place in the image.
#: Measured on the mock pick-place task it did worse closed loop (docs/learning.md), so the
#: presets use ``absolute``.
ACTION_POSITIONS = ("absolute", "relative")

#: Which dims a step has, by whether joint angles were recorded.
VALID_WITH_JOINTS = np.ones(DIM, dtype=bool)
VALID_POSE_ONLY = np.array([False] * 6 + [True] * 10)


def step_vector(q: FloatArray | None, T_frame_tcp: FloatArray, gripper: float) -> FloatArray:
    """Encode one step; q [rad] (6,) or None (hand-only), T_frame_tcp 4x4 [m] (TCP in the pose
    frame), gripper in [0, 1] (the binary command or the opening, see the module docstring)."""
    v = np.zeros(DIM)
    if q is not None:
        v[Q] = q
    v[POS] = T_frame_tcp[:3, 3]
    v[ROT] = T_frame_tcp[:3, :2].T.reshape(6)
    v[GRIPPER] = gripper
    return v


def rotation_from_6d(r6: FloatArray) -> FloatArray:
    """Nearest rotation to the two columns in ``r6`` (6,) by Gram-Schmidt -> (3, 3)."""
    a, b = np.asarray(r6[:3], float), np.asarray(r6[3:6], float)
    x = a / max(np.linalg.norm(a), 1e-9)
    b = b - x * (x @ b)
    y = b / max(np.linalg.norm(b), 1e-9)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def check_pose_frame(name: str) -> str:
    """``name`` if it is a pose frame; ValueError naming the valid ones otherwise."""
    if name not in POSE_FRAMES:
        raise ValueError(f"unknown pose frame {name!r}; valid: {', '.join(POSE_FRAMES)}")
    return name


def T_base_frame(pose_frame: str, T_base_cam: FloatArray | None) -> FloatArray:
    """The pose frame's pose in the robot base frame (4x4): the camera's for ``camera`` (which
    then must be given), the identity for ``base``."""
    if check_pose_frame(pose_frame) == "base":
        return np.eye(4)
    if T_base_cam is None or not np.all(np.isfinite(T_base_cam)):
        raise ValueError("pose frame 'camera' needs the external camera's calibration")
    return np.asarray(T_base_cam, np.float64)


def pose_from_vector(v: FloatArray) -> FloatArray:
    """TCP pose (4x4, in the vector's pose frame) encoded in a step vector."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_6d(v[ROT])
    T[:3, 3] = v[POS]
    return T


def relative_positions(chunk: FloatArray, state: FloatArray) -> FloatArray:
    """Action chunk (h, DIM) with its TCP positions made offsets from the state's (DIM,)."""
    out = np.array(chunk, dtype=np.float64)
    out[:, POS] -= np.asarray(state, np.float64)[POS]
    return out


def absolute_positions(chunk: FloatArray, state: FloatArray) -> FloatArray:
    """Inverse of ``relative_positions``: offsets from the state's TCP position -> positions."""
    out = np.array(chunk, dtype=np.float64)
    out[:, POS] += np.asarray(state, np.float64)[POS]
    return out
