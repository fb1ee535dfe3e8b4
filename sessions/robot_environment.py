"""The safety gate's environment: the depth cloud minus what the camera sees of the robot.

Used wherever commands drive a real arm through ``core.safety.SafetyGate``: deployment
(``learning.deploy``, rebuilt every few control ticks) and teleoperation (``sessions.live``, per
external camera frame). An earlier version dropped every point within the robot's capsules + 3 cm
at the measured q: an arm approaching a table or a box by less than that per cloud rebuild cut
the obstacle out with its own body and never saw it (issue 14). Now, per depth frame of the fixed
external camera:

- **The robot is removed by its image.** A pixel shows the robot when it lies in the robot's
  rendered image at the measured q (``core.camera.robot_mask``, fingers at their measured
  opening) with its point within ``SELF_MARGIN_M`` of the robot's surface (depth noise), or in a
  band of ``SELF_DILATE_RAD`` around that image (calibration error, a frame a little older than
  the joint reading) within ``SELF_BAND_M`` of it. The gripper body's image is that of its
  capsule ``TOOL_ATTACHMENT_M`` wider: what is fixed to it (a hand-eye plate) is the robot's.
- **What the robot hides is remembered.** Each pixel keeps the last depth it showed that was
  farther than ``LEARN_MARGIN_M`` from the robot, not between the fingers and not a hole
  (:class:`SceneMemory`). Robot pixels
  and holes take that memory unless its point lies inside the robot at the measured q: the table
  or the box under a descending finger stays an obstacle even where only the finger is in view,
  and however slowly the finger comes.
- **Between the fingers is the gripper's.** Points in the region between the finger pads (from
  ``GRASP_ZONE_TOP_M`` above the gripper body's bottom down to the fingertips) are what the
  gripper is about to hold or holds; while it is closed on something, the held object is a
  capsule from the finger roots to ``HELD_LENGTH_M`` below the TCP, ``HELD_MARGIN_M`` wider than
  the grip. Both are dropped at the measured q, so the object and the fingers' contact with it are
  no obstacles. Anything wider than the open fingers still meets the finger capsules (modelled
  fully open, save for a gripper closed on nothing: ``core.safety.finger_envelope``) outside
  that region, so the cloud is queried with no grasp zone.
- **What moves with the closed gripper is the held object.** That capsule is sized for the
  block; a bowl pinched at its rim hangs up to 13 cm beside the grip, and its rim in the cloud
  stopped every carry of a stack policy (issue 18). While the gripper is closed on something,
  :class:`HeldObject` keeps the points near the grip (within ``HELD_REACH_M`` of the TCP) of
  the last ``HELD_HISTORY`` frames in the tool frame; a point is the held object's once a later
  frame shows it moved with the gripper: the camera sees through where it was
  (``HELD_FREE_M`` behind it) and sees a surface where the gripper has carried it (within
  ``HELD_MATCH_M``), in ``HELD_CONFIRM`` frames. A static obstacle shows neither, however the
  gripper moves past it: the table beside a lifted bowl stays where it was. Points within a
  voxel of ``HELD_VOXEL_M`` of the held object's points are dropped, and not learned; the
  object is forgotten when the gripper opens. What is not yet seen to move (the object still
  resting, or a side first seen) stays an obstacle. The gate does not check the held object
  itself against the environment.
- **The robot is removed where it was when the frame was taken.** A depth frame is older than
  the joint reading it comes with (a 10 Hz camera's frame by up to 100 ms, in which a wrist
  moving at 1 rad/s goes several cm): removed at the newer q, the robot's own image stayed in
  the cloud, or was learned into the scene memory as a static obstacle that the arm met on its
  way back (false stops of mock policies, issue 18). :class:`EnvironmentUpdater` keeps the
  measured states it saw and builds each frame's environment at the one nearest the frame's
  ``depth_t_ns``, as teleoperation (``sessions.teleop``) does.
- **The operator is not an obstacle, what they hide is.** A teleoperation session passes the
  tracked hand and arm's capsules (``exclude``): pixels whose point lies within
  ``OPERATOR_MARGIN_M`` of them become holes before the above, so they are neither learned nor
  obstacles, and the scene memory fills them (a box the hand reaches into stays an obstacle for
  the gripper that follows it).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from core.camera import Capsule, View, capsule_depth, dilate, pixel_rays, project, robot_mask
from core.environment import Environment, capsules_in_base
from core.geometry import point_segment_distance
from core.kinematics import joint_frames
from core.robot import GRIPPER, LINK_CAPSULES
from core.safety import GRIP_EMPTY, SafetyGate
from hal.types import RobotState

FloatArray = NDArray[np.float64]

#: A pixel in the robot's image is the robot when its point lies within this of the robot's
#: surface [m]: depth noise (the D435 model's sigma is 5 mm at 1.1 m) and calibration error.
SELF_MARGIN_M = 0.02
#: A band of this angle [rad] around the robot's image (6 px at the D435's 615 px focal length,
#: 11 mm at 1.1 m) where calibration error can put the robot; there a point is the robot's within
#: SELF_BAND_M. With both, a calibration 6 mm / 0.5 deg off gives no false refusal on the mock
#: world (tests/test_safety_approach.py); what they hide of an obstacle near the robot comes
#: back from the scene memory.
SELF_DILATE_RAD = 0.01
SELF_BAND_M = 0.02
#: Pixels whose point lies within this of the robot's surface are not learned into the scene
#: memory [m] (6 sigma of depth noise at 1.1 m, and calibration error).
LEARN_MARGIN_M = 0.03
#: The region between the finger pads reaches this far above the gripper body's bottom [m]:
#: the top of an object the gripper closes around comes within depth noise of the body.
GRASP_ZONE_TOP_M = 0.01
#: The held object: a capsule between the finger pads, this much wider than the grip [m], from
#: the finger roots to this far below the TCP along the approach axis [m] (plus its radius).
HELD_MARGIN_M = 0.015
HELD_LENGTH_M = 0.04
#: The held object learned from motion (:class:`HeldObject`): points within HELD_REACH_M of the
#: TCP [m] are candidates (the largest mock bowl pinched at its rim reaches 13 cm); a candidate
#: is the object's once HELD_CONFIRM later frames saw through its old place by HELD_FREE_M [m]
#: (4 sigma of the D435 model's depth noise at 1.1 m) and a surface within HELD_MATCH_M [m] of
#: its place carried with the gripper; candidates of the last HELD_HISTORY frames are kept;
#: points within one voxel of HELD_VOXEL_M [m] (tool frame) of the object's are its.
HELD_REACH_M = 0.15
HELD_FREE_M = 0.02
HELD_MATCH_M = 0.015
HELD_CONFIRM = 2
HELD_HISTORY = 8
HELD_VOXEL_M = 0.01
#: Gripper readings (fraction of the stroke) between these mean closed on an object.
GRIP_OPEN = 0.98
#: What is fixed to the gripper body beyond its modelled capsule (the hand-eye plate of
#: docs/calibration.md, whose corners sit 23 mm outside it on the mock; cables): the body's
#: capsule is this much wider [m] where its pixels are told from the scene. The gate still checks
#: the modelled capsule, and a remembered obstacle in that margin stays one (memory is dropped only
#: inside the modelled robot).
TOOL_ATTACHMENT_M = 0.025
#: Pixels within this of the operator's capsules (``exclude``) are the operator's [m]: hand
#: tracking noise and the hand's motion since the frame (20 cm/s over a 100 ms camera period).
#: What it hides of a static obstacle comes back from the scene memory.
OPERATOR_MARGIN_M = 0.03
#: Frames are processed at most this wide [px]: ``Environment.from_depth`` keeps one pixel in
#: several anyway (one sample per half voxel), so full resolution only costs time.
MAX_WIDTH_PX = 320


def holds_object(state: RobotState) -> bool:
    """Whether the fingers are closed on something: not commanded open (when the command is
    known) and stopped between empty and fully open."""
    commanded_open = state.gripper_command is not None and state.gripper_command >= 0.5
    return not commanded_open and GRIP_EMPTY < state.gripper < GRIP_OPEN


@dataclass(frozen=True)
class GripperRegions:
    """What belongs to the gripper at one configuration, in the base frame: T_base_tool0 (4x4),
    the pad gap [m], and the held object's capsule (None: holds nothing)."""

    T_base_tool0: FloatArray
    opening_m: float
    held: Capsule | None

    @classmethod
    def at(cls, state: RobotState) -> GripperRegions:
        opening = float(np.clip(state.gripper, 0.0, 1.0)) * GRIPPER.stroke
        T = joint_frames(state.q)[6]
        held = None
        if holds_object(state):
            a = T @ np.array([0.0, 0.0, GRIPPER.body_length, 1.0])
            b = T @ np.array([0.0, 0.0, GRIPPER.tcp_depth + HELD_LENGTH_M, 1.0])
            held = (a[:3], b[:3], 0.5 * opening + HELD_MARGIN_M)
        return cls(T, opening, held)

    @property
    def bounds(self) -> Capsule:
        """A capsule (p0, p1, radius) [m, base] holding every region of :meth:`contains`."""
        T = self.T_base_tool0
        a = T @ np.array([0.0, 0.0, GRIPPER.body_length - GRASP_ZONE_TOP_M, 1.0])
        b = T @ np.array([0.0, 0.0, GRIPPER.tcp_depth + HELD_LENGTH_M, 1.0])
        half = 0.5 * self.opening_m
        r = max(float(np.hypot(half, GRIPPER.body_radius)), half + HELD_MARGIN_M)
        return a[:3], b[:3], r

    def contains(self, points: FloatArray) -> NDArray[np.bool_]:
        """Which of ``points`` (M, 3) [m, base] lie between the finger pads or in the held
        object."""
        T = self.T_base_tool0
        local = (points - T[:3, 3]) @ T[:3, :3]
        top = GRIPPER.body_length - GRASP_ZONE_TOP_M
        tips = GRIPPER.body_length + GRIPPER.finger_length
        inside = ((np.abs(local[:, 0]) < 0.5 * self.opening_m)
                  & (np.abs(local[:, 1]) < GRIPPER.body_radius)
                  & (local[:, 2] > top) & (local[:, 2] < tips))  # fmt: skip
        if self.held is not None:
            a, b, r = self.held
            inside |= point_segment_distance(points, a, b) < r
        return inside


def _points(depth_m: FloatArray, view: View, v: NDArray[np.intp], u: NDArray[np.intp],
            T_base_cam: FloatArray) -> FloatArray:  # fmt: skip
    """Base-frame points [m] of pixels (v, u) of ``depth_m`` [m] seen through ``view``."""
    rays = pixel_rays(view.K, view.hw)[v, u]
    cam = rays * (depth_m[v, u] / rays[:, 2])[:, None]
    return np.asarray(cam @ T_base_cam[:3, :3].T + T_base_cam[:3, 3])


def _surface_gap(points: FloatArray, capsules: list[Capsule]) -> FloatArray:
    """Distance [m] of each point to the nearest capsule's surface (negative inside)."""
    gap = np.full(len(points), np.inf)
    for a, b, r in capsules:
        gap = np.minimum(gap, point_segment_distance(points, a, b) - r)
    return gap


def _voxel_keys(points: FloatArray) -> NDArray[np.int64]:
    """One int64 key per point's HELD_VOXEL_M voxel (coordinates within +-10 m)."""
    i = np.floor(points / HELD_VOXEL_M).astype(np.int64) + (1 << 20)
    return np.asarray((i[:, 0] << 42) | (i[:, 1] << 21) | i[:, 2])


#: The 27 voxel offsets of a voxel and its neighbours, as key offsets.
_NEIGHBOURS = _voxel_keys(np.stack(np.meshgrid(*[np.arange(-1.0, 2.0)] * 3), -1).reshape(-1, 3)
                          * HELD_VOXEL_M + 0.5 * HELD_VOXEL_M) - _voxel_keys(
                              np.full((1, 3), 0.5 * HELD_VOXEL_M))  # fmt: skip


@dataclass
class _Candidates:
    """Points of one frame near the grip [m, tool0], where the tool was then (T_base_tool0),
    and how many later frames saw each move with the gripper."""

    local: FloatArray
    T_base_tool0: FloatArray
    seen: NDArray[np.int64]


@dataclass
class HeldObject:
    """What the closed gripper holds, learned from its motion (module docstring): the voxels
    (HELD_VOXEL_M, tool0 frame) of the points seen to move with the gripper, and the candidate
    points of the last frames."""

    voxels: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    candidates: deque[_Candidates] = field(default_factory=lambda: deque(maxlen=HELD_HISTORY))

    def contains(self, points: FloatArray, T_base_tool0: FloatArray) -> NDArray[np.bool_]:
        """Which of ``points`` (M, 3) [m, base] lie within a voxel of the held object's."""
        if not len(self.voxels) or not len(points):
            return np.zeros(len(points), dtype=bool)
        local = (points - T_base_tool0[:3, 3]) @ T_base_tool0[:3, :3]
        return np.isin(_voxel_keys(local), self.voxels)

    def observe(self, depth_m: FloatArray, view: View, T_base_cam: FloatArray,
                T_base_tool0: FloatArray, v: NDArray[np.intp],
                u: NDArray[np.intp]) -> None:  # fmt: skip
        """Learn from one frame: depth_m (H, W) [m, 0 = no return] seen through ``view``, the
        camera and the tool where they were then [base], (v, u) the frame's pixels near the grip
        that are not the robot's (the next candidates)."""
        T_cam_base: FloatArray = np.asarray(np.linalg.inv(T_base_cam), np.float64)
        h, w = view.hw
        moved: list[FloatArray] = []
        for c in self.candidates:
            todo = c.seen < HELD_CONFIRM
            if not todo.any():
                continue
            was: FloatArray = c.local[todo] @ c.T_base_tool0[:3, :3].T + c.T_base_tool0[:3, 3]
            now: FloatArray = c.local[todo] @ T_base_tool0[:3, :3].T + T_base_tool0[:3, 3]
            z_was, d_was = _depth_at(depth_m, view.K, T_cam_base, was, h, w)
            z_now, d_now = _depth_at(depth_m, view.K, T_cam_base, now, h, w)
            ok = (d_was > z_was + HELD_FREE_M) & (np.abs(d_now - z_now) < HELD_MATCH_M)
            idx = np.flatnonzero(todo)[ok]
            c.seen[idx] += 1
            moved.append(c.local[idx[c.seen[idx] >= HELD_CONFIRM]])
        if moved:
            keys = _voxel_keys(np.concatenate(moved))
            grown = (keys[:, None] + _NEIGHBOURS[None, :]).ravel()
            self.voxels = np.union1d(self.voxels, grown)
        if len(v):
            p = _points(depth_m, view, v, u, T_base_cam)
            p = p[~self.contains(p, T_base_tool0)]
            local = (p - T_base_tool0[:3, 3]) @ T_base_tool0[:3, :3]
            self.candidates.append(_Candidates(local, T_base_tool0.copy(),
                                               np.zeros(len(local), np.int64)))  # fmt: skip


def _depth_at(depth_m: FloatArray, K: FloatArray, T_cam_base: FloatArray, points: FloatArray,
              h: int, w: int) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Each point's depth along the camera's axis [m] and the frame's depth at its pixel [m]
    (nan: behind the camera, outside the image or no return)."""
    cam = points @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    uv, front = project(K, cam)
    u = np.floor(uv[:, 0]).astype(np.intp)
    v = np.floor(uv[:, 1]).astype(np.intp)
    inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    d = np.full(len(points), np.nan)
    d[inside] = depth_m[v[inside], u[inside]]
    d[d <= 0.0] = np.nan
    return cam[:, 2], d


@dataclass
class SceneMemory:
    """Per-pixel memory of the fixed camera's static scene (see the module docstring): depth
    [m] per pixel, 0 where nothing was learned; forgotten when the camera's view changes. And
    the held object learned from this camera's frames (None: the gripper holds nothing)."""

    depth: FloatArray | None = None
    held: HeldObject | None = None
    _key: bytes = b""

    def fuse(self, depth_m: FloatArray, view: View, T_base_cam: FloatArray,
             capsules: list[Capsule], gripper: GripperRegions,
             outline: list[Capsule] | None = None) -> FloatArray:  # fmt: skip
        """The frame (H, W) [m, 0 = no return] with the robot replaced by the remembered scene
        behind it (0 where none), holes filled from memory, and the gripper's regions dropped.

        The robot's pixels: in its image with their point within SELF_MARGIN_M of its surface
        (``outline``: the capsules (p0, p1, radius) [m, base] with what is fixed to them,
        default ``capsules``), or in the SELF_DILATE_RAD band around it within SELF_BAND_M.
        Memory is not used where its point lies inside ``capsules`` (the modelled robot).
        Learns the pixels farther than LEARN_MARGIN_M from the robot and outside the gripper's
        regions: a robot point that depth noise or calibration error put outside the robot's
        image or margin must not be remembered as an obstacle where it goes next."""
        if depth_m.shape != view.hw:
            raise ValueError(f"depth image {depth_m.shape} does not match the camera's {view.hw}")
        key = view.T_world_cam.tobytes() + view.K.tobytes() + bytes(str(view.hw), "ascii")
        if self.depth is None or key != self._key:
            self.depth, self._key = np.zeros(view.hw), key
        memory = self.depth
        T_world_base = view.T_world_cam @ np.linalg.inv(T_base_cam)
        R, t = T_world_base[:3, :3], T_world_base[:3, 3]
        outline = capsules if outline is None else outline
        rendered = capsule_depth(view, [(R @ a + t, R @ b + t, r) for a, b, r in outline])
        inside = np.isfinite(rendered)
        f = float(max(view.K[0, 0], view.K[1, 1]))
        band = dilate(inside, math.ceil(SELF_DILATE_RAD * f)) & ~inside
        z_near = float(rendered[inside].min()) if inside.any() else np.inf
        near = dilate(inside, math.ceil(f * LEARN_MARGIN_M / z_near)) if inside.any() else inside
        a, b, r = gripper.bounds
        near |= robot_mask(view, [(R @ a + t, R @ b + t, r)])
        T_tool = gripper.T_base_tool0
        tcp = T_tool[:3, 3] + GRIPPER.tcp_depth * T_tool[:3, 2]
        if gripper.held is None:
            self.held = None
        else:
            self.held = self.held or HeldObject()
            near |= robot_mask(view, [(R @ tcp + t, R @ tcp + t, HELD_REACH_M)])
        valid = depth_m > 0.0
        far = valid & ~near
        memory[far] = depth_m[far]
        v, u = np.nonzero(near & valid)
        p = _points(depth_m, view, v, u, T_base_cam)
        gap = _surface_gap(p, outline)
        robot = np.where(inside[v, u], gap < SELF_MARGIN_M, band[v, u] & (gap < SELF_BAND_M))
        drop = robot | gripper.contains(p)
        learn = ~drop & (gap >= LEARN_MARGIN_M)
        if self.held is not None:  # what is near the grip may be held: learn it, never remember
            reach = ~drop & (np.linalg.norm(p - tcp, axis=1) < HELD_REACH_M)
            self.held.observe(depth_m, view, T_base_cam, T_tool, v[reach], u[reach])
            drop |= self.held.contains(p, T_tool)
            learn &= ~reach
        memory[v[learn], u[learn]] = depth_m[v[learn], u[learn]]
        out = depth_m.copy()
        out[v[drop], u[drop]] = 0.0
        hidden = np.zeros(view.hw, dtype=bool)
        hidden[v[robot], u[robot]] = True
        v, u = np.nonzero((hidden | ~valid) & (memory > 0.0))
        p = _points(memory, view, v, u, T_base_cam)
        use = (_surface_gap(p, capsules) >= 0.0) & ~gripper.contains(p)
        if self.held is not None:
            use &= ~self.held.contains(p, T_tool)
        out[v[use], u[use]] = memory[v[use], u[use]]
        return out


class DepthObservation(Protocol):
    """What the environment is built from (``learning.deploy.policy.Observation`` is one):
    depth_m (H, W) [m, 0 = no return] aligned with the external camera ``ext_view`` (world
    frame), the robot's measured state, T_world_base (4x4 [m]) and when the depth frame was
    taken (depth_t_ns [ns, the states' clock]; None: unknown, taken with ``robot``)."""

    @property
    def depth_m(self) -> FloatArray | None: ...
    @property
    def depth_t_ns(self) -> int | None: ...
    @property
    def ext_view(self) -> View: ...
    @property
    def robot(self) -> RobotState: ...
    @property
    def T_world_base(self) -> FloatArray: ...


@dataclass(frozen=True)
class DepthFrame:
    """A :class:`DepthObservation` from one external camera frame: depth_m (H, W) [m], the
    camera's view (world frame), the robot's measured state then, T_world_base (4x4 [m]), the
    frame's time [ns] (None: unknown)."""

    depth_m: FloatArray | None
    ext_view: View
    robot: RobotState
    T_world_base: FloatArray
    depth_t_ns: int | None = None


def robot_environment(obs: DepthObservation, memory: SceneMemory, voxel: float = 0.01,
                      exclude: Sequence[Capsule] = ()) -> Environment:  # fmt: skip
    """The obstacles of ``obs``'s depth frame in the robot base frame (module docstring),
    queried with no grasp zone. memory: the camera's scene memory, updated; voxel: cloud voxel
    [m]; exclude: capsules (p0, p1, radius) [m, base] whose points are dropped (the operator)."""
    if obs.depth_m is None:
        raise ValueError("the observation has no depth image")
    depth = np.asarray(obs.depth_m, dtype=np.float64)
    s = max(1, -(-depth.shape[1] // MAX_WIDTH_PX))
    depth = depth[::s, ::s]
    view = obs.ext_view.resized(depth.shape)
    gripper = GripperRegions.at(obs.robot)
    p0, p1, r = capsules_in_base(obs.robot.q, opening_m=gripper.opening_m)
    capsules = [(a, b, float(rad)) for a, b, rad in zip(p0, p1, r, strict=True)]
    outline = [(a, b, rad + TOOL_ATTACHMENT_M if c.name == "gripper" else rad)
               for (a, b, rad), c in zip(capsules, LINK_CAPSULES, strict=True)]  # fmt: skip
    T_base_cam = np.linalg.inv(obs.T_world_base) @ obs.ext_view.T_world_cam
    if exclude:
        depth = _without(depth, view, T_base_cam, exclude)
    fused = memory.fuse(depth, view, T_base_cam, capsules, gripper, outline)
    return Environment.from_depth(fused, view.K, T_base_cam, voxel=voxel, grasp_zone_radius=0.0)


def _without(depth_m: FloatArray, view: View, T_base_cam: FloatArray,
             capsules: Sequence[Capsule]) -> FloatArray:  # fmt: skip
    """``depth_m`` [m] with the pixels whose point lies within OPERATOR_MARGIN_M of
    ``capsules`` [m, base] made holes."""
    T_world_base = view.T_world_cam @ np.linalg.inv(T_base_cam)
    R, t = T_world_base[:3, :3], T_world_base[:3, 3]
    grown = [(R @ a + t, R @ b + t, r + OPERATOR_MARGIN_M) for a, b, r in capsules]
    v, u = np.nonzero(robot_mask(view, grown) & (depth_m > 0.0))
    gap = _surface_gap(_points(depth_m, view, v, u, T_base_cam), list(capsules))
    inside = gap < OPERATOR_MARGIN_M
    out = depth_m.copy()
    out[v[inside], u[inside]] = 0.0
    return out


#: How many measured states :class:`EnvironmentUpdater` keeps to find the one a depth frame was
#: taken with: 1.3 s at 25 Hz, more than any frame the observation's staleness check lets by.
STATE_HISTORY = 32


def state_at(states: Sequence[RobotState], t_ns: int) -> RobotState:
    """The state of ``states`` (not empty) measured nearest ``t_ns`` [ns]."""
    return min(states, key=lambda s: abs(s.t_ns - t_ns))


@dataclass
class EnvironmentUpdater:
    """Rebuilds the gate's environment (:func:`robot_environment`) from the observation's
    depth every ``every`` calls, at the measured state nearest the depth frame's time among the
    observations' (module docstring); voxel: cloud voxel [m]; memory: the external camera's."""

    gate: SafetyGate
    every: int = 5
    voxel: float = 0.01
    memory: SceneMemory = field(default_factory=SceneMemory)
    _count: int = 0
    _states: deque[RobotState] = field(default_factory=lambda: deque(maxlen=STATE_HISTORY))

    def __call__(self, obs: DepthObservation, exclude: Sequence[Capsule] = ()) -> None:
        self._count += 1
        self._states.append(obs.robot)
        if obs.depth_m is None or (self._count - 1) % self.every:
            return
        t = obs.depth_t_ns
        state = obs.robot if t is None else state_at(self._states, t)
        frame = DepthFrame(obs.depth_m, obs.ext_view, state, obs.T_world_base, t)
        self.gate.set_environment(robot_environment(frame, self.memory, self.voxel, exclude))
