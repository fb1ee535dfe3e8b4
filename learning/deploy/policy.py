"""Observation -> action chunk, processed exactly as the training data was.

Live images go through the same masking and red line as recordings (actor ``robot``: the real
robot is masked at its measured q and the line drawn from its TCP to its third-last joint), then
through the dataset's JPEG storage and the model's resize, then the model; the chunk is mapped
back to physical units. Any NaN or inf in an observation raises ObservationError.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import NDArray

from core.camera import View
from hal.types import RobotState
from learning import features
from learning.checkpoint import PolicyBundle
from learning.dataset import jpeg_roundtrip, resize_for_model
from learning.processing.frame import Scene, process_image

FloatArray = NDArray[np.float64]


class ObservationError(ValueError):
    """An observation cannot be used (missing stream, NaN, wrong size); the robot must stop."""


@dataclass(frozen=True)
class ViewImage:
    """One camera's image for a policy view: RGB (H, W, 3), its camera model, depth_m (H, W)
    [m] aligned with it or None."""

    image: NDArray[np.uint8]
    view: View
    depth_m: FloatArray | None = None


@dataclass(frozen=True)
class Observation:
    """One synchronous observation. t_ns: time of its oldest stream [ns]; images RGB (H, W, 3)
    with their camera models: ``ext`` the primary external camera (the safety gate's and the
    pose frame's), ``ego`` the headset's (None when no policy view reads it), ``views`` the
    images of further policy views by view name; depth_m (H, W) [m] aligned with ``ext`` or
    None; gripper_command: the binary gripper command in force (1 open, 0 closed; set by the
    control loop), None before the first one (then the robot's reading decides); depth_t_ns:
    when the depth frame was taken [ns] (None: unknown, taken with ``robot``): the safety
    gate's environment removes the robot at the q it had then."""

    t_ns: int
    ext: NDArray[np.uint8]
    ext_view: View
    ego: NDArray[np.uint8] | None
    ego_view: View | None
    robot: RobotState
    T_world_base: FloatArray
    T_tool0_tcp: FloatArray
    depth_m: FloatArray | None = None
    gripper_command: float | None = None
    views: Mapping[str, ViewImage] = field(default_factory=dict)
    depth_t_ns: int | None = None

    def view_image(self, view: str) -> ViewImage:
        """The image of policy view ``view``: ``views[view]``, else ``ext`` / ``ego``."""
        if view in self.views:
            return self.views[view]
        if view == "ext":
            return ViewImage(self.ext, self.ext_view, self.depth_m)
        if view == "ego" and self.ego is not None and self.ego_view is not None:
            return ViewImage(self.ego, self.ego_view)
        raise ObservationError(f"the observation has no image for the policy view {view!r}")


def gripper_state(obs: Observation, feature: str) -> float:
    """The gripper entry of the state vector: the command in force (``command``: the loop's, else
    the robot's own record of it, else its reading >= 0.5 counts as open) or the measured opening
    (``opening``)."""
    if feature == "opening":
        return float(obs.robot.gripper)
    cmd = obs.gripper_command
    if cmd is None:
        cmd = obs.robot.gripper_command
    if cmd is None:
        cmd = obs.robot.gripper
    return 1.0 if cmd >= 0.5 else 0.0


def T_base_frame(obs: Observation, pose_frame: str) -> FloatArray:
    """The policy's pose frame in the robot base frame, from the live calibration (4x4)."""
    T_base_cam = np.linalg.inv(obs.T_world_base) @ obs.ext_view.T_world_cam
    try:
        return features.T_base_frame(pose_frame, T_base_cam)
    except ValueError as exc:
        raise ObservationError(str(exc)) from None


def state_vector(
    robot: RobotState, T_base_f: FloatArray | None = None, gripper: float | None = None
) -> FloatArray:
    """The 16-D step vector of the robot's measured state, its TCP pose in the frame whose pose
    in the base frame is ``T_base_f`` (None: the base frame); ``gripper``: the gripper entry
    (None: the measured opening)."""
    T = robot.T_base_tcp if T_base_f is None else np.linalg.inv(T_base_f) @ robot.T_base_tcp
    v = features.step_vector(robot.q, T, robot.gripper if gripper is None else gripper)
    if not np.all(np.isfinite(v)):
        raise ObservationError("robot state contains NaN or inf")
    return v


class PolicyRunner:
    """Runs a trained policy on observations; ``predict`` returns (h, 16) in physical units."""

    def __init__(self, bundle: PolicyBundle, device: str | torch.device = "cpu") -> None:
        self.bundle = bundle
        self.device = torch.device(device)
        self.model = bundle.model.to(self.device).eval()

    def processed_images(self, obs: Observation) -> NDArray[np.uint8]:
        """(V, H, W, 3) images of the policy's views, ready for the model (the dataset's view
        order, ``bundle.data.views``)."""
        scene = Scene(obs.T_world_base, obs.T_tool0_tcp, obs.robot.q, None, None, None, "robot")
        out = []
        for name in self.bundle.data.views:
            vi = obs.view_image(name)
            img, view, depth = vi.image, vi.view, vi.depth_m
            if img is None or img.ndim != 3 or img.shape[2] != 3:
                raise ObservationError(
                    f"camera image must be (H, W, 3), got {getattr(img, 'shape', None)}"
                )
            p = process_image(img, view, scene, self.bundle.data.stored_hw, depth)
            out.append(resize_for_model(jpeg_roundtrip(p.image), self.bundle.config.image_hw))
        return np.stack(out)

    @torch.no_grad()
    def predict(self, obs: Observation) -> FloatArray:
        """Action chunk (h, 16) [rad, m, -, opening] for the observation; its TCP poses in the
        policy's pose frame (``bundle.data.pose_frame``; see learning.deploy.targets), positions
        absolute whatever the policy predicts (``config.action_position``)."""
        stats = self.bundle.data.stats
        frame = T_base_frame(obs, self.bundle.data.pose_frame)
        grip = gripper_state(obs, self.bundle.data.gripper_feature)
        vec = state_vector(obs.robot, frame, grip)
        state = stats.state.normalize(vec)
        if not self.bundle.data.joint_actions:
            # trained on hand-only data: its state never held joints (masked to 0 as in
            # learning.dataset); the arm's measured ones would be inputs it never saw
            state[features.Q] = 0.0
        images = self.processed_images(obs)
        im = torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0)[None]
        st = torch.from_numpy(state).float()[None]
        pred = self.model(im.to(self.device), st.to(self.device))[0][0].cpu().numpy()
        chunk = stats.action.denormalize(pred)
        if self.bundle.config.action_position == "relative":
            chunk = features.absolute_positions(chunk, vec)
        if not np.all(np.isfinite(chunk)):
            raise ObservationError("the policy produced NaN or inf actions")
        return chunk
