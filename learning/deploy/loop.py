"""The 25 Hz deployment control loop: observe, plan chunks, ensemble, smooth, gate, command.

One ``tick`` per control period. Every tick first honours a stop request (stopJ at once), then
reads a fresh observation (older than ``stale_s`` -> stop), starts a new chunk every
``replan_every`` ticks (asynchronously), ensembles the chunks covering this tick, low-passes the
joint target, passes it through the safety gate (refusal -> stop) and sends it with a binary
gripper command. Until the first chunk arrives the robot holds still (nothing is sent). A target
faster than the speed limit is slowed (rate limiter) before the gate sees it.

When the binary gripper command changes, the arm holds its last commanded q and the policy's
clock (the tick index the ensembler and planner run on) stops until the gripper has settled:
its reading reached the command, or stopped changing (closed on an object), or ``gripper_wait_s``
passed. A demonstrator's hand closes in a few hundred milliseconds and the arm lifts right after;
a real gripper (and the mock's, 0.5 s end to end) is slower, and lifting while its fingers are
still closing drops the object. Watchdog, stop request and gate run on every tick as usual.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from core.safety import SafetyDecision, SafetyGate, SafetyReason, finger_envelope
from hal.base import RobotArm
from hal.errors import DeviceError
from learning.deploy.ensemble import TemporalEnsembler
from learning.deploy.planner import ChunkPlanner, PlannedChunk
from learning.deploy.policy import Observation, ObservationError
from learning.deploy.resample import LowPass, resample_chunk
from learning.deploy.targets import joint_targets

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

#: Targets are slowed to this fraction of the gate's speed and deviation limits, so a fast but
#: feasible plan is followed more slowly instead of stopping the robot; the gate still checks
#: every command.
RATE_LIMIT = 0.9


class ObservationSource(Protocol):
    def read(self) -> Observation:
        """The newest observation; ObservationError or DeviceError when it cannot be had."""
        ...


@dataclass(frozen=True)
class DeployConfig:
    """rate_hz: control rate; replan_every: ticks between chunks; ensemble_m: weight decay of
    older proposals; smoothing_tau_s: low-pass time constant [s]; stale_s: observation age that
    stops the robot [s]; gripper_threshold: opening above which the gripper is commanded open;
    gripper_wait_s: longest hold for the gripper to settle after its command changed [s]
    (0: never hold; see the module docstring)."""

    rate_hz: float = 25.0
    replan_every: int = 25
    ensemble_m: float = 0.01
    smoothing_tau_s: float = 0.04
    stale_s: float = 0.2
    gripper_threshold: float = 0.5
    gripper_wait_s: float = 1.0
    synchronous: bool = False

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class TickResult:
    """What one tick did: q sent [rad] and gripper (None when holding), or why it stopped."""

    tick: int
    q: FloatArray | None = None
    gripper: float | None = None
    stop: SafetyDecision | None = None


class ControlLoop:
    """See the module docstring. ``clock()`` returns now [ns] on the observations' clock."""

    def __init__(
        self,
        predict: Callable[[Observation], FloatArray],
        source: ObservationSource,
        robot: RobotArm,
        gate: SafetyGate,
        data_rate_hz: float,
        clock: Callable[[], int],
        config: DeployConfig | None = None,
        to_targets: Callable[[FloatArray, Observation], FloatArray] | None = None,
        observers: tuple[Callable[[Observation], None], ...] = (),
    ) -> None:
        self.config = c = config or DeployConfig()
        self.source = source
        self.robot = robot
        self.gate = gate
        self.clock = clock
        self.data_dt = 1.0 / data_rate_hz
        self.planner = ChunkPlanner(predict, c.synchronous)
        self.ensembler = TemporalEnsembler(c.ensemble_m)
        self.lowpass = LowPass(c.smoothing_tau_s, c.dt)
        self.to_targets = to_targets or joint_targets
        self.observers = observers
        self.tick_index = 0
        self._next_plan = 0
        self._stop_request = threading.Event()
        self.stopped: SafetyDecision | None = None
        self._last_sent: FloatArray | None = None
        self._grip_cmd: float | None = None
        self._grip_wait_until: int | None = None  # [ns] while holding for the gripper
        self._grip_reading: float | None = None
        self._grip_start: float | None = None

    def request_stop(self) -> None:
        """Ask for a stop; the next tick (within one period) sends stopJ."""
        self._stop_request.set()

    @property
    def stop_requested(self) -> bool:
        """True once ``request_stop`` was called (an operator's stop, not a safety stop)."""
        return self._stop_request.is_set()

    def halt(self, reason: SafetyReason, detail: str, q: FloatArray | None = None) -> TickResult:
        """Stop the robot now and stay stopped, recording ``reason`` and ``detail`` with the
        gate (also for what is found outside it: stale data, an overrun, a stop request)."""
        if self.stopped is not None:
            return TickResult(self.tick_index, stop=self.stopped)
        self.robot.stop()
        d = self.gate.refuse(np.full(6, np.nan) if q is None else q, reason, detail, self.clock())
        operator = reason is SafetyReason.STOP_REQUEST and self.stop_requested
        log.log(logging.INFO if operator else logging.WARNING, "deployment stopped: %s: %s",
                reason, detail)  # fmt: skip
        self.stopped = d
        return TickResult(self.tick_index, stop=d)

    def _refused(self, k: int, decision: SafetyDecision) -> TickResult:
        """The gate refused a command: stop the robot and stay stopped."""
        self.robot.stop()
        self.stopped = decision
        log.warning("deployment stopped: %s: %s", decision.reason, decision.detail)
        return TickResult(k, stop=decision)

    def _add_chunk(self, pc: PlannedChunk) -> None:
        targets = self.to_targets(pc.actions, pc.observation)
        now = np.append(pc.observation.robot.q, pc.observation.robot.gripper)
        ctrl = resample_chunk(now, targets, self.data_dt, self.config.dt)
        self.ensembler.add(pc.tick + 1, ctrl[1:])

    def _rate_limit(self, q: FloatArray, q_now: FloatArray) -> FloatArray:
        """Slow a target that would move faster than RATE_LIMIT x the gate's speed limit or run
        further than RATE_LIMIT x its deviation limit ahead of the measured q (a lagging arm)."""
        g = self.gate.config
        ref = q_now if self._last_sent is None else self._last_sent
        step = RATE_LIMIT * g.qd_max * self.config.dt
        out = ref + np.clip(q - ref, -step, step)
        lead = RATE_LIMIT * g.max_deviation
        out = q_now + np.clip(out - q_now, -lead, lead)
        self._last_sent = out
        return np.asarray(out)

    def tick(self) -> TickResult:
        """One control period (see the module docstring)."""
        if self.stopped is not None:
            return TickResult(self.tick_index, stop=self.stopped)
        if self._stop_request.is_set():
            return self.halt(SafetyReason.STOP_REQUEST, "stop requested")
        c = self.config
        try:
            obs = self.source.read()
        except (ObservationError, DeviceError) as exc:
            return self.halt(SafetyReason.STALE, f"no usable observation: {exc}")
        age_s = (self.clock() - obs.t_ns) / 1e9
        if age_s > c.stale_s:
            return self.halt(SafetyReason.STALE, f"observation is {age_s * 1e3:.0f} ms old")
        if obs.robot.protective_stop:
            return self.halt(SafetyReason.STOP_REQUEST, f"robot in {obs.robot.safety_mode}")
        k = self.tick_index
        for observe in self.observers:
            observe(obs)
        if self._grip_wait_until is not None:
            held = self._hold_for_gripper(obs)
            if held is not None:
                return held
        try:
            if k >= self._next_plan and self.planner.submit(
                k, dataclasses.replace(obs, gripper_command=self._grip_cmd)
            ):
                self._next_plan = k + c.replan_every
            for pc in self.planner.poll():
                self._add_chunk(pc)
        except (ObservationError, ValueError) as exc:
            return self.halt(SafetyReason.NON_FINITE, str(exc))
        self.tick_index += 1
        a = self.ensembler.act(k)
        if a is None:
            return TickResult(k)
        if self.lowpass.y is None:
            self.lowpass.reset(obs.robot.q)
        q = self._rate_limit(self.lowpass(a[:6]), obs.robot.q)
        grip = 1.0 if a[6] >= c.gripper_threshold else 0.0
        decision = self.gate.check(q, obs.robot.q, self.clock(), self._fingers(obs, grip))
        if not decision.ok:
            return self._refused(k, decision)
        if self._grip_cmd is not None and grip != self._grip_cmd and c.gripper_wait_s > 0:
            # hold here (the arm where it was last sent), close/open, and wait for the fingers
            self._grip_cmd, self._grip_reading = grip, None
            self._grip_start = float(obs.robot.gripper)
            self._grip_wait_until = self.clock() + int(c.gripper_wait_s * 1e9)
            self.robot.set_gripper(grip)
            self.tick_index = k  # this tick's action is taken again once the gripper settled
            held = self._hold_for_gripper(obs)
            if held is not None:
                return held
        sent = self.robot.servo_j(q)
        self._grip_cmd = grip
        self.robot.set_gripper(grip)
        return TickResult(k, np.asarray(sent), grip)

    def _fingers(self, obs: Observation, grip: float) -> float:
        """The finger opening [m] the gate checks this tick's command at, with ``grip`` (1 open,
        0 closed) the gripper command that goes with it (``core.safety.finger_envelope``)."""
        age_s = (self.clock() - obs.robot.t_ns) / 1e9
        return finger_envelope(obs.robot.gripper, grip >= 0.5, age_s, self.config.dt)

    def _hold_for_gripper(self, obs: Observation) -> TickResult | None:
        """While the gripper settles: hold the arm at the last sent q and return the tick's
        result; None once it settled (the tick goes on normally)."""
        assert self._grip_wait_until is not None and self._grip_cmd is not None
        reading = float(obs.robot.gripper)
        reached = abs(reading - self._grip_cmd) < 0.02
        moved = self._grip_start is not None and abs(reading - self._grip_start) > 0.02
        still = (
            moved and self._grip_reading is not None and abs(reading - self._grip_reading) < 1e-3
        )
        self._grip_reading = reading
        if reached or still or self.clock() >= self._grip_wait_until:
            self._grip_wait_until = None
            return None
        q = obs.robot.q if self._last_sent is None else self._last_sent
        decision = self.gate.check(q, obs.robot.q, self.clock(), self._fingers(obs, self._grip_cmd))
        if not decision.ok:
            return self._refused(self.tick_index, decision)
        sent = self.robot.servo_j(q)
        return TickResult(self.tick_index, np.asarray(sent), self._grip_cmd)
