"""Closed-loop evaluation in the mock world: seeded rollouts, success rate, time to completion.

Each rollout builds a fresh ``MockWorld`` in robot mode (seed = seed + i), moves the arm to a
typical start configuration of the training data (medoid), then runs the deployment control loop
stepping the world in lockstep (inference synchronous, so results do not depend on CPU speed)
until the task succeeds, the loop stops (safety gate, stale data) or ``max_time_s`` passes.

The policy sees what a real deployment would: its ``ext`` view from the world's external camera,
its egocentric view (``ego``, or a view recorded from a camera named ``HEAD_CAMERA``) from a
camera fixed near the operator's typical head viewpoint (``mount = "head_fixed"``), as the
paper mounts a D455 there; nobody wears a headset at deployment.

Each rollout also says what the arm truly touched, judged by the mock's truth as
``world.success()`` judges success (the control path never sees it): at a stop, the true
surface nearest the commanded configuration and its clearance ("stopped: environment_collision
(block top -15.7 mm true): finger_left ..." is a real contact, "(table +48.0 mm true)" a false
stop), and the first time the measured arm was truly inside something (a contact the gate let
through, or saw late).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.environment import capsules_in_base
from core.geometry import point_segment_distance
from core.robot import LINK_CAPSULES
from core.safety import SafetyConfig
from hal.config import PRIMARY_CAMERA
from hal.mock.camera import MockCamera
from hal.mock.config import MockCameraConfig
from hal.mock.headset import MockHeadset
from hal.mock.objects import Holder, ObjectKind
from hal.mock.robot import MockRobot
from hal.mock.scene import TABLE_CENTER, TABLE_HALF
from hal.mock.tasks import TASKS
from hal.mock.world import MockWorld
from hal.mock.world_config import WorldConfig
from hal.types import FloatArray
from learning.checkpoint import PolicyBundle, load_policy, read_tasks
from learning.deploy.loop import DeployConfig
from learning.deploy.runner import deploy_calibration
from learning.deploy.session import camera_offset, make_loop, start_configuration, view_offsets
from learning.deploy.sources import resolve_views

#: The name of the camera fixed near the operator's head viewpoint in an evaluation.
HEAD_CAMERA = "head_cam"

log = logging.getLogger(__name__)

#: The capsules judged against the truth: those the gate checks against the table (the base and
#: shoulder stand on it).
_JUDGED = [i for i, c in enumerate(LINK_CAPSULES)
           if c.name not in SafetyConfig().hard_limit_exempt]  # fmt: skip
#: Points on a bowl's wall (a few mm apart): (fraction of the height, angle [rad]).
_BOWL_WALL = np.random.default_rng(0).uniform((0.0, 0.0), (1.0, 2 * np.pi), (3000, 2))


def _axis_samples(step_m: float = 0.002) -> tuple[NDArray[np.intp], FloatArray]:
    """Samples along the judged capsules' axes, at most ``step_m`` [m] apart: each one's
    capsule index and fraction of the way from p0 to p1."""
    index, fraction = [], []
    for i in _JUDGED:
        n = max(2, math.ceil(math.dist(LINK_CAPSULES[i].p0, LINK_CAPSULES[i].p1) / step_m) + 1)
        index.append(np.full(n, i))
        fraction.append(np.linspace(0.0, 1.0, n))
    return np.concatenate(index), np.concatenate(fraction)


_AXIS_CAPSULE, _AXIS_FRACTION = _axis_samples()


def _box_sdf(p: FloatArray, T: FloatArray, half: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Signed distance [m] of points (M, 3) [world] to a box (centre pose T, half extents),
    and the axis (0-2) of each point's nearest face."""
    d = np.abs((p - T[:3, 3]) @ T[:3, :3]) - half
    sdf = np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)
    return sdf, np.argmax(d, axis=1)


def true_contact(world: MockWorld, q: FloatArray) -> tuple[str, float]:
    """The true surface nearest the robot at q [rad] (base frame; fingers at the gripper's actual
    opening; an object the gripper holds is the robot's), from the mock's truth: its name
    ("block top", "block side", "bowl", "table", "clutter") and the clearance [m] (negative:
    that deep inside). For judging rollouts only: a deployment never knows this."""
    p0, p1, r = capsules_in_base(q, opening_m=world.robot_sim.opening_m)
    R, t = world.T_world_base[:3, :3], world.T_world_base[:3, 3]
    f = _AXIS_FRACTION[:, None]
    axis = ((1.0 - f) * p0[_AXIS_CAPSULE] + f * p1[_AXIS_CAPSULE]) @ R.T + t
    rad = r[_AXIS_CAPSULE]
    best = ("table", math.inf)

    def box(name: str, T: FloatArray, half: FloatArray, faces: bool) -> None:
        nonlocal best
        sdf, face = _box_sdf(axis, T, half)
        gap = sdf - rad
        k = int(np.argmin(gap))
        if gap[k] < best[1]:
            top = face[k] == 2 and (axis[k] - T[:3, 3]) @ T[:3, 2] > 0.0
            best = (f"{name} {'top' if top else 'side'}" if faces else name, float(gap[k]))

    T = np.eye(4)
    T[:3, 3] = (*TABLE_CENTER, -0.015)
    box("table", T, np.array([*TABLE_HALF, 0.015]), faces=False)
    for c in world.clutter:
        T = c.T_world.copy()
        T[:3, 3] += 0.5 * c.size[2] * T[:3, 2]
        box("clutter", T, 0.5 * np.asarray(c.size), faces=False)
    for o in world.objects:
        if o.holder is Holder.GRIPPER:
            continue
        if o.shape.kind is ObjectKind.BLOCK:
            T = o.T_world.copy()
            T[:3, 3] += 0.5 * o.shape.dims[2] * T[:3, 2]
            box(o.name, T, 0.5 * np.asarray(o.shape.dims), faces=True)
            continue
        r_top, r_bottom, h = o.shape.dims
        frac, angle = _BOWL_WALL[:, 0], _BOWL_WALL[:, 1]
        ring = r_bottom + frac * (r_top - r_bottom)
        local = np.column_stack((ring * np.cos(angle), ring * np.sin(angle), frac * h))
        wall = local @ o.T_world[:3, :3].T + o.T_world[:3, 3]
        for i in _JUDGED:
            gap = float(point_segment_distance(wall, R @ p0[i] + t, R @ p1[i] + t).min() - r[i])
            best = (o.name, gap) if gap < best[1] else best
    return best[0], round(best[1], 4)


@dataclass(frozen=True)
class Rollout:
    """One rollout: seed, success, time [s] (to success, or until it ended), why it ended, and
    how far the world's external camera is from the training recordings' one [m, deg], and each
    view's camera from the recordings' (view, m, deg; the egocentric view: from the head).
    Judged by the mock's truth (:func:`true_contact`): at a stop, the surface nearest the
    commanded q and its clearance [m] (None: no stop, or no commanded q); the first time [s] the
    measured arm was truly inside something, what and how deep [m] (None: never)."""

    seed: int
    success: bool
    time_s: float
    end: str
    camera_offset: tuple[float, float] | None = None
    view_offsets: tuple[tuple[str, float, float], ...] = ()
    stop_contact: tuple[str, float] | None = None
    first_contact: tuple[float, str, float] | None = None


def run_rollout(
    bundle: PolicyBundle,
    task: str,
    seed: int,
    max_time_s: float = 40.0,
    config: DeployConfig | None = None,
    environment_every: int = 5,
    actions: str = "auto",
    calibrations: Path | None = None,
) -> Rollout:
    """One closed-loop rollout in a fresh mock world (see the module docstring). calibrations:
    a data folder: the world then keeps its set-up to itself (``reveal_calibration = false``) and
    the camera is placed by that folder's current ``base_cam`` calibration, as on real devices
    (None: by the world's revealed poses)."""
    c = config or DeployConfig(synchronous=True)
    h, w = bundle.data.stored_hw  # processing resizes to this anyway; rendering larger is waste
    world = MockWorld(
        WorldConfig(task=task, seed=seed, mode="robot", realtime=False, width=w, height=h,
                    reveal_calibration=calibrations is None)
    )
    # The policy looks at images once per chunk and the environment is rebuilt every few ticks:
    # a 10 Hz camera (still fresher than the 200 ms watchdog) halves the rendering.
    camera = MockCamera(MockCameraConfig(fps=10.0), world=world)
    head = MockCamera(MockCameraConfig(fps=10.0, serial="mock-head", mount="head_fixed"), world)
    cameras = {HEAD_CAMERA: head}
    views = resolve_views(bundle.data.views, {PRIMARY_CAMERA: camera, **cameras},
                          {"ego": HEAD_CAMERA}, headset=False)  # fmt: skip
    used = {c: cameras[c] for c in views.values() if c in cameras}
    calib = deploy_calibration(None, world, calibrations, used)
    robot, headset = MockRobot(world=world), MockHeadset(world=world)
    devices = (robot, camera, headset, *used.values())
    for d in devices:
        d.connect()
    try:
        q0 = start_configuration(bundle, calib, robot.read_state().q)
        if q0 is not None:
            robot.move_j(q0, speed=1.0)
        cam = camera_offset(bundle, calib)
        cam = None if cam is None else (round(cam[0], 4), round(cam[1], 2))
        offsets = tuple((v, round(d, 4), round(a, 2))
                        for v, (d, a) in view_offsets(bundle, calib, views).items())  # fmt: skip
        loop = make_loop(
            bundle,
            robot,
            camera,
            headset,
            calib,
            lambda: world.t_ns,
            c,
            environment_every=environment_every,
            actions=actions,
            cameras=used,
            views=views,
        )
        t0 = world.t_ns
        n = int(max_time_s / c.dt)
        first: tuple[float, str, float] | None = None
        for _ in range(n):
            r = loop.tick()
            t_s = (world.t_ns - t0) / 1e9
            if r.stop is not None:
                end, stop = f"stopped: {r.stop.reason}", None
                if np.all(np.isfinite(r.stop.q)) and r.stop.q.shape == (6,):
                    stop = true_contact(world, r.stop.q)
                    end += f" ({stop[0]} {stop[1] * 1e3:+.1f} mm true)"
                return Rollout(seed, False, t_s, f"{end}: {r.stop.detail}", cam, offsets,
                               stop, first)  # fmt: skip
            world.step(c.dt)
            if first is None:
                what, gap = true_contact(world, world.robot_sim.q)
                first = (round(t_s + c.dt, 3), what, gap) if gap < 0.0 else None
            if world.success():
                return Rollout(seed, True, (world.t_ns - t0) / 1e9, "success", cam, offsets,
                               None, first)  # fmt: skip
        return Rollout(seed, False, max_time_s, "timeout", cam, offsets, None, first)
    finally:
        for d in devices:
            if d.is_connected:
                d.disconnect()


@dataclass(frozen=True)
class EvalResult:
    """Rollouts of one checkpoint: success rate (0..1) over ``rollouts``, mean time to success
    [s] over the successful ones (None when none succeeded), the settings they ran with and
    each rollout."""

    success_rate: float
    rollouts: int
    mean_time_s: float | None
    task: str
    seed: int
    checkpoint: Path
    step: int
    actions: str
    results: tuple[Rollout, ...]

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "checkpoint": str(self.checkpoint)}


def policy_task(run: Path, task: str | None = None) -> str:
    """The mock task to evaluate RUN's policy on: ``task`` when given, else the one it was
    trained on (``pickplace`` for checkpoints from before the tasks were recorded). ValueError
    when it was trained on several tasks, or on one the mock world does not have."""
    if task is not None:
        return task
    tasks = read_tasks(run)
    if not tasks:
        return "pickplace"
    if len(tasks) > 1 or tasks[0] not in TASKS:
        raise ValueError(f"{run} was trained on {', '.join(tasks)} episodes: choose the mock "
                         f"task to evaluate it on with --task ({', '.join(TASKS)})")  # fmt: skip
    return tasks[0]


def evaluate(
    run: Path,
    task: str | None = None,
    rollouts: int = 20,
    seed: int = 0,
    max_time_s: float = 40.0,
    on_rollout: Callable[[int, Rollout], None] | None = None,
    environment_every: int = 5,
    actions: str = "auto",
    config: DeployConfig | None = None,
    calibrations: Path | None = None,
) -> EvalResult:
    """Success rate over ``rollouts`` seeded rollouts; mean_time_s over the successful ones.
    task: the mock task (None: the one the policy was trained on, ``policy_task``);
    calibrations: see ``run_rollout``."""
    if rollouts < 1:
        raise ValueError(f"rollouts must be >= 1, got {rollouts}")
    task = policy_task(run, task)
    bundle = load_policy(run)
    results = []
    for i in range(rollouts):
        r = run_rollout(bundle, task, seed + i, max_time_s, config, environment_every, actions,
                        calibrations)
        results.append(r)
        if on_rollout:
            on_rollout(i, r)
    ok = [r for r in results if r.success]
    return EvalResult(
        len(ok) / rollouts,
        rollouts,
        float(np.mean([r.time_s for r in ok])) if ok else None,
        task,
        seed,
        Path(run),
        bundle.step,
        actions,
        tuple(results),
    )
