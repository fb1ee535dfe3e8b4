"""The deployment safety gate: every joint command a policy produces passes here first.

A command is refused (never clipped into something else) when it is non-finite, outside the joint
limits, would move a joint faster than its speed limit over one control period, leads the measured
configuration by more than the arm can move in ``lag_ticks`` periods at that limit, reaches below
the table plane or out of the workspace box (hard limits, base frame), puts the robot in
self-collision, or collides with the live environment (the depth cloud minus what the camera sees
of the robot, see ``sessions.robot_environment``). The caller stops the robot on a refusal;
:class:`SafetyGate` keeps a log of every refusal with its reason.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from core.environment import capsules_in_base
from core.robot import GRIPPER, JOINT_NAMES, LINK_CAPSULES, Q_MAX, Q_MIN, QD_MAX

FloatArray = NDArray[np.float64]


class SafetyReason(enum.StrEnum):
    NON_FINITE = "non_finite"
    JOINT_LIMIT = "joint_limit"
    SPEED_LIMIT = "speed_limit"
    STEP_LIMIT = "step_limit"
    TABLE = "table"
    WORKSPACE = "workspace"
    SELF_COLLISION = "self_collision"
    ENVIRONMENT_COLLISION = "environment_collision"
    STALE = "stale"
    STOP_REQUEST = "stop_request"


class CollisionCheck(Protocol):
    """Anything that says whether the robot collides at q [rad] (core.collision's classes do)."""

    def in_collision(self, q: object) -> bool: ...


class ClearanceCheck(Protocol):
    """An obstacle model that gives per-link clearances [m] at q [rad] and whether one is below
    ``margin`` [m], the fingers ``opening_m`` [m] apart (None: fully open)
    (``core.environment.Environment.query``)."""

    def query(
        self, q: object, margin: float | None = 0.0, *, opening_m: float | None = None
    ) -> tuple[dict[str, float], bool]: ...


Vec3 = tuple[float, float, float]
_AXES = "xyz"


@dataclass(frozen=True)
class SafetyConfig:
    """Limits for deployment, in the robot base frame.

    q_min/q_max [rad]: joint limits (default the UR3e's), shrunk by ``limit_margin`` [rad];
    qd_max [rad/s] = UR3e limits x ``speed_scale``; dt: control period [s] (25 Hz);
    lag_ticks: how many control periods of motion at qd_max a command may lead the measured q
    (the arm's tracking lag: one period of command plus the servo's time constant, 1.6 periods
    for the mock arm at 25 Hz), so the step bound is ``max_deviation`` = qd_max x dt x lag_ticks
    per joint [rad]: below two periods at the full speed limit, what the old fixed 0.25 rad let
    through;
    table_z [m]: z of the table top; no checked capsule may reach below it. The default 0 is the
    base's mounting plane, the table top for an arm bolted to the table it works on (as in the
    mock world); None for no table plane (an arm on a pedestal that reaches below its mount);
    workspace_min / workspace_max [m]: corners of a box every checked capsule must stay inside
    (None: no box); hard_limit_exempt: capsules fixed at the mount, not checked against either.
    """

    q_min: FloatArray = field(default_factory=lambda: Q_MIN.copy())
    q_max: FloatArray = field(default_factory=lambda: Q_MAX.copy())
    limit_margin: float = np.deg2rad(2.0)
    speed_scale: float = 0.5
    lag_ticks: float = 1.75
    dt: float = 1.0 / 25.0
    table_z: float | None = 0.0
    workspace_min: Vec3 | None = None
    workspace_max: Vec3 | None = None
    hard_limit_exempt: tuple[str, ...] = ("base", "shoulder")

    def __post_init__(self) -> None:
        if not 0 < self.speed_scale <= 1:
            raise ValueError(f"speed_scale must be in (0, 1], got {self.speed_scale}")
        if not (self.dt > 0 and self.lag_ticks > 0):
            raise ValueError(f"dt and lag_ticks must be > 0, got {self.dt}, {self.lag_ticks}")
        if self.table_z is not None and not np.isfinite(self.table_z):
            raise ValueError(f"table_z must be finite [m] or None, got {self.table_z}")
        if (self.workspace_min is None) != (self.workspace_max is None):
            raise ValueError("workspace_min and workspace_max go together (both or neither)")
        if self.workspace_min is not None and self.workspace_max is not None:
            lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo + hi)):
                raise ValueError("workspace_min/max must be finite (x, y, z) [m]")
            if np.any(lo >= hi):
                raise ValueError(f"workspace_min {lo.tolist()} must be below workspace_max "
                                 f"{hi.tolist()} on every axis")  # fmt: skip
        names = [c.name for c in LINK_CAPSULES]
        unknown = sorted(set(self.hard_limit_exempt) - set(names))
        if unknown:
            raise ValueError(f"hard_limit_exempt {unknown} are not capsules; valid: {names}")

    @property
    def qd_max(self) -> FloatArray:
        return QD_MAX * self.speed_scale

    @property
    def max_deviation(self) -> FloatArray:
        """Largest distance [rad] per joint of a command from the measured q."""
        return self.qd_max * self.dt * self.lag_ticks


@dataclass(frozen=True)
class SafetyDecision:
    """ok: the command may be sent; otherwise reason and a human-readable detail.
    clearance: per-link clearance [m] of q to the environment, when the gate checked it (empty
    when it has none, or refused q before reaching that check)."""

    ok: bool
    q: FloatArray
    reason: SafetyReason | None = None
    detail: str = ""
    t_ns: int = 0
    clearance: Mapping[str, float] = field(default_factory=dict)


#: A gripper commanded closed that reads at most this (fraction of the stroke) is closed on
#: nothing; between it and fully open it is closed on an object.
GRIP_EMPTY = 0.02


def finger_envelope(opening: float, commanded_open: bool, age_s: float, dt_s: float) -> float:
    """The finger opening [m] the gate checks a command at, for ``SafetyGate.check``: the
    measured ``opening`` (fraction of the stroke) plus what the fingers could open at the
    gripper's top speed in the reading's age (``age_s`` [s]) and one control period (``dt_s``
    [s]) while they are commanded closed and closed on nothing; fully open otherwise.

    The collision model has the fingers fully open, which a closed gripper is not: a gripper
    closed on nothing passing a bowl's rim with its fingers 2 cm clear was refused because
    fully open fingers would have met it (false stops of stack policies, issue 18). An open
    command is checked with the fingers fully open before it is sent, so they never open into
    what the gate has seen. Closed on an object they stay modelled fully open: the environment
    near a held object is not remembered (``sessions.robot_environment``), so what the live
    frame cuts as the fingers' own within a few cm of them is missing, and the open fingers'
    reach is what keeps a box beside the grip an obstacle."""
    if commanded_open or opening > GRIP_EMPTY:
        return GRIPPER.stroke
    grow = GRIPPER.stroke * (max(age_s, 0.0) + dt_s) / GRIPPER.full_stroke_s
    return float(min(GRIPPER.stroke, max(float(opening), 0.0) * GRIPPER.stroke + grow))


def _worst(excess: FloatArray) -> str:
    j = int(np.argmax(excess))
    return JOINT_NAMES[j]


def hard_limit_violation(config: SafetyConfig, q: FloatArray) -> tuple[SafetyReason, str] | None:
    """The table plane and the workspace box of ``config`` against the robot's capsules at q
    [rad] (fingers fully open): the reason and a detail naming the capsule and how far it is
    out, or None. A capsule's extent along an axis is its endpoints' range +- its radius."""
    p0, p1, r = capsules_in_base(q)
    keep = np.array([c.name not in config.hard_limit_exempt for c in LINK_CAPSULES])
    names = [c.name for c, k in zip(LINK_CAPSULES, keep, strict=True) if k]
    lo = np.minimum(p0, p1)[keep] - r[keep, None]
    hi = np.maximum(p0, p1)[keep] + r[keep, None]
    if config.table_z is not None:
        below = config.table_z - lo[:, 2]
        k = int(np.argmax(below))
        if below[k] > 0.0:
            return SafetyReason.TABLE, (
                f"{names[k]} {below[k] * 1e3:.1f} mm below the table top "
                f"(z = {config.table_z:.3f} m in the base frame)"
            )
    if config.workspace_min is not None and config.workspace_max is not None:
        wmin, wmax = np.asarray(config.workspace_min), np.asarray(config.workspace_max)
        out = np.concatenate([wmin - lo, hi - wmax], axis=1)  # (n, 6): -x -y -z +x +y +z
        worst = int(np.argmax(out))
        k, a = divmod(worst, 6)
        if out[k, a] > 0.0:
            side, axis = ("<", ">")[a // 3], _AXES[a % 3]
            bound = (wmin, wmax)[a // 3][a % 3]
            return SafetyReason.WORKSPACE, (
                f"{names[k]} {out[k, a] * 1e3:.1f} mm outside the workspace box "
                f"({axis} {side} {bound:.3f} m in the base frame)"
            )
    return None


class SafetyGate:
    """Checks joint commands; see the module docstring. ``self_collision`` and ``environment``
    are optional checkers (``core.collision.RobotCollision`` / ``Environment``)."""

    def __init__(
        self,
        config: SafetyConfig | None = None,
        self_collision: CollisionCheck | None = None,
        environment: ClearanceCheck | None = None,
        on_refusal: Callable[[SafetyDecision], None] | None = None,
    ) -> None:
        self.config = config or SafetyConfig()
        self.self_collision = self_collision
        self.environment = environment
        self.on_refusal = on_refusal
        self.refusals: list[SafetyDecision] = []
        self._last_cmd: FloatArray | None = None

    def set_environment(self, environment: ClearanceCheck | None) -> None:
        """Replace the environment (rebuilt from each new depth frame)."""
        self.environment = environment

    def reset(self) -> None:
        """Forget the previous command (after a stop or at the start of a run)."""
        self._last_cmd = None

    def refuse(
        self,
        q: FloatArray,
        reason: SafetyReason,
        detail: str,
        t_ns: int = 0,
        clearance: Mapping[str, float] | None = None,
    ) -> SafetyDecision:
        """Record a refusal (also for reasons found outside the gate: stale data, stop request)."""
        d = SafetyDecision(False, np.asarray(q, np.float64), reason, detail, t_ns,
                           dict(clearance or {}))  # fmt: skip
        self.refusals.append(d)
        self._last_cmd = None
        if self.on_refusal:
            self.on_refusal(d)
        return d

    def check(self, q_cmd: object, q_now: object, t_ns: int = 0,
              opening_m: float | None = None) -> SafetyDecision:  # fmt: skip
        """Decide on command q_cmd [rad] given the measured q_now [rad]. opening_m: the widest
        the fingers can be until the next check [m] (:func:`finger_envelope`), which the
        environment check places them at (None: fully open)."""
        c = self.config
        q = np.asarray(q_cmd, np.float64).reshape(-1)
        qn = np.asarray(q_now, np.float64).reshape(-1)
        if q.shape != (6,) or qn.shape != (6,):
            return self.refuse(
                q, SafetyReason.NON_FINITE, f"q must be 6 values, got {q.shape}", t_ns
            )
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qn))):
            return self.refuse(
                q, SafetyReason.NON_FINITE, "command or measured q is not finite", t_ns
            )
        lo, hi = c.q_min + c.limit_margin, c.q_max - c.limit_margin
        if np.any(q < lo) or np.any(q > hi):
            j = _worst(np.maximum(lo - q, q - hi))
            return self.refuse(q, SafetyReason.JOINT_LIMIT, f"{j} outside its limits", t_ns)
        ref = qn if self._last_cmd is None else self._last_cmd
        speed = np.abs(q - ref) / c.dt
        if np.any(speed > c.qd_max):
            j = _worst(speed / c.qd_max)
            k = JOINT_NAMES.index(j)
            return self.refuse(
                q,
                SafetyReason.SPEED_LIMIT,
                f"{j} at {speed[k]:.2f} rad/s > {c.qd_max[k]:.2f} rad/s",
                t_ns,
            )
        dev = np.abs(q - qn)
        lead = c.max_deviation
        if np.any(dev > lead):
            k = JOINT_NAMES.index(_worst(dev / lead))
            return self.refuse(
                q,
                SafetyReason.STEP_LIMIT,
                f"{JOINT_NAMES[k]} {dev[k]:.3f} rad from the measured q > {lead[k]:.3f} rad "
                f"({c.lag_ticks:g} ticks at its speed limit)",
                t_ns,
            )
        hard = hard_limit_violation(c, q)
        if hard is not None:
            return self.refuse(q, *hard, t_ns)
        if self.self_collision is not None and self.self_collision.in_collision(q):
            return self.refuse(q, SafetyReason.SELF_COLLISION, "commanded q self-collides", t_ns)
        clearance: Mapping[str, float] = {}
        if self.environment is not None:
            clearance, hit = self.environment.query(q, 0.0, opening_m=opening_m)
            if hit:
                link = min(clearance, key=clearance.__getitem__)
                return self.refuse(
                    q,
                    SafetyReason.ENVIRONMENT_COLLISION,
                    f"{link} {-1e3 * clearance[link]:.1f} mm into the depth cloud at the "
                    f"commanded q",
                    t_ns,
                    clearance,
                )
        self._last_cmd = q
        return SafetyDecision(True, q, t_ns=t_ns, clearance=dict(clearance))
