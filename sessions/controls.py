"""Left-controller gestures from the paper: trigger cycles IK solutions, grip + joystick moves the
robot base, Y starts and X ends a recording. Edges are detected here so a held button acts once."""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

from hal.types import ControllerState


@dataclass(frozen=True, slots=True)
class Gestures:
    """What the operator asked for with one controller sample. jog: (x, y) joystick in [-1, 1]
    while grip is held (None otherwise); yaw: joystick-x while grip and trigger are both held."""

    next_solution: bool = False
    start_recording: bool = False
    stop_recording: bool = False
    jog: tuple[float, float] | None = None
    jog_yaw: float = 0.0


class ControllerEdges:
    """Turns controller states into gestures (rising edges; thresholds on the analog inputs)."""

    def __init__(self, trigger_threshold: float = 0.5, grip_threshold: float = 0.5,
                 deadzone: float = 0.15) -> None:  # fmt: skip
        self.trigger_threshold = trigger_threshold
        self.grip_threshold = grip_threshold
        self.deadzone = deadzone
        self._prev = ControllerState()

    def update(self, c: ControllerState) -> Gestures:
        p, self._prev = self._prev, c
        grip = c.grip >= self.grip_threshold
        trigger = c.trigger >= self.trigger_threshold
        was_trigger = p.trigger >= self.trigger_threshold
        jx, jy = (v if abs(v) >= self.deadzone else 0.0 for v in c.joystick)
        rotating = grip and trigger
        return Gestures(
            next_solution=trigger and not was_trigger and not grip,
            start_recording=c.y and not p.y,
            stop_recording=c.x and not p.x,
            jog=(0.0, jy) if rotating else ((jx, jy) if grip else None),
            jog_yaw=jx if rotating else 0.0,
        )


class ControllerInjection:
    """Controller states from another input (the console's keys), merged into the next headset
    samples the session processes (thread-safe).

    A press lasts ``samples`` processed samples (one for the trigger: the session acts on its
    rising edge; several for a jog: the base moves a little per sample) and is followed by one
    released sample, so the next press is an edge again. Analog inputs merge by maximum; the
    joystick of an injected grip replaces the headset's.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pending: deque[tuple[ControllerState, int]] = deque()

    def press(self, state: ControllerState, samples: int = 1) -> None:
        if samples < 1:
            raise ValueError(f"an injected press lasts >= 1 sample, got {samples}")
        with self._lock:
            self._pending.append((state, samples))
            self._pending.append((ControllerState(), 1))

    def merge(self, c: ControllerState) -> ControllerState:
        """``c`` with the pending press merged in; consumes one sample of it."""
        with self._lock:
            if not self._pending:
                return c
            state, left = self._pending[0]
            if left <= 1:
                self._pending.popleft()
            else:
                self._pending[0] = (state, left - 1)
        return ControllerState(
            trigger=max(c.trigger, state.trigger), grip=max(c.grip, state.grip),
            x=c.x or state.x, y=c.y or state.y,
            joystick=state.joystick if state.grip else c.joystick,
        )  # fmt: skip
