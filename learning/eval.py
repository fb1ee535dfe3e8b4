"""Closed-loop evaluation in the mock world: seeded rollouts, success rate, time to completion.

Each rollout builds a fresh ``MockWorld`` in robot mode (seed = seed + i), moves the arm to a
typical start configuration of the training data (medoid), then runs the deployment control loop
stepping the world in lockstep (inference synchronous, so results do not depend on CPU speed)
until the task succeeds, the loop stops (safety gate, stale data) or ``max_time_s`` passes.

The policy sees what a real deployment would: its ``ext`` view from the world's external camera,
its egocentric view (``ego``, or a view recorded from a camera named ``HEAD_CAMERA``) from a
camera fixed near the operator's typical head viewpoint (``mount = "head_fixed"``), as the
paper mounts a D455 there; nobody wears a headset at deployment.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hal.config import PRIMARY_CAMERA
from hal.mock.camera import MockCamera
from hal.mock.config import MockCameraConfig
from hal.mock.headset import MockHeadset
from hal.mock.robot import MockRobot
from hal.mock.world import MockWorld
from hal.mock.world_config import WorldConfig
from learning.checkpoint import PolicyBundle, load_policy
from learning.deploy.loop import DeployConfig
from learning.deploy.runner import deploy_calibration
from learning.deploy.session import camera_offset, make_loop, view_offsets
from learning.deploy.sources import resolve_views

#: The name of the camera fixed near the operator's head viewpoint in an evaluation.
HEAD_CAMERA = "head_cam"

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Rollout:
    """One rollout: seed, success, time [s] (to success, or until it ended), why it ended, and
    how far the world's external camera is from the training recordings' one [m, deg], and each
    view's camera from the recordings' (view, m, deg; the egocentric view: from the head)."""

    seed: int
    success: bool
    time_s: float
    end: str
    camera_offset: tuple[float, float] | None = None
    view_offsets: tuple[tuple[str, float, float], ...] = ()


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
        if bundle.data.start_q is not None:
            robot.move_j(np.asarray(bundle.data.start_q), speed=1.0)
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
        for _ in range(n):
            r = loop.tick()
            if r.stop is not None:
                return Rollout(
                    seed,
                    False,
                    (world.t_ns - t0) / 1e9,
                    f"stopped: {r.stop.reason}: {r.stop.detail}",
                    cam,
                    offsets,
                )
            world.step(c.dt)
            if world.success():
                return Rollout(seed, True, (world.t_ns - t0) / 1e9, "success", cam, offsets)
        return Rollout(seed, False, max_time_s, "timeout", cam, offsets)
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


def evaluate(
    run: Path,
    task: str = "pickplace",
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
    calibrations: see ``run_rollout``."""
    if rollouts < 1:
        raise ValueError(f"rollouts must be >= 1, got {rollouts}")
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
