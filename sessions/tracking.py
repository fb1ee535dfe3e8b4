"""From a TCP target to a robot the operator can see: the session's view of ``core``.

``RobotTracker`` (modalities ``robot`` and ``teleop``, whose IK target drives the real arm:
``sessions.teleop``) runs ``core.feasibility.FeasibilityMonitor`` (IK on the
current branch, limits, speed, self/environment collision, revert-and-realign) and maps the
thumb–index distance to the gripper with ``core.gripper.GripperMapper``. ``HandTracker``
(``hand``, ``rollout``) records poses only: it allows recording whenever the hand is
tracked. Frames: ``T_base_tcp`` TCP in the robot base; ``T_world_wrist`` and ``hand_world`` in
world.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from hal.types import FloatArray, RgbdFrame
from sessions.scene_prior import StaticScenePrior, subsample

if TYPE_CHECKING:
    from core.feasibility import FeasibilityEvent, FeasibilityMonitor, StepResult

HAND_LOST = "hand_lost"


@dataclass(frozen=True)
class TrackResult:
    """The outcome of one target. state: ``tracking`` | ``infeasible`` | ``awaiting_realign``;
    reason: why not tracking (a FeasibilityReason value, ``hand_lost`` or ``stale``), or None.
    q (6,) [rad] shown (the last valid one while not tracking), None in hand-only modalities.
    clearance: per-link environment clearance [m] of q (empty without an environment);
    realign_distance: distance [m] from the target to the held TCP pose (None while tracking);
    events: the feasibility transitions of this step (``core.feasibility.FeasibilityEvent``)."""

    state: str
    reason: str | None
    recording_allowed: bool
    q: FloatArray | None = None
    q_source: str = "virtual"
    solution_index: int | None = None
    n_solutions: int = 0
    T_base_tcp: FloatArray | None = None
    T_world_wrist: FloatArray | None = None
    hand_world: FloatArray | None = None
    gripper_opening: float | None = None
    gripper_closed: bool = False
    finger_distance: float = float("nan")
    clearance: Mapping[str, float] = field(default_factory=dict)
    realign_distance: float | None = None
    events: tuple[FeasibilityEvent, ...] = ()


class Tracker(Protocol):
    def default_wrist_tcp(self) -> FloatArray: ...
    def tcp(self) -> FloatArray: ...
    def world_from_head(self, T_track_head: FloatArray) -> FloatArray: ...
    def step(self, T_base_tcp: FloatArray | None, t_ns: int, finger_distance: float,
             T_world_wrist: FloatArray | None,
             hand_world: FloatArray | None) -> TrackResult: ...  # fmt: skip
    def next_solution(self, t_ns: int) -> TrackResult | None: ...
    def set_environment(self, frame: RgbdFrame, T_base_cam: FloatArray, exclude: list[Any],
                        voxel: float, held: Sequence[Any] = ...) -> None: ...  # fmt: skip
    def force_stale(self, t_ns: int) -> tuple[FeasibilityEvent, ...]: ...
    def base_moved(self) -> None: ...
    def hold_at(self, q: FloatArray) -> None: ...


class _Common:
    """World frame, hand-to-TCP offset and gripper mapping shared by both trackers."""

    def __init__(self, gripper_close_m: float = 0.055, gripper_open_m: float = 0.07) -> None:
        from core.gripper import GripperMapper

        self._gripper = GripperMapper.from_thresholds_m(gripper_close_m, gripper_open_m)

    def default_wrist_tcp(self) -> FloatArray:
        """The pinch point between thumb and index tips in the protocol's wrist frame (x along
        the fingers, z out of the back of the hand; docs/protocol.md), TCP z = approach."""
        from core.frames import T_WRIST_PINCH  # the hand model both headset backends share

        return np.asarray(T_WRIST_PINCH, dtype=np.float64)

    def tcp(self) -> FloatArray:
        from core.robot import DEFAULT_TCP

        return np.asarray(DEFAULT_TCP, dtype=np.float64)

    def world_from_head(self, T_track_head: FloatArray) -> FloatArray:
        from core.frames import world_from_head

        # track frame: z up, and every body (the head too) looks along its x (docs/protocol.md)
        T = world_from_head(T_track_head, up_track=(0.0, 0.0, 1.0), forward_head=(1.0, 0.0, 0.0))
        return np.asarray(T, dtype=np.float64)

    def _grip(self, finger_distance: float) -> tuple[float | None, bool]:
        if not np.isfinite(finger_distance):
            return None, False
        cmd = self._gripper.update(finger_distance)
        return float(cmd.opening), bool(cmd.closed)


class HandTracker(_Common):
    """Hand-only recording: no robot, recording allowed while the hand is tracked."""

    def step(self, T_base_tcp: FloatArray | None, t_ns: int, finger_distance: float,
             T_world_wrist: FloatArray | None,
             hand_world: FloatArray | None) -> TrackResult:  # fmt: skip
        opening, closed = self._grip(finger_distance)
        lost = T_world_wrist is None
        return TrackResult(
            state="tracking", reason=HAND_LOST if lost else None, recording_allowed=not lost,
            T_base_tcp=T_base_tcp, T_world_wrist=T_world_wrist, hand_world=hand_world,
            gripper_opening=opening, gripper_closed=closed, finger_distance=finger_distance,
        )  # fmt: skip

    def next_solution(self, t_ns: int) -> TrackResult | None:
        return None

    def set_environment(self, frame: RgbdFrame, T_base_cam: FloatArray, exclude: list[Any],
                        voxel: float, held: Sequence[Any] = ()) -> None:  # fmt: skip
        return None

    def force_stale(self, t_ns: int) -> tuple[FeasibilityEvent, ...]:
        return ()

    def base_moved(self) -> None:
        return None

    def hold_at(self, q: FloatArray) -> None:
        return None


class RobotTracker(_Common):
    """The virtual robot: feasibility monitor + gripper mapper."""

    def __init__(self, monitor: FeasibilityMonitor | None = None, environment_margin_m: float = 0.0,
                 scene_prior: bool = True, table_z_m: float | None = None,
                 **gripper: float) -> None:  # fmt: skip
        super().__init__(**gripper)
        from core.feasibility import FeasibilityConfig, FeasibilityMonitor

        if monitor is None:
            cfg = FeasibilityConfig(environment_margin=environment_margin_m, table_z=table_z_m)
            monitor = FeasibilityMonitor(tcp=self.tcp(), config=cfg)
        self.monitor = monitor
        self.scene = StaticScenePrior() if scene_prior else None
        self._last: TrackResult | None = None
        self._started = False

    def _start_near_home(self, T_base_tcp: FloatArray) -> None:
        """Begin on the solution of the first target chosen by ``core.ik.start_solution``
        (elbow up, posture nearest home)."""
        from core.ik import start_solution

        q0 = start_solution(T_base_tcp, self.tcp())
        if q0 is not None:
            self.monitor.reset(q0)
        self._started = True

    def _result(self, r: StepResult, T_base_tcp: FloatArray | None, finger: float,
                T_world_wrist: FloatArray | None,
                hand: FloatArray | None) -> TrackResult:  # fmt: skip
        opening, closed = self._grip(finger)
        return TrackResult(
            state=r.state.value, reason=None if r.reason is None else r.reason.value,
            recording_allowed=bool(r.recording_allowed), q=np.asarray(r.q, dtype=np.float64),
            solution_index=r.solution_index, n_solutions=int(r.n_solutions),
            T_base_tcp=T_base_tcp, T_world_wrist=T_world_wrist, hand_world=hand,
            gripper_opening=opening, gripper_closed=closed, finger_distance=finger,
            clearance=dict(r.clearance), realign_distance=r.realign_distance, events=r.events,
        )  # fmt: skip

    def step(self, T_base_tcp: FloatArray | None, t_ns: int, finger_distance: float,
             T_world_wrist: FloatArray | None,
             hand_world: FloatArray | None) -> TrackResult:  # fmt: skip
        if T_base_tcp is None:
            last = self._last
            if last is None:
                return TrackResult("tracking", HAND_LOST, False)
            return TrackResult(last.state, HAND_LOST, False, q=last.q,
                               solution_index=last.solution_index, n_solutions=last.n_solutions,
                               hand_world=hand_world, T_base_tcp=None)  # fmt: skip
        if not self._started:
            self._start_near_home(T_base_tcp)
        r = self.monitor.step(T_base_tcp, int(t_ns))
        self._last = self._result(r, T_base_tcp, finger_distance, T_world_wrist, hand_world)
        return self._last

    def next_solution(self, t_ns: int) -> TrackResult | None:
        if self._last is None:
            return None
        r = self.monitor.next_solution(int(t_ns))
        last = self._last
        self._last = self._result(r, last.T_base_tcp, last.finger_distance, last.T_world_wrist,
                                  last.hand_world)  # fmt: skip
        return self._last

    def set_environment(self, frame: RgbdFrame, T_base_cam: FloatArray, exclude: list[Any],
                        voxel: float, held: Sequence[Any] = ()) -> None:  # fmt: skip
        """Rebuild the environment from a camera frame. exclude: the operator's hand and arm,
        held: an object in the gripper (capsules (p0, p1, r) in base [m]). With the scene
        prior the hand and arm are replaced by the scene remembered behind them
        (``StaticScenePrior``), else their points are dropped; points in the held capsule are
        dropped, remembered or not (the object may have come from there)."""
        from core.collision import Environment

        K = frame.intrinsics.K
        depth, drop = frame.depth, [*exclude, *held]
        if self.scene is not None:
            depth, K = subsample(depth, K)
            depth = self.scene.fuse(depth, frame.depth_scale, K, T_base_cam, exclude, held)
            drop = list(held)
        # raw Z16 + scale: from_depth converts only the pixels it samples
        env = Environment.from_depth(depth, K, T_base_cam, exclude=drop, voxel=voxel,
                                     depth_scale=frame.depth_scale)  # fmt: skip
        self.monitor.set_environment(env)

    def force_stale(self, t_ns: int) -> tuple[FeasibilityEvent, ...]:
        from core.feasibility import FeasibilityReason

        r = self.monitor.force_infeasible(FeasibilityReason.STALE, int(t_ns))
        if self._last is not None:
            self._last = dataclasses.replace(self._last, state=r.state.value,
                                             reason=FeasibilityReason.STALE.value,
                                             recording_allowed=False)  # fmt: skip
        return r.events

    def hold_at(self, q: FloatArray) -> None:
        """While paused, hold ``q`` (the measured arm in teleoperation; see
        FeasibilityMonitor.hold_at)."""
        self.monitor.hold_at(q)

    def base_moved(self) -> None:
        """The base moved under a fixed hand: the target jumps, so start tracking afresh."""
        if self._last is not None and self._last.q is not None:
            self.monitor.reset(self._last.q)


def make_tracker(modality: str, gripper_close_m: float = 0.055, gripper_open_m: float = 0.07,
                 environment_margin_m: float = 0.0, scene_prior: bool = True,
                 table_z_m: float | None = None) -> Tracker:  # fmt: skip
    """The tracker of a modality; gripper_close_m / gripper_open_m: pinch distances [m] below
    which the binary gripper command closes and above which it opens again;
    environment_margin_m: clearance to the depth cloud below which the robot is in collision [m]
    (depth noise and voxelisation make the cloud's surface uncertain by about this much);
    scene_prior: remember the scene behind the operator (``sessions.scene_prior``);
    table_z_m: z of the table top in the robot base frame [m] that the robot's links must stay
    above (``core.feasibility.FeasibilityConfig.table_z``), None for no table plane."""
    if modality in ("robot", "teleop"):
        return RobotTracker(environment_margin_m=environment_margin_m, scene_prior=scene_prior,
                            table_z_m=table_z_m, gripper_close_m=gripper_close_m,
                            gripper_open_m=gripper_open_m)  # fmt: skip
    return HandTracker(gripper_close_m, gripper_open_m)
