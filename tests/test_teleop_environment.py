"""Teleop sessions check the scene: the real arm's gate gets the environment from the external
camera's depth with the measured robot (and the tracked operator) removed, per camera frame;
without a camera calibration the arm is held unless --no-environment (issue 18)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from core.environment import Environment
from core.safety import SafetyReason
from hal.config import load_hal_config
from hal.factory import Devices
from hal.mock.scene import Clutter
from hal.mock.world import MockWorld
from sessions.anchor import DEFAULT_CAMERA
from sessions.builder import live_config, session_devices
from sessions.collect import reset_mock_episode
from sessions.live import LiveSession
from sessions.teleop import SAFETY_PREFIX

SEED = 3
GRIPPER_LINKS = ("gripper", "finger_left", "finger_right")


def _devices(seed: int, hal_config: str | None = None) -> Devices:
    dev = session_devices(load_hal_config(hal_config), task="pickplace", seed=seed,
                          images=False, modality="teleop")  # fmt: skip
    for d in dev.present():
        d.connect()
    reset_mock_episode(dev, seed)
    return dev


def _penetration(world: MockWorld, lo: np.ndarray, hi: np.ndarray) -> float:
    """How deep [m] the gripper's capsules reach into the box lo..hi (3,) [m, world]; negative:
    their clearance to it."""
    deepest = -np.inf
    for name, p0, p1, r in world.robot_sim.capsules_world():
        if name not in GRIPPER_LINKS:
            continue
        for p in np.linspace(p0, p1, 16):
            outside = float(np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0)))
            inside = float(min(np.min(p - lo), np.min(hi - p)))
            deepest = max(deepest, r - outside if outside > 0.0 else r + inside)
    return deepest


def _run(session: LiveSession, world: MockWorld, ticks: int,
         clearances: list[dict[str, float]] | None = None) -> list[str | None]:  # fmt: skip
    reasons = []
    for _ in range(ticks):
        session.tick()
        status = session.status()
        reasons.append(status.reason if status.state != "tracking" else None)
        if clearances is not None and status.track is not None:
            clearances.append(dict(status.track.clearance))
        if world.operator.done and session.capture is None:
            break
    return reasons


def test_a_hand_motion_into_a_box_seen_by_the_camera_is_refused_and_the_arm_stops_short(
        tmp_path: Path) -> None:  # fmt: skip
    dev = _devices(SEED)
    world = dev.world
    assert isinstance(world, MockWorld)
    block = world.object_pose("block")
    # a box over the block: the operator's hand reaches through its top to the block
    size, T_box = np.array([0.12, 0.12, 0.10]), np.eye(4)
    T_box[:2, 3] = block[:2, 3]
    world.clutter = [Clutter(T_box, (0.12, 0.12, 0.10), (150, 60, 60))]
    lo = np.array([*(T_box[:2, 3] - size[:2] / 2), 0.0])
    hi = np.array([*(T_box[:2, 3] + size[:2] / 2), size[2]])
    top = float(size[2])
    session = LiveSession(dev, live_config(task="pickplace", modality="teleop",
                                           data_dir=str(tmp_path)))  # fmt: skip
    assert session.teleop is not None
    hand_low, deepest = np.inf, -np.inf
    reasons: list[str | None] = []
    # the teleoperator waits for the refused arm and descends slowly near contact: up to 60 s,
    # ending 5 s after the hand went 2 cm into the box (the arm has kept trying by then)
    inside_at = None
    for tick in range(72 * 60):
        session.tick()
        reasons.append(session.status().reason)
        pinch = world.operator.T_world_pinch[:3, 3]
        if np.all(pinch[:2] > lo[:2]) and np.all(pinch[:2] < hi[:2]):
            hand_low = min(hand_low, float(pinch[2]))
        deepest = max(deepest, _penetration(world, lo, hi))
        if inside_at is None and hand_low < top - 0.02:
            inside_at = tick
        if inside_at is not None and tick - inside_at > 72 * 5:
            break
    assert hand_low < top - 0.02, "the hand reached into the box"
    assert f"{SAFETY_PREFIX}environment_collision" in reasons
    refused = {d.reason for d in session.teleop.gate.refusals}
    assert refused == {SafetyReason.ENVIRONMENT_COLLISION}, refused
    assert deepest < 0.01, f"the gripper went {1e3 * deepest:.1f} mm into the box"
    world.stop()


def test_a_normal_take_is_never_refused_and_its_environment_comes_from_the_depth(
        tmp_path: Path) -> None:  # fmt: skip
    dev = _devices(SEED)
    world = dev.world
    assert isinstance(world, MockWorld)
    session = LiveSession(dev, live_config(task="pickplace", modality="teleop",
                                           data_dir=str(tmp_path)))  # fmt: skip
    assert session.teleop is not None and not session.teleop.has_environment
    clearances: list[dict[str, float]] = []
    reasons = _run(session, world, 72 * 60, clearances)
    session.stop_recording()
    assert world.success(), "the take ended with the block placed"
    assert session.finished and session.finished[0].modality == "teleop"
    assert [r for r in reasons if r is not None and r.startswith(SAFETY_PREFIX)] == []
    env = session.teleop.gate.environment
    assert isinstance(env, Environment)  # built by the session from the camera's frames
    points = np.asarray(env.points)
    assert len(points) > 1000 and np.abs(points[:, 2]).min() < 0.01  # the table top is in it
    # the gate's clearance of the arm reaches the status (the Live screen's Clearance panel)
    seen = [c for c in clearances if c]
    assert len(seen) > len(clearances) // 2
    assert set(GRIPPER_LINKS) <= set(seen[-1]) and all(d > 0.0 for d in seen[0].values())
    assert min(min(c.values()) for c in seen) < 0.05  # near the block while grasping it


def test_without_a_camera_calibration_the_teleop_arm_is_held_unless_no_environment(
        tmp_path: Path) -> None:  # fmt: skip
    hal = tmp_path / "hal.toml"
    hal.write_text("[hal.world]\nreveal_calibration = false\n")
    for no_environment in (False, True):
        dev = _devices(SEED, str(hal))
        assert dev.robot is not None and isinstance(dev.world, MockWorld)
        q0 = dev.robot.read_state().q.copy()
        # the base where it stands (a stored placement would give it), the camera unknown
        config = dataclasses.replace(live_config(
            task="pickplace", modality="teleop", data_dir=str(tmp_path / str(no_environment)),
            no_environment=no_environment), T_track_base=dev.world.truth().T_world_base)
        session = LiveSession(dev, config)
        reasons: list[str | None] = []
        for _ in range(72 * 4):
            session.tick()
            reasons.append(session.status().reason)
        moved = float(np.abs(dev.robot.read_state().q - q0).max())
        if no_environment:
            assert moved > 0.05 and f"{SAFETY_PREFIX}no_environment" not in reasons
        else:
            assert moved < 1e-6, "the arm stays where it was"
            assert f"{SAFETY_PREFIX}no_environment" in reasons
            assert session.environment_off() == f"no calibration of camera {DEFAULT_CAMERA!r}"
        dev.world.stop()
