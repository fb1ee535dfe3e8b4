"""Replay a recorded joint trajectory on a robot backend — the paper's replay success check.

The episode's q (and binary gripper command) on its recording grid are interpolated linearly
within each segment and streamed with ``servo_j`` every ``servo_period_s``. On the mock backend a
fresh ``MockWorld`` is rebuilt from the episode's recorded world config (same seed → same initial
scene) in ``robot`` mode, stepped in simulated time, and the task's success predicate is reported.
On ``ur`` the commands stream in real time through ``core.safety.SafetyGate``; a refusal stops the
robot; success is for the operator to judge (``success`` is None).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hal.base import RobotArm
from hal.errors import DeviceError, ProtectiveStopError
from hal.types import FloatArray
from sessions.align import AlignConfig, AlignedEpisode, read_aligned
from sessions.errors import ReplayError

ROBOTS = ("mock", "ur")
SETTLE_S = 1.0
#: A grasp that completes later than this after the close command [s] was not a grasp of
#: something between the fingers (the gripper closes fully in well under it).
GRASP_WINDOW_S = 1.0
#: The longest the mock replay holds the arm at a gripper command change while the fingers move
#: [s] (a full stroke takes well under it).
GRIPPER_WAIT_S = 1.0


@dataclass(frozen=True)
class ReplayResult:
    """success: the task predicate after the replay (mock), None when unknown (ur) or when the
    replay could not run; error: why it stopped early or, on the mock, why the task failed."""

    id: str
    task: str
    robot: str
    success: bool | None
    steps: int
    duration_s: float
    protective_stop: bool = False
    error: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _trajectory(ep: AlignedEpisode, period_s: float) -> Iterator[tuple[float, FloatArray, bool]]:
    """(t [s] from the first step, q [rad], gripper closed) every period_s within each segment;
    between segments (a pause: the hand realigned to the held pose) it jumps to the next one."""
    t = ep.t_s
    for a, b in ep.segments:
        if b - a == 1:
            yield float(t[a]), ep.q[a], bool(ep.gripper_closed[a])
            continue
        for ts in np.arange(t[a], t[b - 1] + 1e-9, period_s):
            k = min(int(np.searchsorted(t[a:b], ts, side="right")) - 1 + a, b - 2)
            w = (ts - t[k]) / max(t[k + 1] - t[k], 1e-9)
            yield float(ts), (1 - w) * ep.q[k] + w * ep.q[k + 1], bool(ep.gripper_closed[k])


def _check_replayable(ep: AlignedEpisode) -> None:
    if ep.modality == "hand" or ep.n_steps == 0 or np.isnan(ep.q).any():
        raise ReplayError(f"episode {ep.id} ({ep.modality}) has no joint trajectory to replay; "
                          "only robot, teleop and rollout episodes record joints")  # fmt: skip


def _mock_world(ep: AlignedEpisode) -> Any:
    from hal.mock.world import MockWorld, WorldConfig

    if not ep.meta.world:
        raise ReplayError(f"episode {ep.id} was not recorded on the mock world (no world config "
                          "in its metadata); replay it with --robot ur")  # fmt: skip
    cfg = {**ep.meta.world, "mode": "robot", "realtime": False}
    world = MockWorld(WorldConfig.from_dict(cfg, where=f"episode {ep.id} world"))
    T_track_world, revealed = ep.calibration.T_track_world, world.revealed
    # the mock's tracking frame is its world frame; a world that hides its set-up is not checked
    if T_track_world is not None and revealed is not None:
        recorded = T_track_world @ ep.calibration.T_world_base
        off = float(np.linalg.norm(recorded[:3, 3] - revealed.T_world_base[:3, 3]))
        if off > 0.005:
            raise ReplayError(f"episode {ep.id}: the rebuilt mock world puts the robot base "
                              f"{off * 1000:.0f} mm from where it was recorded (the base was "
                              "jogged, or the mock world changed since); cannot replay faithfully")
    return world


class _GraspLog:
    """What the gripper did during a mock replay, so a failed task says why: each closing of the
    command caught an object, caught nothing, or caught one only later while already closed (it
    ran into it); where each object was let go; and the objects' final rest."""

    def __init__(self) -> None:
        self.notes: list[str] = []
        self._closed_at: tuple[float, FloatArray] | None = None
        self._caught: str | None = None
        self._held: tuple[str, FloatArray] | None = None

    def step(self, ts: float, closed: bool, world: Any) -> None:
        objs = world.object_states()
        held = [o for o in objs if o.held_by == "gripper"]
        if self._held is not None and not held:
            name, p = self._held
            below = " — below the table top" if p[2] < 0.0 else ""
            self.notes.append(f"let go of {name} at t={ts:.2f} s at ({p[0]:.3f}, {p[1]:.3f}, "
                              f"{p[2]:.3f}) m{below}")  # fmt: skip
        self._held = (held[0].name, held[0].T_world[:3, 3].copy()) if held else None
        if closed and self._closed_at is None:
            self._closed_at, self._caught = (ts, world.robot_sim.T_world_tcp[:3, 3].copy()), None
        if self._closed_at is not None and held and self._caught is None:
            self._caught = held[0].name
            late = ts - self._closed_at[0]
            if late > GRASP_WINDOW_S:
                self._missed(objs)
                self.notes.append(f"the closed gripper picked up {held[0].name} at t={ts:.2f} s, "
                                  f"{late:.1f} s after closing (it ran into it)")  # fmt: skip
        if not closed and self._closed_at is not None:
            if self._caught is None:
                self._missed(objs)
            self._closed_at = None

    def _missed(self, objs: list[Any]) -> None:
        assert self._closed_at is not None
        t, tcp = self._closed_at
        if not objs:
            self.notes.append(f"the gripper closed at t={t:.2f} s on nothing")
            return
        d = [float(np.linalg.norm(o.T_world[:3, 3][:2] - tcp[:2])) for o in objs]
        k = int(np.argmin(d))
        self.notes.append(f"the gripper closed at t={t:.2f} s without catching anything (nearest "
                          f"object {objs[k].name}, {1000 * d[k]:.0f} mm from the TCP in xy)")

    def explain(self, world: Any) -> str:
        if self._closed_at is not None and self._caught is None:
            self._missed(world.object_states())
        rest = "; ".join(
            f"{o.name} at ({o.T_world[0, 3]:.3f}, {o.T_world[1, 3]:.3f}, {o.T_world[2, 3]:.3f}) m"
            f"{'' if o.held_by == 'none' else ', held by the ' + o.held_by}"
            for o in world.object_states())  # fmt: skip
        return "; ".join([f"task not solved after the replay ({world.config.task})", *self.notes,
                          f"objects at the end: {rest}"])  # fmt: skip


def replay_mock(ep: AlignedEpisode, servo_period_s: float = 0.02) -> ReplayResult:
    """Replay on a fresh mock world built from the episode's metadata (simulated time). A
    failure always says why: the protective stop, or what the gripper did and where the objects
    ended (``error``)."""
    from hal.mock.robot import MockRobot

    _check_replayable(ep)
    world = _mock_world(ep)
    robot = MockRobot(world=world)
    steps, t_prev, waited = 0, 0.0, 0.0
    log = _GraspLog()
    was_closed = False
    try:
        with robot:
            robot.open_gripper()
            robot.move_j(ep.q[0], speed=1.0, acceleration=2.0)
            for ts, q, closed in _trajectory(ep, servo_period_s):
                world.step(max(ts - t_prev, 0.0))
                t_prev = ts
                robot.servo_j(q)
                robot.set_gripper(0.0 if closed else 1.0)
                log.step(ts + waited, closed, world)
                steps += 1
                if closed != was_closed:
                    was_closed = closed
                    waited = _await_gripper(robot, world, q, servo_period_s, closed, log,
                                            ts, waited)  # fmt: skip
            world.step(SETTLE_S)
    except ProtectiveStopError as exc:
        return ReplayResult(ep.id, ep.task, "mock", False, steps, t_prev + waited, True, str(exc))
    ok = bool(world.success())
    return ReplayResult(ep.id, ep.task, "mock", ok, steps, t_prev + waited,
                        error="" if ok else log.explain(world))  # fmt: skip


def _await_gripper(robot: Any, world: Any, q: FloatArray, period_s: float, closed: bool,
                   log: _GraspLog, ts: float, waited: float) -> float:  # fmt: skip
    """Hold the arm at ``q`` until the fingers stop moving (closed on an object, or fully open
    or closed), at most GRIPPER_WAIT_S, as a replay with a blocking gripper command does: the
    operator's fingers close in a blink, the gripper's stroke takes a few tenths of a second, and
    a demonstration that lifts right after pinching would otherwise lift before the gripper has
    closed. Returns the total time [s] the replay has waited so far."""
    for _ in range(round(GRIPPER_WAIT_S / period_s)):
        before = robot.read_state().gripper
        world.step(period_s)
        robot.servo_j(q)
        waited += period_s
        log.step(ts + waited, closed, world)
        if abs(robot.read_state().gripper - before) < 1e-9:
            break
    return waited


def replay_real(ep: AlignedEpisode, robot: RobotArm, servo_period_s: float = 0.04,
                move_speed: float = 0.3) -> ReplayResult:  # fmt: skip
    """Replay in real time on a connected arm; every command passes the safety gate first."""
    from core.safety import SafetyConfig, SafetyGate

    _check_replayable(ep)
    gate = SafetyGate(SafetyConfig(dt=servo_period_s, speed_scale=1.0))
    steps, t_last = 0, 0.0
    try:
        robot.open_gripper()
        robot.move_j(ep.q[0], speed=move_speed, acceleration=0.5)
        start = time.monotonic()
        for ts, q, closed in _trajectory(ep, servo_period_s):
            decision = gate.check(q, robot.read_state().q)
            if not decision.ok:
                robot.stop()
                return ReplayResult(ep.id, ep.task, "ur", None, steps, ts,
                                    error=f"safety gate refused step {steps}: {decision.detail}")
            time.sleep(max(0.0, start + ts - time.monotonic()))
            robot.servo_j(q)
            robot.set_gripper(0.0 if closed else 1.0)
            steps, t_last = steps + 1, ts
    except DeviceError as exc:
        return ReplayResult(ep.id, ep.task, "ur", None, steps, t_last,
                            isinstance(exc, ProtectiveStopError), str(exc))
    finally:
        robot.stop()
    return ReplayResult(ep.id, ep.task, "ur", None, steps, t_last)


def replay_file(path: str | Path, robot: str = "mock", hal_config: str | None = None) -> ReplayResult:  # noqa: E501
    """Replay one episode file on ``robot`` (``mock`` or ``ur``; ``ur`` reads its connection from
    the HAL config's ``[hal.robot]``)."""
    if robot not in ROBOTS:
        raise ReplayError(f"unknown robot backend {robot!r}; valid choices: {', '.join(ROBOTS)}")
    ep = read_aligned(path, AlignConfig(images=False))
    if robot == "mock":
        return replay_mock(ep)
    from hal.config import load_hal_config

    cfg = load_hal_config(hal_config).robot
    if cfg.type != "ur":
        raise ReplayError(f"--robot ur needs a HAL config whose [hal.robot] type is 'ur' (got "
                          f"{cfg.type!r} from {hal_config or 'defaults'})")
    arm = cfg.build(None)
    with arm:
        return replay_real(ep, arm)


@dataclass(frozen=True)
class ReplaySet:
    """Replays of a set of episodes: rate = successes / replayed (skipped: not replayable)."""

    results: list[ReplayResult]
    skipped: list[tuple[str, str]]

    @property
    def rate(self) -> float | None:
        known = [r.success for r in self.results if r.success is not None]
        return sum(known) / len(known) if known else None

    def to_dict(self) -> dict[str, Any]:
        ok = sum(bool(r.success) for r in self.results)
        return {"replayed": len(self.results), "success": ok,
                "rate": self.rate, "results": [r.to_dict() for r in self.results],
                "skipped": [{"id": i, "reason": why} for i, why in self.skipped]}  # fmt: skip


def replay_set(store: Any, task: str | None = None, modality: str | None = None,
               label: str | None = None, on_result: Any = None) -> ReplaySet:  # fmt: skip
    """Replay every indexed (non-trashed) episode of ``task`` (and ``label``) on the mock world."""
    from sessions.errors import EpisodeFileError

    results, skipped = [], []
    for rec in store.episodes(task=task, modality=modality, label=label):
        try:
            results.append(replay_file(store.file_path(rec), "mock"))
        except (ReplayError, EpisodeFileError) as exc:
            skipped.append((rec.id, str(exc)))
            continue
        if on_result is not None:
            on_result(results[-1])
    return ReplaySet(results, skipped)
