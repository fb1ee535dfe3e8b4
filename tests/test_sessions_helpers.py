"""Synthetic episodes for the sessions tests (no mock world needed): a recorder fed known data."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from hal.jpeg import encode_jpeg
from hal.types import CameraIntrinsics, EgocentricImage, RgbdFrame
from sessions.capture import EpisodeCapture
from sessions.episode import Calibration
from sessions.recorder import (
    GripperSample,
    HandJointsSample,
    JointSample,
    RecorderConfig,
    RecordSample,
    StampedPose,
)
from sessions.store import EpisodeRecord, EpisodeStore

K = CameraIntrinsics(64, 48, 60.0, 60.0, 32.0, 24.0)
PERIOD = 100_000_000  # 10 Hz [ns]
T0 = 1_000_000_000  # first grid time [ns]


def pose_at(t_s: float) -> np.ndarray:
    """A smooth known trajectory: yaw = 0.3 t [rad], x = 0.1 t [m]."""
    a = 0.3 * t_s
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:3, 3] = [0.1 * t_s, 0.2, 0.3]
    return T


def q_at(t_s: float) -> np.ndarray:
    return np.full(6, 0.1 * t_s)


def make_sample(t_ns: int, stream_lag_ns: int = 0,
                size: tuple[int, int] = (48, 64)) -> RecordSample:  # fmt: skip
    ts = t_ns - stream_lag_ns
    h, w = size
    color = np.full((h, w, 3), (ts // PERIOD) % 250, np.uint8)
    depth = np.full((h, w), 1000 + (ts // PERIOD) % 1000, np.uint16)
    frame = RgbdFrame(color, depth, 0.001, CameraIntrinsics(w, h, 60, 60, w / 2, h / 2), ts, "t")
    ego = EgocentricImage(0, ts, ts, encode_jpeg(color, 80))
    t_s = ts / 1e9
    return RecordSample(
        t_ns, "tracking",
        poses={"head": StampedPose(ts, pose_at(t_s)), "wrist": StampedPose(ts, pose_at(t_s)),
               "tcp": StampedPose(ts, pose_at(t_s)), "base": StampedPose(ts, np.eye(4))},
        ext=frame, ego=ego,
        hand=HandJointsSample(ts, np.zeros((25, 3)) + 0.1 * t_s, 1.0),
        joints=JointSample(ts, q_at(t_s)), gripper=GripperSample(ts, 1.0, False, 0.08),
    )  # fmt: skip


def record_episode(store: EpisodeStore, n: int = 20, task: str = "pickplace",
                   modality: str = "robot", pause: tuple[int, int] | None = None,
                   seed: int = 0, operator: str = "") -> EpisodeRecord:  # fmt: skip
    """Record ``n`` grid steps at 10 Hz; ``pause=(i, j)`` pauses from step i to step j."""
    cap = EpisodeCapture.open(
        store, task=task, modality=modality, calibration=Calibration(T_world_cam=np.eye(4),
                                                                      intrinsics=K),
        t0_ns=T0, world={"task": task, "seed": seed}, operator=operator,
        config=RecorderConfig(block_when_full=True, fsync=False),
    )  # fmt: skip
    for i in range(n):
        t = T0 + i * PERIOD
        if pause and i == pause[0]:
            cap.recorder.pause(t, "infeasible:speed_limit")
        if pause and i == pause[1]:
            cap.recorder.resume(t)
        if not cap.recorder.paused:
            sample = make_sample(t, stream_lag_ns=PERIOD // 3)
            if modality == "hand":
                sample = dataclasses.replace(sample, joints=None)
            assert cap.submit(sample)
    return cap.stop(T0 + n * PERIOD)


def mcap_files(root: Path) -> list[Path]:
    return sorted((root / "recordings").glob("*.mcap"))
