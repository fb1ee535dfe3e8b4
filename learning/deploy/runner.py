"""One deployment, as ``armimic deploy`` and the console's Deploy screen both run it.

``DeploymentRun(request).run()`` loads the checkpoint, builds and connects the devices of the
HAL config, places the cameras (a recorded calibration, or the mock world's own), optionally
moves the arm to the training data's start configuration, and drives the control loop behind
the safety gate until the duration passes, a stop is requested (``stop()`` from any thread, or
Ctrl-C: a normal end) or the robot is stopped for safety.

A dry run (``robot="mock"``) is the mock world wholesale: its robot, its external camera and
its head-viewpoint camera (the mock headset renders the view from the operator's head pose,
where the paper mounts its egocentric D455), stepped in lockstep with the loop on the world's
simulated clock (``learning.deploy.realtime.run_simulated``). A real robot runs on the wall
clock and stops when the loop cannot hold its rate (``run_realtime``).

Nothing heavy is imported at module level: the console imports this module at start.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from core.safety import SafetyConfig, SafetyDecision, SafetyReason, Vec3
from learning.deploy.realtime import EndReason, RunSummary

if TYPE_CHECKING:
    from hal.base import Camera, Device, HeadsetLink, RgbdCamera, RobotArm
    from hal.mock.world import MockWorld
    from hal.types import FloatArray
    from learning.checkpoint import PolicyBundle
    from learning.deploy.loop import ControlLoop, TickResult
    from learning.deploy.sources import DeployCalibration

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DeployRequest:
    """checkpoint: run folder; robot: backend type replacing the HAL file's (``mock``: the dry
    run in the mock world, ``ur``), None keeps the file's; hal_path: HAL TOML (None: the mock
    world); calibration: a recorded calibration JSON placing real cameras (None: the mock world
    places them); duration_s [s]; actions: ``auto`` (pose) | ``joint`` | ``pose`` (see
    ``learning.deploy.session.action_space``); ensemble_m: ensembling weight decay; home: move to
    the training data's start configuration first; table_z [m]: the table plane in the robot base
    frame that no link may go below (None: none, an arm on a pedestal); workspace: (min, max)
    corners [m] of a box in the base frame every link must stay inside (None: no box). Both are
    hard limits of the safety gate (``core.safety.SafetyConfig``). data_dir: the data folder
    whose current ``base_cam`` calibration places the camera when no file is given and no mock
    world reveals its set-up (None: ``sessions.paths.data_dir``'s default). views: policy view
    -> HAL camera name (``--view``), over the HAL file's ``[hal.views]`` and the defaults
    (``learning.deploy.sources.resolve_views``); checked before anything connects or moves."""

    checkpoint: Path
    robot: str | None = None
    hal_path: str | None = None
    calibration: Path | None = None
    duration_s: float = 60.0
    actions: str = "auto"
    ensemble_m: float = 0.01
    home: bool = True
    table_z: float | None = 0.0
    workspace: tuple[Vec3, Vec3] | None = None
    data_dir: Path | None = None
    views: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        named = [v for v, _ in self.views]
        twice = sorted({v for v in named if named.count(v) > 1})
        if twice:
            raise ValueError(f"--view: view(s) {', '.join(twice)} mapped more than once")

    def safety(self, dt: float) -> SafetyConfig:
        """The gate's limits for a loop of period dt [s]."""
        lo, hi = self.workspace if self.workspace is not None else (None, None)
        return SafetyConfig(dt=dt, table_z=self.table_z, workspace_min=lo, workspace_max=hi)


@dataclass(frozen=True)
class DeployTick:
    """One control tick for telemetry: t_s since the start on the loop's clock (world time in a
    dry run) [s]; period_ms: wall-clock time since the previous tick [ms] (how fast this machine
    runs it); q sent [rad] (() while holding); refusals so far and the last one; task success
    (mock world; None on a real robot)."""

    tick: int
    t_s: float
    period_ms: float | None
    q: tuple[float, ...]
    gripper: float | None
    refusals: int
    last_refusal: str | None
    success: bool | None


@dataclass(frozen=True)
class DeployOutcome:
    """How a run ended; ``refusals``: the safety gate's (an operator's stop is not one)."""

    summary: RunSummary
    refusals: tuple[SafetyDecision, ...] = ()
    simulated: bool = False

    @property
    def clean(self) -> bool:
        """It ran its duration or the operator stopped it (a safety stop is not a pass)."""
        return self.summary.clean

    @property
    def text(self) -> str:
        s = self.summary
        where = "dry run on the mock world" if self.simulated else "real robot"
        return (
            f"{where}: {s.ticks} ticks, {s.commands} commands, {s.late_ticks} late; ended: {s.end}"
        )

    def to_dict(self) -> dict[str, Any]:
        s = self.summary
        return {
            "ticks": s.ticks,
            "commands": s.commands,
            "late_ticks": s.late_ticks,
            "end": s.end,
            "reason": str(s.reason),
            "simulated": self.simulated,
            "refusals": [
                {"refusal": str(d.reason), "detail": d.detail, "t_ns": d.t_ns}
                for d in self.refusals
            ],
        }


TickSink = Callable[[DeployTick], object]


class Deployment(Protocol):
    """What a front end drives: ``run`` blocks (call it from a worker), ``stop`` from anywhere."""

    def run(self) -> DeployOutcome:
        """Run until the duration passes, a stop is requested or the robot is stopped."""
        ...

    def stop(self) -> None:
        """Request a stop (thread-safe); the loop sends stopJ within one tick."""
        ...


def deploy_calibration(path: Path | None, world: object | None, root: Path | None = None,
                       cameras: Mapping[str, Camera] | None = None) -> DeployCalibration:
    """Camera/robot placement: a recorded calibration JSON, else the mock world's revealed
    set-up, else the current ``base_cam`` calibration of the data folder ``root``
    (``placement_from_calibrations``). cameras: further fixed cameras to place by name, each
    by the mock world's truth when it reveals it, else by its own current ``base_cam``
    calibration (CalibrationMissingError names a camera that has none)."""
    import dataclasses

    base = _primary_calibration(path, world, root)
    placed = {n: _place_camera(n, c, base, world, root) for n, c in (cameras or {}).items()}
    return dataclasses.replace(base, cameras=placed)


def _place_camera(name: str, camera: Camera, base: DeployCalibration, world: object | None,
                  root: Path | None) -> FloatArray:  # fmt: skip
    """A further camera's optical frame in the deployment's world frame (see above)."""
    import numpy as np

    from hal.mock.camera import MockCamera
    from hal.mock.world import MockWorld
    from sessions.paths import data_dir

    if isinstance(world, MockWorld) and world.revealed is not None:
        if not isinstance(camera, MockCamera):
            raise ValueError(f"camera {name!r} is not in the mock world: give it a calibration")
        return camera.T_world_cam
    T_base_cam = placement_from_calibrations(data_dir(root), name).T_world_cam
    return np.asarray(base.T_world_base @ T_base_cam, np.float64)


def _primary_calibration(path: Path | None, world: object | None,
                         root: Path | None) -> DeployCalibration:  # fmt: skip
    import numpy as np

    from hal.mock.world import MockWorld
    from learning.deploy.sources import DeployCalibration
    from sessions.episode import Calibration
    from sessions.paths import data_dir

    if path is not None:
        c = Calibration.from_dict(json.loads(Path(path).read_text()))
        if c.T_world_cam is None:
            raise ValueError(f"{path}: calibration has no T_world_cam (external camera)")
        return DeployCalibration(
            np.asarray(c.T_world_base), np.asarray(c.T_world_cam), np.asarray(c.T_tool0_tcp)
        )
    revealed = world.revealed if isinstance(world, MockWorld) else None
    if revealed is not None:
        return DeployCalibration(revealed.T_world_base, revealed.T_world_cam)
    return placement_from_calibrations(data_dir(root))


def placement_from_calibrations(root: Path, camera: str = "camera") -> DeployCalibration:
    """The camera in the robot base frame from the current ``base_cam`` calibration of
    ``camera`` under ``root`` (the deployment's world frame is the base: T_world_base = I).
    Raises CalibrationMissingError naming ``armimic calibrate robot`` when there is none, or
    when ``sessions.calibrations.check`` finds it unusable: the arm is not armed."""
    import numpy as np

    from learning.deploy.sources import DeployCalibration
    from sessions.calibrations import current
    from sessions.errors import CalibrationMissingError

    cal = current(root, "base_cam", camera)
    if cal is None:
        raise CalibrationMissingError(
            f"no robot calibration (base_cam) of camera {camera!r} in {root / 'calibration'}: "
            "the camera's pose relative to the robot base is unknown, so the arm is not armed; "
            "run `armimic calibrate robot --method touch|handeye` (or pass --calibration FILE)")
    return DeployCalibration(np.eye(4), np.asarray(cal.T, dtype=np.float64))


@dataclass(frozen=True)
class DeployDevices:
    """The devices of a deployment, not yet connected; ``world``: the mock world when any
    backend is mock; ``simulated``: the dry run, stepped on that world's clock."""

    robot: RobotArm
    camera: RgbdCamera
    headset: HeadsetLink
    world: MockWorld | None
    simulated: bool
    cameras: Mapping[str, Camera] = field(default_factory=dict)
    views: Mapping[str, str] = field(default_factory=dict)

    def view_map(self, policy_views: tuple[str, ...],
                 requested: Mapping[str, str]) -> dict[str, str]:  # fmt: skip
        """Each policy view's camera (``sources.resolve_views`` over ``[hal.views]``)."""
        from learning.deploy.sources import resolve_views

        return resolve_views(policy_views, self.cameras, self.views, requested)


def build_deploy_devices(request: DeployRequest) -> DeployDevices:
    """The devices of ``request`` (see the module docstring for the dry run's)."""
    from hal.config import config_from_dict, load_hal_config
    from hal.factory import build_devices

    hal = load_hal_config(request.hal_path)
    if request.robot and hal.robot.type != request.robot:
        hal.robot = config_from_dict("robot", {"type": request.robot})
    simulated = hal.robot.type == "mock"
    if simulated:  # the dry run is the mock world wholesale (see the module docstring)
        if hal.camera.type != "mock":
            hal.camera = config_from_dict("camera", {"type": "mock"})
        if hal.headset.type != "mock":
            hal.headset = config_from_dict("headset", {"type": "mock"})
    hal.world = {"mode": "robot", **hal.world, "realtime": not simulated}
    d = build_devices(hal)
    if d.robot is None or d.camera is None:
        raise ValueError(f"{hal.source}: a deployment needs [hal.robot] and [hal.camera]")
    return DeployDevices(d.robot, d.camera, d.headset, d.world, simulated, d.cameras, hal.views)


@dataclass
class DeploymentRun:
    """The ``Deployment`` over ``learning.deploy`` (see the module docstring)."""

    request: DeployRequest
    on_tick: TickSink | None = None
    wall_clock: Callable[[], float] = time.monotonic
    _loop: ControlLoop | None = field(default=None, init=False)
    _stop: threading.Event = field(default_factory=threading.Event, init=False)
    _refusals: list[SafetyDecision] = field(default_factory=list, init=False)

    def stop(self) -> None:
        self._stop.set()
        if self._loop is not None:
            self._loop.request_stop()

    def _on_refusal(self, d: SafetyDecision) -> None:
        operator = self._stop.is_set() or (self._loop is not None and self._loop.stop_requested)
        if d.reason is SafetyReason.STOP_REQUEST and operator:
            log.info("deployment stopped by the operator")
            return
        self._refusals.append(d)
        log.warning("refused: %s: %s", d.reason, d.detail)

    def run(self) -> DeployOutcome:
        from learning.checkpoint import load_policy

        bundle = load_policy(self.request.checkpoint)
        devices = build_deploy_devices(self.request)
        views = devices.view_map(bundle.data.views, dict(self.request.views))
        world = devices.world
        if world is not None and world.config.realtime:
            world.start()
        used = {c: devices.cameras[c] for c in views.values() if c in devices.cameras}
        extra = [c for c in used.values() if c is not devices.camera]
        connected: list[Device] = []
        try:
            for d in (devices.robot, devices.camera, devices.headset, *extra):
                d.connect()
                connected.append(d)
            summary = self._drive(bundle, devices, views, used)
        finally:
            for d in reversed(connected):
                d.disconnect()
            if world is not None:
                world.stop()
        return DeployOutcome(summary, tuple(self._refusals), devices.simulated)

    def _drive(self, bundle: PolicyBundle, devices: DeployDevices, views: Mapping[str, str],
               cameras: Mapping[str, Camera]) -> RunSummary:  # fmt: skip
        from learning.deploy.loop import DeployConfig
        from learning.deploy.realtime import run_realtime, run_simulated
        from learning.deploy.session import make_gate, make_loop, start_configuration

        r = self.request
        world = devices.world if devices.simulated else None
        clock: Callable[[], int] = time.monotonic_ns if world is None else (lambda: world.t_ns)
        config = DeployConfig(ensemble_m=r.ensemble_m, synchronous=world is not None)
        extra = {n: c for n, c in cameras.items() if c is not devices.camera}
        calibration = deploy_calibration(r.calibration, devices.world, r.data_dir, extra)
        if r.home:
            q0 = start_configuration(bundle, calibration, devices.robot.read_state().q)
            if q0 is not None:
                devices.robot.move_j(q0, speed=0.5)
        gate = make_gate(r.safety(config.dt), on_refusal=self._on_refusal)
        loop = self._loop = make_loop(
            bundle, devices.robot, devices.camera, devices.headset, calibration, clock, config,
            gate, actions=r.actions, cameras=cameras, views=views,
        )  # fmt: skip
        if self._stop.is_set():
            loop.request_stop()
        on_tick = self._telemetry(clock, world)
        if world is not None:
            return run_simulated(loop, world, r.duration_s, on_tick, self.wall_clock)
        summary = run_realtime(loop, r.duration_s, on_tick)
        if summary.reason is EndReason.OVERRUN:
            log.warning("deployment stopped: %s", summary.end)
        return summary

    def _telemetry(
        self, clock: Callable[[], int], world: MockWorld | None
    ) -> Callable[[TickResult], None] | None:
        sink = self.on_tick
        if sink is None:
            return None
        t0, last = clock(), [self.wall_clock()]

        def tick(res: TickResult) -> None:
            now = self.wall_clock()
            period_ms, last[0] = (now - last[0]) * 1e3, now
            refused = self._refusals
            last_refusal = f"{refused[-1].reason}: {refused[-1].detail}" if refused else None
            sink(DeployTick(
                res.tick, (clock() - t0) / 1e9, period_ms,
                () if res.q is None else tuple(float(v) for v in res.q), res.gripper,
                len(refused), last_refusal, None if world is None else bool(world.success()),
            ))  # fmt: skip

        return tick


def deployment(request: DeployRequest, on_tick: TickSink) -> Deployment:
    """The console's default ``Services.deploy_runner``."""
    return DeploymentRun(request, on_tick)
