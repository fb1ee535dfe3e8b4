"""Assemble a deployment: policy, observation source, safety gate with a live environment."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from core.collision import RobotCollision
from core.safety import SafetyConfig, SafetyDecision, SafetyGate
from hal.base import Camera, HeadsetLink, RgbdCamera, RobotArm
from hal.config import PRIMARY_CAMERA
from learning.checkpoint import PolicyBundle
from learning.deploy.loop import ControlLoop, DeployConfig
from learning.deploy.policy import Observation, PolicyRunner
from learning.deploy.sources import HEADSET, DeployCalibration, HalSource, resolve_views
from learning.deploy.targets import joint_targets, nearest_ik, pose_targets
from sessions.robot_environment import EnvironmentUpdater

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: A deployment camera further than this from where the training recordings had it (relative to
#: the robot base) gives the policy images of another viewpoint: warned about [m, deg]. Generous:
#: the mock world's base jitter (2 cm, 10 deg) alone moves it up to ~0.3 m / 20 deg in base frame;
#: the stale recordings that made every rollout fail had it 1.9 m / 130-150 deg away.
CAMERA_TOLERANCE = (0.4, 30.0)

ACTION_SPACES = ("auto", "joint", "pose")


def camera_offset(
    bundle: PolicyBundle, calibration: DeployCalibration
) -> tuple[float, float] | None:
    """How far the deployment's external camera is from the recordings' one, both relative to
    the robot base: (distance [m], rotation angle [deg]); None when the checkpoint has no pose.

    A policy sees the scene from its training viewpoint only; a camera moved (or recordings
    made with another calibration or scene) is the first thing to rule out when it fails."""
    if bundle.data.T_base_cam is None:
        return None
    live = np.linalg.inv(calibration.T_world_base) @ calibration.T_world_cam
    return _offset(np.asarray(bundle.data.T_base_cam, np.float64), live)


def start_configuration(bundle: PolicyBundle, calibration: DeployCalibration,
                        q_now: FloatArray) -> FloatArray | None:  # fmt: skip
    """Where the arm starts a run [rad]: the data's typical start configuration; for a policy
    trained without joints (hand-only data), the IK solution nearest ``q_now`` of its typical
    start TCP pose, taken to the base frame with the live calibration; None when the checkpoint
    knows neither. ValueError when that pose is out of the arm's reach."""
    from learning import features

    if bundle.data.start_q is not None:
        return np.asarray(bundle.data.start_q, np.float64)
    T_base_cam = calibration.T_base_camera(PRIMARY_CAMERA)
    if bundle.data.start_pose is None or T_base_cam is None:
        return None
    T_base_f = features.T_base_frame(bundle.data.pose_frame, T_base_cam)
    T_base_tcp = T_base_f @ np.asarray(bundle.data.start_pose, np.float64)
    q = nearest_ik(T_base_tcp, calibration.T_tool0_tcp, np.asarray(q_now, np.float64))
    if q is None:
        x, y, z = T_base_tcp[:3, 3]
        raise ValueError(f"the policy's start pose ({x:.3f}, {y:.3f}, {z:.3f}) m in the base "
                         "frame has no IK solution (a wrong calibration?)")  # fmt: skip
    return q


def _offset(trained: FloatArray, live: FloatArray) -> tuple[float, float]:
    """(distance [m], rotation angle [deg]) between two 4x4 poses."""
    dist = float(np.linalg.norm(live[:3, 3] - trained[:3, 3]))
    cos = (np.trace(trained[:3, :3].T @ live[:3, :3]) - 1.0) / 2.0
    return dist, float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def view_offsets(bundle: PolicyBundle, calibration: DeployCalibration,
                 views: Mapping[str, str]) -> dict[str, tuple[float, float]]:  # fmt: skip
    """For each policy view read from a fixed camera (``views``: view -> camera name): how far
    its calibrated pose is from where the recordings had that view's camera, both relative to
    the robot base [m, deg]; for the egocentric view that is the operator's head (its optical
    frame), so a fixed egocentric camera is checked against the head poses it stands in for.
    Views the checkpoint has no pose for, or read from the headset (it moves), are absent."""
    out = {}
    for view, cam in views.items():
        trained = bundle.data.view_pose(view)
        live = None if cam == HEADSET else calibration.T_base_camera(cam)
        if trained is not None and live is not None:
            out[view] = _offset(np.asarray(trained, np.float64), live)
    return out


def check_views(bundle: PolicyBundle, calibration: DeployCalibration,
                views: Mapping[str, str]) -> dict[str, tuple[float, float]]:  # fmt: skip
    """``view_offsets``, logging a warning for each view beyond CAMERA_TOLERANCE."""
    offsets = view_offsets(bundle, calibration, views)
    for view, (dist, angle) in offsets.items():
        if dist > CAMERA_TOLERANCE[0] or angle > CAMERA_TOLERANCE[1]:
            log.warning(
                "view %r (camera %r) is %.2f m / %.0f deg from where the training recordings "
                "had it (relative to the robot base): the policy sees an unfamiliar viewpoint",
                view, views[view], dist, angle,
            )  # fmt: skip
    return offsets


def check_camera(
    bundle: PolicyBundle, calibration: DeployCalibration
) -> tuple[float, float] | None:
    """``camera_offset``, logging a warning when it exceeds CAMERA_TOLERANCE."""
    off = camera_offset(bundle, calibration)
    if off is not None and (off[0] > CAMERA_TOLERANCE[0] or off[1] > CAMERA_TOLERANCE[1]):
        log.warning(
            "external camera is %.2f m / %.0f deg from where the training recordings had it "
            "(relative to the robot base): the policy sees an unfamiliar viewpoint",
            *off,
        )
    return off


def make_gate(
    safety: SafetyConfig | None = None, on_refusal: Callable[[SafetyDecision], None] | None = None
) -> SafetyGate:
    """A gate with self-collision; the environment is added by EnvironmentUpdater."""
    return SafetyGate(safety, RobotCollision(), None, on_refusal)


def action_space(actions: str, joint_actions: bool) -> str:
    """What a deployment commands for ``--actions``: ``joint`` or ``pose``; ``auto`` is pose.

    The policy's TCP poses are in the external camera's frame (learning.features), the place in
    the image the gripper must go, whatever the robot base's pose; its joint actions are only
    right for the base pose of the recording they came from. A policy cannot see that pose (the
    robot is masked out of its images), so over recordings whose base moved relative to the
    camera (a re-placed arm or camera, a recalibration; the mock world's base jitter: camera in
    base 8 cm std, up to 19 deg apart over 50 episodes) its joint actions average several arms'
    answers, while IK of its poses uses the live calibration. Measured in docs/learning.md
    (Evaluation). Raises ValueError for an unknown name or joints the policy has none of."""
    if actions not in ACTION_SPACES:
        raise ValueError(f"actions must be one of {ACTION_SPACES}, got {actions!r}")
    if actions == "joint" and not joint_actions:
        raise ValueError("this policy was trained without joint actions; use actions='pose'")
    return "joint" if actions == "joint" else "pose"


def make_loop(
    bundle: PolicyBundle,
    robot: RobotArm,
    camera: RgbdCamera,
    headset: HeadsetLink | None,
    calibration: DeployCalibration,
    clock: Callable[[], int],
    config: DeployConfig | None = None,
    gate: SafetyGate | None = None,
    environment_every: int = 5,
    actions: str = "auto",
    cameras: Mapping[str, Camera] | None = None,
    views: Mapping[str, str] | None = None,
) -> ControlLoop:
    """The control loop of ``bundle`` on these devices (connected by the caller).

    actions: ``joint`` (the joint actions), ``pose`` (TCP poses through IK, nearest solution) or
    ``auto`` (``action_space``: pose). cameras: the cameras by name;
    views: each policy view's camera (``sources.resolve_views``; None: resolved from
    ``cameras`` by the defaults).
    """
    use_joints = action_space(actions, bundle.data.joint_actions) == "joint"
    c = config or DeployConfig()
    all_cameras = {**(cameras or {}), PRIMARY_CAMERA: camera}
    if views is None:
        views = resolve_views(bundle.data.views, all_cameras, headset=headset is not None)
    if "ext" not in views:  # the primary camera's own check, whatever view it gives
        check_camera(bundle, calibration)
    check_views(bundle, calibration, views)
    runner = PolicyRunner(bundle)
    gate = gate or make_gate(SafetyConfig(dt=c.dt))
    source = HalSource(robot, camera, headset, calibration, c.stale_s, all_cameras, views)
    observers = (EnvironmentUpdater(gate, environment_every),) if environment_every > 0 else ()
    frame = bundle.data.pose_frame

    def to_pose_targets(chunk: FloatArray, obs: Observation) -> FloatArray:
        return pose_targets(chunk, obs, frame)

    to_targets = joint_targets if use_joints else to_pose_targets
    return ControlLoop(
        runner.predict, source, robot, gate, bundle.data.rate_hz, clock, c, to_targets, observers
    )
