"""MockWorld: a seeded, deterministic simulation of the workspace the console works with.

World frame: z up, origin at the centre of the table top (the table top is z = 0). The operator
stands at -x looking along +x; the robot base is on the table at +x facing the operator; the
external camera stands to the operator's right. The headset tracking frame of the mock headset
*is* world (a real headset's tracking frame differs; the session engine must not assume it).

Time: ``t_ns`` is world time in integer nanoseconds. In as-fast-as-possible mode it starts at 1 s
and moves only in ``step(dt_s)``; with ``realtime=True`` it starts at ``time.monotonic_ns()`` and a
background thread (``start``/``stop``) advances it at wall-clock rate, so timestamps are on the
console's monotonic clock. Physics runs in fixed 4 ms substeps either way.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np

from core.board import DEFAULT_BOARD
from core.robot import GRIPPER
from hal.base import RevealedPoses
from hal.jpeg import encode_jpeg
from hal.mock import render_scene
from hal.mock.calibration import (
    GRIPPER_PLATE,
    T_TOOL0_PLATE,
    FreedriveGuide,
    MockTruth,
    board_pose,
)
from hal.mock.geometry import inv, look_at
from hal.mock.hand import HandNoise, hand_joints_world
from hal.mock.objects import (
    Holder,
    ObjectState,
    SimObject,
    grasp_width,
    pinch_in_grasp_region,
)
from hal.mock.operator import BODY_XY, HEAD_Z, TaskOperator
from hal.mock.physics import release, step_fall
from hal.mock.robot_sim import RobotSim
from hal.mock.scene import (
    external_camera_pose,
    on_table,
    random_base,
    random_clutter,
    random_objects,
)
from hal.mock.sensors import (
    DEPTH_SCALE,
    EGO_T_HEAD_CAM,
    color_effects,
    egocentric_camera,
    external_camera,
    realsense_depth,
)
from hal.mock.tasks import success
from hal.mock.world_config import WorldConfig
from hal.types import EgocentricImage, FloatArray, HeadsetSample, RgbdFrame

__all__ = ["MockWorld", "WorldConfig"]

SUBSTEP_S = 0.004
#: The head-fixed camera (``T_world_head_cam``): at the operator's eye over the body, looking
#: at the middle of the table, optical frame in world [m].
HEAD_FIXED_T_WORLD_CAM = look_at((BODY_XY[0] + 0.05, BODY_XY[1], HEAD_Z), (0.05, 0.0, 0.0))
HEAD_FIXED_T_WORLD_CAM.setflags(write=False)
#: Grasp thresholds [m]: the fingers hold an object once they are within this of its width, and
#: let go once they open this much wider than it.
GRASP_MARGIN = 0.006
RELEASE_MARGIN = 0.012


class MockWorld:
    """The simulated workspace: table, task objects, scripted operator, kinematic UR3e, cameras.

    Thread-safe: every public method takes the world's lock; the renders hold it only while
    they copy the scene, not while they ray cast.
    """

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._generation = 0
        self.reset(self.config.seed)

    # ------------------------------------------------------------ episode
    def reset(self, seed: int | None = None) -> None:
        """Start a new episode: new object poses, base pose, camera jitter and operator habits."""
        with self._lock:
            self._generation += 1
            self.seed = self.config.seed if seed is None else int(seed)
            rng = np.random.default_rng(self.seed)
            self._noise_rng = np.random.default_rng([self.seed, 1])
            cfg = self.config
            self.objects: list[SimObject] = random_objects(cfg.task, rng, cfg.randomize_colors)
            self.clutter = random_clutter(cfg.task, cfg.clutter, rng)
            self.T_world_base = random_base(rng, cfg.base_jitter_m, cfg.base_jitter_deg)
            self.T_world_cam = external_camera_pose(rng, 0.01)
            fixed = cfg.fixed_setup_seed
            setup_seed = self.seed if fixed is None else fixed
            if fixed is not None:  # the set-up of that seed; rng still drew the same as before
                srng = np.random.default_rng(setup_seed)
                random_objects(cfg.task, srng, cfg.randomize_colors)
                random_clutter(cfg.task, cfg.clutter, srng)
                self.T_world_base = random_base(srng, cfg.base_jitter_m, cfg.base_jitter_deg)
                self.T_world_cam = external_camera_pose(srng, 0.01)
            # streams of their own, so adding them left every other draw of a seed unchanged
            self.T_world_board = board_pose(np.random.default_rng([setup_seed, 2]), DEFAULT_BOARD)
            self._hand_noise = HandNoise(cfg.hand_noise_mm, np.random.default_rng([self.seed, 3]))
            self.robot_sim = RobotSim(self.T_world_base)
            self.freedrive = FreedriveGuide(self.T_world_base)
            self.operator = TaskOperator(cfg.task, self, rng, cfg.p_too_fast, cfg.p_too_low,
                                         watch_robot=self.robot_tcp if cfg.mode == "teleop"
                                         else None)  # fmt: skip
            self.show_robot = cfg.robot_visible
            self.show_operator = cfg.mode in ("human", "teleop")
            self._t0_ns = time.monotonic_ns() if cfg.realtime else 1_000_000_000
            self._t_s = 0.0
            self._prev_pinch = self.operator.T_world_pinch[:3, 3].copy()
            self._prev_tcp = self.robot_sim.T_world_tcp[:3, 3].copy()
            self._prev_opening = self.robot_sim.opening_m
            self._headset_period_s = 1.0 / cfg.headset_rate_hz
            self._headset_next_s = 0.0
            self._headset_seq = 0
            self._image_seq = 0
            self._frame_number = 0
            self._sample = self._capture_sample()

    @property
    def lock(self) -> threading.RLock:
        """The world's re-entrant lock: hold it to read or command several things atomically."""
        return self._lock

    @property
    def t_ns(self) -> int:
        """World time [ns] (monotonic)."""
        return self._t0_ns + round(self._t_s * 1e9)

    @property
    def task(self) -> str:
        return self.config.task

    @property
    def generation(self) -> int:
        """How many times the world was (re)started (1 after construction): each is a new
        set-up with its own base and camera poses."""
        return self._generation

    @property
    def realtime(self) -> bool:
        return self.config.realtime

    def truth(self) -> MockTruth:
        """The true set-up (base, camera, board, gripper plate mount) for the calibrate CLI's error
        report and tests only: a session must use ``revealed`` or stored calibrations."""
        with self._lock:
            return MockTruth(self.T_world_base.copy(), self.T_world_cam.copy(),
                             self.T_world_board.copy(), T_TOOL0_PLATE.copy(), DEFAULT_BOARD,
                             GRIPPER_PLATE)  # fmt: skip

    @property
    def revealed(self) -> RevealedPoses | None:
        """The true base and camera poses handed to sessions, None when
        ``config.reveal_calibration`` is false (then only ``truth()`` has them)."""
        with self._lock:
            if not self.config.reveal_calibration:
                return None
            return RevealedPoses(self.T_world_base.copy(), self.T_world_cam.copy())

    def describe(self) -> dict[str, object]:
        """The world's settings and the seed of the running episode (stored with episodes; a
        fixed set-up's seed is stored explicitly, so a replay rebuilds that set-up)."""
        return {**dataclasses.asdict(self.config), "seed": self.seed,
                "setup_seed": self.config.fixed_setup_seed}  # a replay keeps the set-up

    # --------------------------------------------------------------- time
    def step(self, dt_s: float) -> None:
        """Advance the world by ``dt_s`` [s] in 4 ms substeps (as-fast-as-possible mode)."""
        if not np.isfinite(dt_s) or dt_s < 0:
            raise ValueError(f"dt_s must be a finite duration >= 0 [s], got {dt_s}")
        with self._lock:
            remaining = float(dt_s)
            while remaining > 1e-12:
                h = min(SUBSTEP_S, remaining)
                self._substep(h)
                remaining -= h

    def _substep(self, h: float) -> None:
        self._t_s += h
        if self.show_operator:
            self.operator.step(self._t_s)
        q_guided = self.freedrive.step(h)
        if q_guided is not None:  # freedrive: the person's hands set the joints
            self.robot_sim.q, self.robot_sim.q_target = q_guided, q_guided.copy()
            self.robot_sim.qd[:] = 0.0
        self.robot_sim.step(h)
        self._update_hand_grasp(h)
        self._update_gripper_grasp(h)
        for obj in self.objects:
            step_fall(obj, self.objects, h)
        while self._t_s >= self._headset_next_s:
            self._sample = self._capture_sample()
            jitter = self._noise_rng.uniform(-0.0008, 0.0008)
            self._headset_next_s += self._headset_period_s + jitter

    def start(self) -> None:
        """Run the world at wall-clock rate in a background thread (realtime mode)."""
        if not self.config.realtime:
            raise RuntimeError("world.start(): realtime=False; advance with step(dt_s) instead")
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mock-world", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the background thread (no-op when not running)."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                lag_s = (time.monotonic_ns() - self.t_ns) * 1e-9
            if lag_s > 0:
                # cap a catch-up step so a stalled process does not freeze the world for long
                self.step(min(lag_s, 0.1))
            self._stop.wait(SUBSTEP_S)

    # ------------------------------------------------------------ objects
    def object_pose(self, name: str) -> FloatArray:
        """Pose of object ``name`` in world (bottom-centre frame), 4x4 copy."""
        return self._object(name).T_world.copy()

    def robot_tcp(self) -> FloatArray:
        """The robot's TCP in world (4x4 copy [m]): what a teleoperator watches."""
        with self._lock:
            return np.array(self.robot_sim.T_world_tcp, dtype=np.float64)

    def hand_grip(self, name: str) -> FloatArray | None:
        obj = self._object(name)
        if obj.holder is Holder.HAND and obj.T_holder_obj is not None:
            return obj.T_holder_obj.copy()
        return None

    def _object(self, name: str) -> SimObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"no object {name!r}; objects: {[o.name for o in self.objects]}")

    def object_states(self) -> list[ObjectState]:
        with self._lock:
            return [o.state() for o in self.objects]

    def success(self) -> bool:
        """The task's success predicate on the current object states."""
        return success(self.config.task, self.object_states())

    def _update_hand_grasp(self, h: float) -> None:
        op = self.operator
        p = op.T_world_pinch[:3, 3]
        v = (p - self._prev_pinch) / h
        self._prev_pinch = p.copy()
        if self.config.mode == "human":  # a teleoperator's hand holds nothing: the robot does
            self._grasp_logic(Holder.HAND, op.T_world_pinch, op.aperture, v)

    def _update_gripper_grasp(self, h: float) -> None:
        if self.config.mode == "human":
            return
        rs = self.robot_sim
        T = rs.T_world_tcp
        v = (T[:3, 3] - self._prev_tcp) / h
        self._prev_tcp = T[:3, 3].copy()
        # a gripper grasps only while its fingers close: run into an object already closed (or
        # standing still) and it pushes past it, it does not pick it up
        closing = rs.opening_m < self._prev_opening - 1e-9
        self._prev_opening = rs.opening_m
        held = self._grasp_logic(Holder.GRIPPER, T, rs.opening_m, v, may_grasp=closing)
        rs.gripper_block = None if held is None else held / GRIPPER.stroke

    def _grasp_logic(
        self, holder: Holder, T_pinch: FloatArray, aperture: float, v: FloatArray,
        may_grasp: bool = True,
    ) -> float | None:
        """Attach, carry or release objects for one holder; returns the held object's width [m].
        may_grasp: whether a new object can be attached now (a gripper only while closing).
        A carried object is never pushed into the table top: pressed onto it, it slips up
        in the fingers instead."""
        for obj in self.objects:
            if obj.holder is holder and obj.T_holder_obj is not None:
                width = grasp_width(obj.shape, inv(obj.T_holder_obj))
                if aperture > width + RELEASE_MARGIN:
                    release(obj, v)
                    return None
                obj.T_world = T_pinch @ obj.T_holder_obj
                if obj.T_world[2, 3] < 0.0 and on_table(obj.T_world[:2, 3]):
                    obj.T_world[2, 3] = 0.0
                    obj.T_holder_obj = inv(T_pinch) @ obj.T_world
                return width
        if not may_grasp:
            return None
        for obj in self.objects:
            if obj.holder is not Holder.NONE or obj.fall_vz is not None:
                continue
            T_obj_pinch = inv(obj.T_world) @ T_pinch
            width = grasp_width(obj.shape, T_obj_pinch)
            if aperture <= width + GRASP_MARGIN and pinch_in_grasp_region(obj.shape, T_obj_pinch):
                obj.holder = holder
                obj.T_holder_obj = inv(T_obj_pinch)
                return width
        return None

    # ------------------------------------------------------------ sensors
    def _capture_sample(self) -> HeadsetSample:
        op = self.operator
        T_wrist, joints = self._hand_noise.apply(
            self._t_s, op.T_world_wrist, hand_joints_world(op.T_world_wrist, op.aperture))
        t_ns = self.t_ns
        self._headset_seq += 1
        return HeadsetSample(
            seq=self._headset_seq,
            headset_t_ns=t_ns,
            t_ns=t_ns,
            T_head=op.T_world_head,
            T_wrist=T_wrist,
            hand_joints=joints,
            hand_confidence=1.0,
            controller=op.controller,
        )

    def headset_sample(self) -> HeadsetSample:
        """The newest headset sample (taken at the last 72-90 Hz headset tick)."""
        with self._lock:
            return self._sample

    def render_external(self) -> RgbdFrame:
        """Colour + depth of the stationary external RGB-D camera (RealSense D435-like)."""
        return self.render_fixed(self.T_world_cam, "mock-d435")

    @property
    def T_world_head_cam(self) -> FloatArray:
        """A camera fixed near the operator's typical head viewpoint (over the body, at eye
        height, looking at the table centre), optical frame in world [m]: where deployment
        mounts its egocentric camera, as the paper does."""
        return HEAD_FIXED_T_WORLD_CAM.copy()

    def render_fixed(self, T_world_cam: FloatArray, serial: str) -> RgbdFrame:
        """Colour + depth of a stationary RGB-D camera (D435-like intrinsics) at ``T_world_cam``
        (optical frame in world [m]).

        Only the scene snapshot is taken under the world's lock; the ray casting runs outside
        it, so ``step`` and the headset stream go on while a frame renders."""
        with self._lock:
            self._frame_number += 1
            scene = render_scene.snapshot(self)
            rng = self._render_rng() if self.config.depth_noise else None
            t_ns, n = self.t_ns, self._frame_number
        cam = external_camera(self.config.width, self.config.height)
        color, depth = render_scene.render(scene, cam, T_world_cam, post=color_effects(rng))
        depth_u16 = realsense_depth(depth, rng)
        return RgbdFrame(color, depth_u16, DEPTH_SCALE, cam.intrinsics, t_ns, serial, n)

    def render_egocentric(self, quality: int = 80) -> EgocentricImage:
        """The headset's passthrough view from the head pose, as a JPEG, rendered natively at
        ``config.width`` x ``config.height``, with its intrinsics and the camera's pose in the
        head frame (``EGO_T_HEAD_CAM``); like ``render_external`` it renders unlocked."""
        with self._lock:
            # passthrough never sees the virtual robot, only a real one (robot, teleop mode)
            scene = render_scene.snapshot(self, with_robot=self.config.mode != "human")
            T_head = self.operator.T_world_head
            self._image_seq += 1
            t_ns, seq = self.t_ns, self._image_seq
        cam = egocentric_camera(self.config.width, self.config.height)
        # the head moves, so nothing of this view can be cached
        color, _ = render_scene.render(scene, cam, T_head @ EGO_T_HEAD_CAM, cache_static=False)
        return EgocentricImage(seq, t_ns, t_ns, encode_jpeg(color, quality), T_head,
                               cam.intrinsics, EGO_T_HEAD_CAM.copy())  # fmt: skip

    def _render_rng(self) -> np.random.Generator:
        """An independent noise stream for one frame. Spawning draws nothing from the world's
        stream, so frames rendered outside the lock, in any order or number, leave the headset
        timing jitter of a seed unchanged."""
        return self._noise_rng.spawn(1)[0]
