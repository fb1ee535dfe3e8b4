"""Drive a control loop until a duration passes or it stops: on the wall clock (a real robot) or
on a simulated world's clock (the mock world's dry run).

On the wall clock a tick that starts more than ``max_period_ticks`` periods after the previous
one means the machine could not hold the loop's rate: the robot is stopped and the run ends
saying so ("control loop overran its 40 ms tick: 130 ms"), since every command after such a
gap was planned from an observation the arm has long left. On a simulated clock the world only
advances when the loop has ticked, so a slow machine runs the dry run slower than real time
but gives the same ticks: a dry run checks the policy and the gate, not this machine's spare
CPU. Ctrl-C becomes a stop request honoured on the next tick, a normal end.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from core.safety import SafetyReason

if TYPE_CHECKING:
    from learning.deploy.loop import ControlLoop, TickResult

TickSink = Callable[["TickResult"], None]


class EndReason(enum.StrEnum):
    """Why a run ended: its duration passed, the operator asked for a stop, a safety stop (gate
    refusal, stale or unusable data, the robot's own protective stop), or the loop overran."""

    DURATION = "duration"
    STOP_REQUEST = "stop_request"
    SAFETY = "safety"
    OVERRUN = "overrun"


@dataclass(frozen=True)
class RunSummary:
    """ticks run, commands sent, late ticks (started after their slot, within the overrun
    limit), why it ended (``reason``) and in words (``end``)."""

    ticks: int
    commands: int
    late_ticks: int
    end: str
    reason: EndReason

    @property
    def clean(self) -> bool:
        """It ran its duration or the operator stopped it (a safety stop is not a pass)."""
        return self.reason in (EndReason.DURATION, EndReason.STOP_REQUEST)


class SteppedWorld(Protocol):
    """A simulated world that advances only when stepped (the mock world with realtime off)."""

    @property
    def t_ns(self) -> int: ...

    def step(self, dt_s: float) -> None: ...


@dataclass
class _Tally:
    loop: ControlLoop
    on_tick: TickSink | None
    ticks: int = 0
    commands: int = 0
    late: int = 0

    def tick(self) -> TickResult:
        """One loop tick; Ctrl-C inside it becomes a stop request, honoured at once."""
        try:
            r = self.loop.tick()
        except KeyboardInterrupt:
            self.loop.request_stop()
            r = self.loop.tick()
        return self.count(r)

    def count(self, r: TickResult) -> TickResult:
        self.ticks += 1
        self.commands += r.q is not None
        if self.on_tick:
            self.on_tick(r)
        return r

    def summary(self, r: TickResult | None, overrun: bool = False) -> RunSummary:
        if r is None or r.stop is None:
            return RunSummary(self.ticks, self.commands, self.late, "duration", EndReason.DURATION)
        if overrun:
            reason = EndReason.OVERRUN
        elif r.stop.reason is SafetyReason.STOP_REQUEST and self.loop.stop_requested:
            reason = EndReason.STOP_REQUEST
        else:
            reason = EndReason.SAFETY
        end = f"{r.stop.reason}: {r.stop.detail}"
        return RunSummary(self.ticks, self.commands, self.late, end, reason)


def _sleep(sleep: Callable[[float], None], s: float, loop: ControlLoop) -> None:
    try:
        sleep(s)
    except KeyboardInterrupt:
        loop.request_stop()


def run_realtime(
    loop: ControlLoop,
    duration_s: float,
    on_tick: TickSink | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    max_period_ticks: float = 2.0,
) -> RunSummary:
    """Tick every ``loop.config.dt`` [s] of ``clock`` [s]; see the module docstring.

    The robot is stopped (stopJ) whatever happens, including an exception in a tick."""
    dt = loop.config.dt
    tally = _Tally(loop, on_tick)
    r: TickResult | None = None
    t_next = t_prev = clock()
    t_end = t_next + duration_s
    try:
        while clock() < t_end or loop.stop_requested:
            start = clock()
            if start - t_prev > max_period_ticks * dt:
                detail = f"control loop overran its {dt * 1e3:.0f} ms tick: {(start - t_prev) * 1e3:.0f} ms"  # noqa: E501
                r = tally.count(loop.halt(SafetyReason.STALE, detail))
                return tally.summary(r, overrun=True)
            t_prev = start
            r = tally.tick()
            if r.stop is not None:
                break
            t_next += dt
            wait = t_next - clock()
            if wait > 0:
                _sleep(sleep, wait, loop)
            else:
                tally.late += 1
    finally:
        loop.robot.stop()
        loop.planner.join()
    return tally.summary(r)


def run_simulated(
    loop: ControlLoop,
    world: SteppedWorld,
    duration_s: float,
    on_tick: TickSink | None = None,
    clock: Callable[[], float] | None = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> RunSummary:
    """Tick, then step ``world`` by one period, for ``duration_s`` [s] of world time.

    With a ``clock`` [s] the run is paced to it when the machine is fast enough (watchable
    telemetry), never faster; None runs as fast as possible. ``loop.clock`` must read the
    world's time. The robot is stopped (stopJ) whatever happens."""
    dt = loop.config.dt
    tally = _Tally(loop, on_tick)
    r: TickResult | None = None
    t_next = None if clock is None else clock()
    try:
        for _ in range(round(duration_s / dt)):
            r = tally.tick()
            if r.stop is not None:
                break
            world.step(dt)
            if clock is not None and t_next is not None:
                t_next += dt
                wait = t_next - clock()
                if wait > 0:
                    _sleep(sleep, wait, loop)
                else:
                    t_next = clock()  # slower than real time: no catching up, nothing is late
        else:
            if loop.stop_requested:  # Ctrl-C while pacing the last tick
                r = tally.tick()
    finally:
        loop.robot.stop()
        loop.planner.join()
    return tally.summary(r)
