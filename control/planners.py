"""Trajectory planners of Section III-C: one control law, four ways of producing x_d.

A planner works on scalars along the transport axis: it observes the hands' position x [m],
velocity v [m/s] and the force F [N] the robot applies on the beam along the axis, and produces the
desired motion x_d, v_d, a_d (turned into x_0 by eq. (3) in `law.AdmittanceController`), the
primitives trajectory X and its velocity V. A planner may override x_0 directly (`PassivePlanner`).

Every planner starts from the (x_d, v_d, a_d) handed to `reset`, so that switching planners at run
time does not make x_d jump.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from control.config import ControllerCfg, FollowerCfg, LeaderCfg, PrimitiveCfg
from control.filters import StepNotch
from control.fsm import FollowerFsm, FsmEvent
from control.primitives import CvpSequence, Interpolator, omega0_from_T
from protocol.vocabulary import FsmState, Mode, PrimitiveKind

# The sequence clock sums dt's; this absorbs the rounding of, e.g., 300 × 0.01 against 3 s.
_TIME_EPS = 1e-9  # [s]


@dataclass(frozen=True)
class PlannerObs:
    """What a planner sees each step, along the transport axis."""

    x: float  # hands' position [m]
    v: float  # hands' (object) velocity [m/s]
    F: float  # force applied BY the robot ON the beam [N]
    saturated: bool = False  # hands at their reach limit along the axis
    hold: bool = False  # neither v nor F says anything about the partner this step
    # While saturated: the velocity the unclamped hands would take, from eq. (2) [m/s]
    v_free: float | None = None


@dataclass(frozen=True)
class PlanOutput:
    """A planner's output along the transport axis."""

    x_d: float  # [m]
    v_d: float  # [m/s]
    a_d: float  # [m/s²]
    X: float  # primitives trajectory, the integral of V [m]
    V: float  # current primitive velocity [m/s]
    x_0: float | None = None  # equilibrium position overriding eq. (3) when set [m]
    fsm_state: FsmState | None = None  # the follower FSM's state, None for the other planners
    v_fsm: float | None = None  # the object velocity the follower FSM saw [m/s], None for others
    events: tuple[FsmEvent, ...] = ()


class Planner(Protocol):
    mode: Mode  # the controller mode this planner implements

    def reset(self, x_d: float, v_d: float = 0.0, a_d: float = 0.0) -> None:
        """Start the plan from the desired state (x_d, v_d, a_d)."""

    def step(self, obs: PlannerObs, dt: float) -> PlanOutput:
        """Advance the plan by dt [s]."""

    def set_cfg(self, cfg: ControllerCfg) -> None:
        """Use new settings from the next step on, keeping the plan's state."""


@runtime_checkable
class ShiftablePlanner(Planner, Protocol):
    """A planner whose x_d the controller can move, to keep it inside the hands' reach."""

    def shift_x_d(self, dx: float) -> PlanOutput:
        """Move x_d by dx [m] (the reach anti-windup); returns the shifted output of this step."""


def _low_pass(y: float, v: float, tau: float, dt: float) -> float:
    """One step of an exact first-order low-pass of v with time constant tau [s] (tau 0: v)."""
    return v if tau <= 0.0 else y + (v - y) * -math.expm1(-dt / tau)


def _plan(interp: Interpolator, **extra) -> PlanOutput:
    return PlanOutput(interp.x_d, interp.v_d, interp.a_d, interp.X, interp.V, **extra)


class FollowerPlanner:
    """Proactive follower of Section IV: FSM (IV-B) → V → interpolator (IV-A) → x_d.

    Every primitive, FSM-made, lasts the FSM's T (`FollowerCfg.T`). While the hands are
    saturated the FSM sees `v_free`, the velocity they would take unclamped, instead of the clamped
    v. With `FollowerCfg.v_filter_tau` > 0 it sees that through an exact first-order low-pass,
    started at v_d; with a step frequency `step_f0` [Hz] and `FollowerCfg.v_notch_q` > 0 a brake
    in V is tested on the same low-pass of v after a notch at `step_f0` (`v_stop`), the other
    thresholds on v as it is; `v_slow_tau` makes the slower view `v_slow` the
    same way (`fsm`: confirmation of a start, of a brake in TV and of a reversal; starts after a
    stop).

    With `FollowerCfg.brake_tau` > 0, in T0 x_d's rest point (where the eq. (9) transition to
    V = 0 would bring x_d to rest) eases onto the object x: the brake is seen once the object has
    slowed, and the plan, still at V then, would stop about 0.3·V·T past a partner who already
    stands (0.05 m at 0.15 m/s), leaving them k·(x_d - x) to hold. x_d moves continuously (a
    `shift` per tick); held on `hold` and saturated steps. The rest point is exact for the
    critically damped interpolator and an estimate for the minimum-jerk one.

    Departure from the paper: a sample of V (IV-B: "V is set to the current object velocity v")
    takes the object's mean velocity over the last T, (x(t) - x(t - T))/T, once the plan has run
    for T. Stepping shakes v about its mean with the step period (Fig. 6's oscillations), and
    samples taken every T fall at the same phase of a gait whose step lasts about T, so they
    drift away from the partner's speed; the mean over T is the partner's speed whatever the
    phase. Thresholds still see v.
    """

    mode = Mode.FOLLOWER

    def __init__(self, follower: FollowerCfg, primitive: PrimitiveCfg, step_f0: float | None = None):
        self.fsm = FollowerFsm(follower)
        self.interp = Interpolator(primitive)
        self.step_f0 = step_f0  # [Hz] the walker's step frequency (None: no notch)
        self._notch: StepNotch | None = None  # made on the first step, when dt is known
        self.v_filtered = 0.0  # [m/s]
        self.v_stop: float | None = None  # [m/s] v without the steps' shake, low-passed (None: no notch)
        self.v_slow = 0.0  # [m/s]
        self._x_past: deque[float] = deque()  # the hands' positions over the last T [m]

    def reset(self, x_d: float, v_d: float = 0.0, a_d: float = 0.0) -> None:
        self.fsm.reset()
        self.interp.reset(x_d, v_d, a_d)
        self.v_filtered = self.v_slow = float(v_d)
        self._notch = self.v_stop = None
        self._x_past.clear()

    def shift_x_d(self, dx: float) -> PlanOutput:
        """Move x_d by dx [m] (the reach anti-windup); returns the shifted output of this step."""
        self.interp.shift(dx)
        return dataclasses.replace(self._out, x_d=self.interp.x_d)

    def _rest_point(self) -> float:
        """Where x_d comes to rest [m] on the current eq. (9) transition to V = 0: with e = v_d,
        e(t) = (e0 + c t) e^{-ω0 t}, c = a_d + ω0 e0, the remaining travel is ∫e = e0/ω0 + c/ω0²."""
        i = self.interp
        w = omega0_from_T(i.T, i.cfg.settle_fraction)
        return i.x_d + 2.0 * i.v_d / w + i.a_d / (w * w)

    def set_cfg(self, cfg: ControllerCfg) -> None:
        self.fsm.cfg = cfg.follower
        self.interp.cfg = cfg.primitive
        if self._notch is not None:
            self._notch.set_Q(cfg.follower.v_notch_q)

    def _notched(self, v: float, dt: float) -> float | None:
        """v [m/s] without the steps' shake at `step_f0` (None without a notch)."""
        Q = self.fsm.cfg.v_notch_q
        if self.step_f0 is None or Q <= 0.0:
            self._notch = None
            return None
        if self._notch is None:
            self._notch = StepNotch(self.step_f0, dt, Q)
            self._notch.prime(v)
        elif abs(self._notch.dt - dt) > 1e-12:  # a stall's one long step: the notch starts anew
            self._notch.prime(v)
            return v
        return self._notch.step(v)

    def step(self, obs: PlannerObs, dt: float) -> PlanOutput:
        cfg = self.fsm.cfg
        v = obs.v if obs.v_free is None else obs.v_free
        notched = self._notched(v, dt)
        v_stop = self.v_filtered if self.v_stop is None else self.v_stop  # a notch just made starts there
        self.v_stop = None if notched is None else _low_pass(v_stop, notched, cfg.v_filter_tau, dt)
        self.v_filtered = _low_pass(self.v_filtered, v, cfg.v_filter_tau, dt)
        self.v_slow = _low_pass(self.v_slow, v, cfg.v_slow_tau, dt)
        n = max(1, round(self.fsm.cfg.T / dt))
        self._x_past.append(obs.x)
        while len(self._x_past) > n + 1:
            self._x_past.popleft()
        v_mean = (obs.x - self._x_past[0]) / (n * dt) if len(self._x_past) == n + 1 else None
        out = self.fsm.step(self.v_filtered, dt, obs.saturated, obs.hold, v_mean, self.v_slow, self.v_stop, obs.x)
        self.interp.set_target(out.V, cfg.T)
        self.interp.step(dt)
        if out.state is FsmState.T0 and cfg.brake_tau > 0.0 and not (obs.hold or obs.saturated):
            self.interp.shift((obs.x - self._rest_point()) * -math.expm1(-dt / cfg.brake_tau))
        self._out = _plan(self.interp, fsm_state=out.state, v_fsm=self.v_filtered, events=out.events)
        return self._out


class _SequenceClock:
    """Which primitive of a CVP sequence is current at sequence time tau [s].

    A "change" primitive targets (V, its T); a "stay" primitive targets V with the default
    transition time (a no-op after a change to the same V). Past the end the target is V = 0.
    """

    def __init__(self, sequence: CvpSequence, primitive: PrimitiveCfg):
        self.sequence = sequence.validate(primitive)
        self.T_default = primitive.T
        self.tau = 0.0

    def target(self) -> tuple[float, float]:
        """(V [m/s], T [s]) of the primitive current at tau."""
        start = 0.0
        for p in self.sequence.primitives:
            if self.tau + _TIME_EPS < start + p.T:
                return p.V, p.T if p.kind is PrimitiveKind.CHANGE else self.T_default
            start += p.T
        return 0.0, self.T_default

    @property
    def done(self) -> bool:
        """The sequence is over (the target is then V = 0)."""
        return self.tau + _TIME_EPS >= self.sequence.duration


class StandalonePlanner:
    """Executes a CVP sequence from the moment of `reset` (Section IV-A, standalone mode)."""

    mode = Mode.STANDALONE

    def __init__(self, sequence: CvpSequence, primitive: PrimitiveCfg):
        self.clock = _SequenceClock(sequence, primitive)
        self.interp = Interpolator(primitive)

    @property
    def done(self) -> bool:
        """The whole sequence has been executed."""
        return self.clock.done

    def reset(self, x_d: float, v_d: float = 0.0, a_d: float = 0.0) -> None:
        self.clock.tau = 0.0
        self.interp.reset(x_d, v_d, a_d)

    def shift_x_d(self, dx: float) -> PlanOutput:
        """Move x_d by dx [m] (the reach anti-windup); returns the shifted output of this step."""
        self.interp.shift(dx)
        return dataclasses.replace(self._out, x_d=self.interp.x_d)

    def set_cfg(self, cfg: ControllerCfg) -> None:
        self.clock.T_default = cfg.primitive.T
        self.interp.cfg = cfg.primitive

    def step(self, obs: PlannerObs, dt: float) -> PlanOutput:
        self.interp.set_target(*self.clock.target())
        self.interp.step(dt)
        self.clock.tau += dt
        self._out = _plan(self.interp)
        return self._out


class LeaderPlanner:
    """Executes a CVP sequence, slowing down or holding while the partner resists.

    The resisting force is r = s·F, the robot's force on the beam along the planned direction
    s = sign(V_seq). The sequence's velocity and clock are scaled by
    alpha = clip((F_stop - r) / (F_stop - F_resist), 0, 1): full speed up to F_resist, a pause from
    F_stop on, and the motion resumes where it stopped once r drops. The interpolator smooths the
    changes of alpha·V_seq over the primitive's T.
    """

    mode = Mode.LEADER

    def __init__(self, sequence: CvpSequence, primitive: PrimitiveCfg, leader: LeaderCfg):
        self.cfg = leader
        self.clock = _SequenceClock(sequence, primitive)
        self.interp = Interpolator(primitive)
        self.alpha = 1.0  # [-]

    @property
    def done(self) -> bool:
        """The whole sequence has been executed."""
        return self.clock.done

    def reset(self, x_d: float, v_d: float = 0.0, a_d: float = 0.0) -> None:
        self.clock.tau = 0.0
        self.alpha = 1.0
        self.interp.reset(x_d, v_d, a_d)

    def shift_x_d(self, dx: float) -> PlanOutput:
        """Move x_d by dx [m] (the reach anti-windup); returns the shifted output of this step."""
        self.interp.shift(dx)
        return dataclasses.replace(self._out, x_d=self.interp.x_d)

    def set_cfg(self, cfg: ControllerCfg) -> None:
        self.cfg = cfg.leader
        self.clock.T_default = cfg.primitive.T
        self.interp.cfg = cfg.primitive

    def step(self, obs: PlannerObs, dt: float) -> PlanOutput:
        V_seq, T = self.clock.target()
        resist = math.copysign(1.0, V_seq) * obs.F if V_seq != 0.0 else 0.0
        span = self.cfg.F_stop - self.cfg.F_resist
        self.alpha = min(1.0, max(0.0, (self.cfg.F_stop - resist) / span))
        self.interp.set_target(self.alpha * V_seq, T)
        self.interp.step(dt)
        self.clock.tau += self.alpha * dt
        self._out = _plan(self.interp)
        return self._out


class PassivePlanner:
    """Passive behaviour of Fig. 7: x_0 = x, so eq. (1) leaves pure damping, F = -b ẋ.

    x_0 is output directly: x_d = x in eq. (3) would give x_0 = x + b ẋ / k and F = 0, not a
    damper. The reported x_d moves with the hands (v_d = v) from where the previous plan left it,
    keeping that offset, so that switching to and from this planner leaves x_d continuous.
    """

    mode = Mode.PASSIVE

    def __init__(self) -> None:
        self.reset(0.0)

    def reset(self, x_d: float, v_d: float = 0.0, a_d: float = 0.0) -> None:
        self._x_d_start = x_d
        self._offset: float | None = None  # x_d - x [m], fixed at the first step

    def set_cfg(self, cfg: ControllerCfg) -> None:
        """No settings."""

    def step(self, obs: PlannerObs, dt: float) -> PlanOutput:
        if self._offset is None:
            self._offset = self._x_d_start + obs.v * dt - obs.x
        x_d = obs.x + self._offset
        return PlanOutput(x_d, obs.v, 0.0, x_d, obs.v, x_0=obs.x)
