"""Feasibility monitor: is the virtual robot able to follow the hand, and may we record?

State machine (every transition is a :class:`FeasibilityEvent`)::

    TRACKING --target infeasible--> INFEASIBLE(reason)      robot holds the last valid q
    INFEASIBLE --target feasible again--> AWAITING_REALIGN  still held, hand must come back
    AWAITING_REALIGN --target within tolerance of the held pose, and showing its solution
                      is no jump (within the speed limit, or within millimetres)--> TRACKING

``recording_allowed`` is true only in TRACKING. In INFEASIBLE the target is judged on its own
(unreachable, joint limit, singular, colliding) from the held configuration's branch; the speed
check needs a continuous motion and applies only while tracking.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from core.collision import RobotCollision
from core.environment import Environment, capsules_in_base
from core.ik import solve_flange, tcp_inverse, wrap_near
from core.kinematics import jacobian_from_frames, joint_frames
from core.poses import FloatArray, as_pose, as_vector, rotation_angle
from core.robot import DEFAULT_TCP, LINK_CAPSULES, Q_HOME, Q_MAX, Q_MIN, QD_MAX


class FeasibilityState(enum.Enum):
    """Where the monitor is in its state machine."""

    TRACKING = "tracking"
    INFEASIBLE = "infeasible"
    AWAITING_REALIGN = "awaiting_realign"


class FeasibilityReason(enum.Enum):
    """Why the robot stopped following the hand."""

    UNREACHABLE = "unreachable"
    JOINT_LIMIT = "joint_limit"
    SINGULARITY = "singularity"
    SELF_COLLISION = "self_collision"
    ENVIRONMENT_COLLISION = "environment_collision"
    SPEED_LIMIT = "speed_limit"
    #: The headset link went quiet; only raised by the session engine via force_infeasible.
    STALE = "stale"


@dataclass(frozen=True)
class FeasibilityEvent:
    """A state transition at t_ns [ns, session monotonic clock]; reason of the pause it
    starts or ends (None only for a transition with no pause involved)."""

    t_ns: int
    from_state: FeasibilityState
    to_state: FeasibilityState
    reason: FeasibilityReason | None


@dataclass(frozen=True)
class StepResult:
    """What to show and record after one sample.

    q: configuration shown [rad] (the held one when not tracking); reason: why it is held
    (None while tracking); solution_index / n_solutions: which of the shown pose's IK solutions
    is shown (0-based) and how many exist; clearance: per-link environment clearance [m] of q
    (empty without an environment); realign_distance: position distance [m] from the target to
    the held TCP pose (None while tracking); events: transitions during this call.
    """

    q: FloatArray
    state: FeasibilityState
    reason: FeasibilityReason | None
    solution_index: int
    n_solutions: int
    recording_allowed: bool
    clearance: dict[str, float]
    realign_distance: float | None
    events: tuple[FeasibilityEvent, ...] = ()


@dataclass(frozen=True)
class FeasibilityConfig:
    """Thresholds of the monitor.

    speed_tolerance: a joint may move up to QD_MAX * dt * this per sample (hand-tracking jitter);
    min_manipulability: |det J| below this is singular (UR3e at home: 0.0155);
    wrist_sin_min: |sin q5| below this is the wrist singularity;
    self_margin / environment_margin [m]: clearance below this is a collision;
    realign_position_tol [m] / realign_orientation_tol [rad]: how close the hand must come back
    to the held TCP pose (and then, closer still, to within one sample's speed limit in joint
    space, see the module doc); realign_step_s [s]: the longest sample interval that speed
    limit of the resuming step is computed over (default one sample at the Quest's slowest
    72 Hz); resume_position_tol [m] / resume_orientation_tol [rad]: so close to the held pose
    that resuming on the same branch is no visible jump whatever the joint step.
    """

    speed_tolerance: float = 1.5
    min_manipulability: float = 5e-5
    wrist_sin_min: float = 0.05
    self_margin: float = 0.0
    environment_margin: float = 0.0
    realign_position_tol: float = 0.03
    realign_orientation_tol: float = 0.25
    realign_step_s: float = 1.0 / 72.0
    resume_position_tol: float = 0.005
    resume_orientation_tol: float = 0.05
    table_z: float | None = None
    table_exempt_links: tuple[str, ...] = ("base", "shoulder")

    def __post_init__(self) -> None:
        for name in ("speed_tolerance", "realign_position_tol", "realign_orientation_tol",
                     "realign_step_s", "resume_position_tol", "resume_orientation_tol"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"FeasibilityConfig.{name} must be positive, got {v}")
        for name in ("min_manipulability", "wrist_sin_min", "self_margin", "environment_margin"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"FeasibilityConfig.{name} must be >= 0, got {v}")
        if self.table_z is not None and not math.isfinite(self.table_z):
            raise ValueError(f"FeasibilityConfig.table_z must be finite or None, got "
                             f"{self.table_z}")  # fmt: skip
        names = [c.name for c in LINK_CAPSULES]
        unknown = sorted(set(self.table_exempt_links) - set(names))
        if unknown:
            raise ValueError(f"FeasibilityConfig.table_exempt_links {unknown} are not capsules; "
                             f"valid: {names}")  # fmt: skip


@dataclass
class _Eval:
    """Outcome of judging one target."""

    reason: FeasibilityReason | None
    branch: int = -1
    q: FloatArray = field(default_factory=lambda: np.zeros(6))
    frames: FloatArray | None = None
    clearance: dict[str, float] = field(default_factory=dict)
    valid_branches: tuple[int, ...] = ()


class FeasibilityMonitor:
    """Turns TCP targets into a shown configuration, a state and events (see module doc).

    tcp: TCP in tool0 (4x4, default :data:`DEFAULT_TCP`); config: thresholds.
    """

    def __init__(self, tcp: FloatArray | None = None,
                 config: FeasibilityConfig | None = None) -> None:
        self.tcp = DEFAULT_TCP.copy() if tcp is None else as_pose(tcp, "tcp")
        self._tcp_inv = tcp_inverse(self.tcp)
        self.config = FeasibilityConfig() if config is None else config
        self._robot = RobotCollision()
        exempt = set(self.config.table_exempt_links)
        self._table_links = np.array([c.name not in exempt for c in LINK_CAPSULES])
        self._env: Environment | None = None
        self._t_last: int | None = None
        self._t_step: int | None = None
        self.reset(Q_HOME)

    @property
    def state(self) -> FeasibilityState:
        """Current state."""
        return self._state

    @property
    def environment(self) -> Environment | None:
        """The obstacle cloud in use, if any."""
        return self._env

    def reset(self, q: object) -> None:
        """Start TRACKING from configuration q [rad] (inside the limits); no speed reference."""
        qv = as_vector(q, 6, "q")
        if np.any(qv < Q_MIN) or np.any(qv > Q_MAX):
            raise ValueError(f"q {qv.tolist()} is outside the joint limits [{Q_MIN}, {Q_MAX}]")
        self._state = FeasibilityState.TRACKING
        self._reason: FeasibilityReason | None = None
        self._t_step = None
        self._branch = -1
        self._q = qv
        T = joint_frames(qv)[6] @ self.tcp
        roots = self._roots(T, qv)
        if roots[0]:
            nearest = int(np.argmin(np.max(np.abs(roots[1] - qv), axis=1)))
            self._branch = roots[0][nearest]
        self._commit(self._judge_static(T, qv, self._branch, roots), T)

    def hold_at(self, q: object) -> None:
        """While not tracking, hold configuration q [rad] instead of the last feasible one:
        the hand must come back to q's pose to resume. For teleoperation, where the robot is
        the real arm and stopped short of the hand's last target (commands are rate-limited),
        the operator comes back to where they see the arm, not to a target it never reached.
        No effect while tracking (the held q is then the shown one)."""
        qv = as_vector(q, 6, "q")
        if self._state is FeasibilityState.TRACKING:
            return
        if np.any(qv < Q_MIN) or np.any(qv > Q_MAX):
            raise ValueError(f"q {qv.tolist()} is outside the joint limits [{Q_MIN}, {Q_MAX}]")
        T = joint_frames(qv)[6] @ self.tcp
        roots = self._roots(T, qv)
        branch = self._branch
        if roots[0]:
            branch = roots[0][int(np.argmin(np.max(np.abs(roots[1] - qv), axis=1)))]
        self._commit(self._judge_static(T, qv, branch, roots), T)

    def set_environment(self, env: Environment | None) -> None:
        """Use ``env`` for environment collision from now on (None: no environment)."""
        if env is not None and not isinstance(env, Environment):
            raise ValueError(f"env must be a core.environment.Environment or None, got {env!r}")
        self._env = env
        self._clearance = {} if env is None else env.clearances(self._q)

    def step(self, T_base_tcp: object, t_ns: int) -> StepResult:
        """Feed one hand target: TCP pose in the base frame (4x4 [m]) at t_ns [ns]."""
        T = as_pose(T_base_tcp, "T_base_tcp")
        t = self._check_time(t_ns, step=True)
        dt = None if self._t_step is None else (t - self._t_step) * 1e-9
        self._t_step = t
        events: list[FeasibilityEvent] = []
        if self._state is FeasibilityState.TRACKING:
            ev = self._judge(T, self._q, self._branch, dt)
            if ev.reason is None:
                self._commit(ev, T)
            else:
                self._transition(events, t, FeasibilityState.INFEASIBLE, ev.reason)
        elif (self._state is FeasibilityState.INFEASIBLE
              and self._judge(T, self._q, self._branch, None).reason is None):
            self._transition(events, t, FeasibilityState.AWAITING_REALIGN, self._reason)
        if (self._state is FeasibilityState.AWAITING_REALIGN and dt is not None
                and self._close_to_held(T)):
            self._land(T, t, min(dt, self.config.realign_step_s), events)
        return self._result(T, events)

    def _land(self, T: FloatArray, t: int, dt: float, events: list[FeasibilityEvent]) -> None:
        """The hand is back within tolerance of the held pose: resume tracking once showing the
        target's solution (held branch) is no jump, else keep showing the held q.

        The pose tolerance alone let the shown arm jump up to 3 cm / 0.25 rad in one frame, and
        the unchecked joint-space path of that jump swept the fingers through the table. No jump
        means either of: the step is within the speed limit a tracked frame obeys
        (speed_tolerance over one sample of at most ``realign_step_s``: after a stale gap the
        held q is still one frame old on screen), or the target is within the tight
        ``resume_position_tol`` / ``resume_orientation_tol`` of the held pose. The second
        covers a hand held still near a singularity, where tremor alone exceeds the joint speed
        limit but the step, on the same branch, moves the arm by millimetres. A tight pose
        tolerance alone would not bound the joint step near a singularity; the speed rule alone
        would never let such a hand resume.
        """
        ev = self._judge(T, self._q, self._branch, None)
        if ev.reason is not None:
            return
        cfg = self.config
        H = self._T_shown
        slow = bool(np.all(np.abs(ev.q - self._q) <= QD_MAX * dt * cfg.speed_tolerance))
        close = (ev.branch == self._branch
                 and float(np.linalg.norm(T[:3, 3] - H[:3, 3])) <= cfg.resume_position_tol
                 and rotation_angle(T[:3, :3], H[:3, :3]) <= cfg.resume_orientation_tol)
        if slow or close:
            reason = self._reason
            self._commit(ev, T)
            self._transition(events, t, FeasibilityState.TRACKING, reason)

    def next_solution(self, t_ns: int) -> StepResult:
        """Switch the shown pose to its next feasible IK branch (the controller trigger).

        Cycles in branch order from the current one; stays when no other branch is feasible.
        The state does not change. t_ns [ns] orders the press against the samples.
        """
        self._check_time(t_ns, step=False)
        roots = self._roots(self._T_shown, self._q, into_limits=True)
        for offset in range(1, 9):
            k = (self._branch + offset) % 8
            if k in roots[0] and k != self._branch:
                q = roots[1][roots[0].index(k)]
                ev = self._judge_static(self._T_shown, q, k, roots)
                if ev.reason is None:
                    self._commit(ev, self._T_shown)
                    break
        return self._result(self._T_shown, [])

    def force_infeasible(self, reason: FeasibilityReason, t_ns: int) -> StepResult:
        """Hold the robot for an outside reason (e.g. STALE when the headset link goes quiet)."""
        if not isinstance(reason, FeasibilityReason):
            raise ValueError(f"reason must be a FeasibilityReason, got {reason!r}")
        t = self._check_time(t_ns, step=False)
        events: list[FeasibilityEvent] = []
        if self._state is not FeasibilityState.INFEASIBLE:
            self._transition(events, t, FeasibilityState.INFEASIBLE, reason)
        return self._result(self._T_shown, events)

    # -- internals ---------------------------------------------------------------------------

    def _check_time(self, t_ns: int, step: bool) -> int:
        if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
            raise ValueError(f"t_ns must be an integer timestamp [ns], got {t_ns!r}")
        t = int(t_ns)
        last = self._t_step if step else self._t_last
        if last is not None and (t <= last if step else t < last):
            raise ValueError(f"t_ns {t} does not advance past the previous sample at {last}")
        self._t_last = t if self._t_last is None else max(self._t_last, t)
        return t

    def _roots(self, T_base_tcp: FloatArray, q_ref: FloatArray,
               into_limits: bool = False) -> tuple[list[int], FloatArray, tuple[int, ...]]:
        """Branch indices, solutions wrapped nearest q_ref, and the branches that have an
        equivalent inside the limits (judged on the canonical roots in [-pi, pi], exact for
        limits that contain that range, as the UR3e's do)."""
        roots = solve_flange(T_base_tcp @ self._tcp_inv, float(q_ref[5]))
        if not roots:
            return [], np.empty((0, 6)), ()
        raw = np.array([r[1] for r in roots])
        ks = [r[0] for r in roots]
        inside = np.all((raw >= Q_MIN) & (raw <= Q_MAX), axis=1).tolist()
        valid = tuple(k for k, ok in zip(ks, inside, strict=True) if ok)
        return ks, wrap_near(raw, q_ref, into_limits)[0], valid

    def _judge(self, T: FloatArray, q_ref: FloatArray, branch: int,
               dt: float | None) -> _Eval:
        """Judge a target from q_ref: same branch if it exists, else the nearest root."""
        roots = self._roots(T, q_ref)
        ks, qs, _ = roots
        if not ks:
            return _Eval(FeasibilityReason.UNREACHABLE)
        i = ks.index(branch) if branch in ks else int(np.argmin(np.max(np.abs(qs - q_ref), axis=1)))
        ev = self._judge_static(T, qs[i], ks[i], roots)
        if ev.reason is None and dt is not None and np.any(
            np.abs(qs[i] - q_ref) > QD_MAX * dt * self.config.speed_tolerance
        ):
            ev.reason = FeasibilityReason.SPEED_LIMIT
        return ev

    def _judge_static(self, T: FloatArray, q: FloatArray, branch: int,
                      roots: tuple[list[int], FloatArray, tuple[int, ...]]) -> _Eval:
        """Limits, singularity, self- and environment collision of one configuration."""
        cfg = self.config
        ev = _Eval(None, branch, q, None, {}, roots[2])
        if np.any(q < Q_MIN) or np.any(q > Q_MAX):
            ev.reason = FeasibilityReason.JOINT_LIMIT
            return ev
        F = joint_frames(q)
        ev.frames = F
        J = jacobian_from_frames(F, self.tcp)
        singular = abs(np.linalg.det(J)) < cfg.min_manipulability
        if singular or abs(math.sin(q[4])) < cfg.wrist_sin_min:
            ev.reason = FeasibilityReason.SINGULARITY
        elif self._robot.in_collision(q, cfg.self_margin):
            ev.reason = FeasibilityReason.SELF_COLLISION
        else:
            if self._env is not None:
                ev.clearance, hit = self._env.query(q, cfg.environment_margin, F)
                if hit:
                    ev.reason = FeasibilityReason.ENVIRONMENT_COLLISION
            if ev.reason is None and cfg.table_z is not None and self._below_table(F):
                ev.reason = FeasibilityReason.ENVIRONMENT_COLLISION
        return ev

    def _below_table(self, F: FloatArray) -> bool:
        """Whether a checked link comes closer than the margin to the table plane (or below)."""
        cfg = self.config
        assert cfg.table_z is not None
        p0, p1, r = capsules_in_base(None, F)
        low = np.minimum(p0[:, 2], p1[:, 2]) - r
        return bool(np.any(low[self._table_links] < cfg.table_z + cfg.environment_margin))

    def _commit(self, ev: _Eval, T: FloatArray) -> None:
        self._q = ev.q.copy()
        self._branch = ev.branch
        F6 = ev.frames[6] if ev.frames is not None else joint_frames(ev.q)[6]
        self._T_shown = F6 @ self.tcp
        self._valid = ev.valid_branches
        self._clearance = ev.clearance if self._env is not None else {}

    def _transition(self, events: list[FeasibilityEvent], t: int, to: FeasibilityState,
                    reason: FeasibilityReason | None) -> None:
        events.append(FeasibilityEvent(t, self._state, to, reason))
        self._state = to
        self._reason = None if to is FeasibilityState.TRACKING else reason

    def _close_to_held(self, T: FloatArray) -> bool:
        H = self._T_shown
        return (float(np.linalg.norm(T[:3, 3] - H[:3, 3])) <= self.config.realign_position_tol
                and rotation_angle(T[:3, :3], H[:3, :3]) <= self.config.realign_orientation_tol)

    def _result(self, T: FloatArray, events: list[FeasibilityEvent]) -> StepResult:
        tracking = self._state is FeasibilityState.TRACKING
        index = self._valid.index(self._branch) if self._branch in self._valid else 0
        return StepResult(
            q=self._q.copy(),
            state=self._state,
            reason=self._reason,
            solution_index=index,
            n_solutions=len(self._valid),
            recording_allowed=tracking,
            clearance=dict(self._clearance),
            realign_distance=None if tracking
            else float(np.linalg.norm(T[:3, 3] - self._T_shown[:3, 3])),
            events=tuple(events),
        )
