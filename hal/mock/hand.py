"""A right hand: 25 OpenXR joints from a wrist pose and a thumb–index aperture, and the pinch frame.

Wrist frame (as the mock headset reports ``T_wrist``): origin at the wrist joint, x towards the
fingers, y towards the thumb side, z out of the back of the hand (the palm faces -z).

Pinch frame (the point the operator holds objects at; the robot TCP follows it): origin midway
between the thumb and index tips, z = approach direction (the wrist's x), x = closing axis from
the index tip to the thumb tip (the wrist's -z). It sits at ``T_WRIST_PINCH`` in the wrist frame,
defined in ``core.frames`` (re-exported here) so the hand model and the session engine agree.
"""

from __future__ import annotations

import numpy as np

from core.frames import T_WRIST_PINCH as T_WRIST_PINCH  # re-exported: the hand model's pinch
from hal.types import INDEX_TIP, THUMB_TIP, FloatArray

T_PINCH_WRIST = np.linalg.inv(T_WRIST_PINCH)

#: Widest thumb–index tip distance of the scripted hand [m].
APERTURE_MAX = 0.09

# Finger chains in the wrist frame [m]: metacarpal base, knuckle, tip (tip at aperture 0 for the
# curled fingers); thumb and index tips are placed from the pinch point instead.
_KNUCKLES = {
    "thumb": ((0.02, 0.025, -0.02), (0.045, 0.042, -0.03)),
    "index": ((0.02, 0.015, 0.0), (0.085, 0.022, 0.0)),
    "middle": ((0.02, 0.0, 0.0), (0.09, 0.002, 0.0)),
    "ring": ((0.02, -0.015, 0.0), (0.085, -0.017, 0.0)),
    "pinky": ((0.02, -0.028, -0.003), (0.075, -0.033, -0.003)),
}
_CURLED_TIPS = {
    "middle": (0.078, -0.002, -0.05),
    "ring": (0.072, -0.02, -0.046),
    "pinky": (0.064, -0.034, -0.04),
}
#: Hand segments drawn by the renderer: (joint index a, joint index b, radius [m]).
HAND_SEGMENTS: tuple[tuple[int, int, float], ...] = tuple(
    [(0, base, 0.016) for base in (1, 5, 10, 15, 20)]
    + [(1, 2, 0.012), (2, 3, 0.010), (3, 4, 0.009)]
    + [(b + k, b + k + 1, 0.0095 - 0.0008 * k) for b in (5, 10, 15, 20) for k in range(4)]
    + [(6, 11, 0.014), (11, 16, 0.014), (16, 21, 0.013)]
)


def _chain(base: FloatArray, knuckle: FloatArray, tip: FloatArray, n: int) -> FloatArray:
    """``n`` joints from knuckle to tip with a slight outward bend, preceded by the base."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    line = knuckle + s * (tip - knuckle)
    bend = np.sin(np.pi * s) * np.array([0.0, 0.0, 0.012])
    return np.vstack([base, line + bend])


def hand_joints_local(aperture: float) -> FloatArray:
    """(25, 3) joint positions [m] in the wrist frame for thumb–index tip distance ``aperture``."""
    a = float(np.clip(aperture, 0.0, APERTURE_MAX))
    pinch = T_WRIST_PINCH[:3, 3]
    closing = T_WRIST_PINCH[:3, 0]  # index -> thumb
    tips = {"thumb": pinch + 0.5 * a * closing, "index": pinch - 0.5 * a * closing}
    out = [np.zeros(3)]
    for finger in ("thumb", "index", "middle", "ring", "pinky"):
        base, knuckle = (np.array(v) for v in _KNUCKLES[finger])
        tip = tips.get(finger)
        if tip is None:
            open_tip = knuckle + np.array([0.07, 0.0, 0.0])
            curl = 1.0 - a / APERTURE_MAX
            tip = curl * np.array(_CURLED_TIPS[finger]) + (1.0 - curl) * open_tip
        n = 3 if finger == "thumb" else 4
        out.append(_chain(base, knuckle, tip, n))
    return np.vstack(out)


def hand_joints_world(T_world_wrist: FloatArray, aperture: float) -> FloatArray:
    """(25, 3) joint positions [m] in world."""
    local = hand_joints_local(aperture)
    return local @ T_world_wrist[:3, :3].T + T_world_wrist[:3, 3]


def pinch_pose(T_wrist: FloatArray, hand_joints: FloatArray | None = None) -> FloatArray:
    """Pinch frame from a headset sample: orientation from the wrist pose, position midway between
    the thumb and index tips when the hand joints are known (else the fixed offset)."""
    T = T_wrist @ T_WRIST_PINCH
    if hand_joints is not None:
        tips = hand_joints[[THUMB_TIP, INDEX_TIP]]
        if np.all(np.isfinite(tips)):
            T[:3, 3] = tips.mean(axis=0)
    return T


def aperture_of(hand_joints: FloatArray) -> float:
    """Thumb–index tip distance [m] of a (25, 3) joint array."""
    return float(np.linalg.norm(hand_joints[THUMB_TIP] - hand_joints[INDEX_TIP]))


#: Time constant [s] of the slowly drifting part of the hand-tracking error.
DRIFT_TAU_S = 1.0


class HandNoise:
    """Hand-tracking error of what a headset reports (the operator's true hand is unchanged).

    rms_mm: 3D RMS error of each reported joint [mm]. Half its variance is a per-sample,
    per-joint Gaussian, half a slowly drifting offset of the whole hand (Ornstein-Uhlenbeck,
    time constant DRIFT_TAU_S). The wrist position carries joint 0's error (the wrist joint);
    orientations are exact. 0 reports the true hand.
    """

    def __init__(self, rms_mm: float, rng: np.random.Generator) -> None:
        #: standard deviation per axis of each of the two parts [m]
        self.sigma_m = float(rms_mm) * 1e-3 / np.sqrt(6.0)
        self._rng = rng
        self._offset = rng.normal(0.0, self.sigma_m, 3) if self.sigma_m > 0 else np.zeros(3)
        self._t_s: float | None = None

    def apply(self, t_s: float, T_wrist: FloatArray,
              joints: FloatArray) -> tuple[FloatArray, FloatArray]:  # fmt: skip
        """(T_wrist, joints) as reported at world time ``t_s`` [s] (non-decreasing)."""
        if self.sigma_m == 0.0:
            return T_wrist, joints
        if self._t_s is not None:
            a = float(np.exp(-max(t_s - self._t_s, 0.0) / DRIFT_TAU_S))
            self._offset = a * self._offset + np.sqrt(1.0 - a * a) * self._rng.normal(
                0.0, self.sigma_m, 3)  # fmt: skip
        self._t_s = t_s
        err = self._offset + self._rng.normal(0.0, self.sigma_m, joints.shape)
        T = T_wrist.copy()
        T[:3, 3] += err[0]
        return T, joints + err
