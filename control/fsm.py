"""The follower's four-state machine of Section IV-B, triggered by velocity thresholds (IV-C).

States: "0" (zero CVP, V = 0), "TV" (acceleration, V = ±V_default), "V" (CVP, V re-sampled from
the object velocity v every T seconds), "T0" (braking, V = 0). The paper describes positive
motion; here s = sign(V) is the direction of the current motion and every test is made on the
speed along it, u = s·v, so negative motion mirrors positive motion exactly.

Transitions (δt is the time spent in the current state):

- 0 → TV when |v| > v_start and the slower view of v (`FollowerCfg.v_slow_tau`) agrees,
  s·v_slow > v_start with s = sign(v): s = sign(v), V = s·V_default. Through the damper the
  slow view is the partner's force impulse over about v_slow_tau (v_slow ≈ F_h/b averaged): a
  walk sustains it, a push that comes back (III-A's third person who "punctually hits" the
  object, the `hit` profile) moves the fast v past v_start and the slow view not; the paper
  starts on the first threshold crossing of v (IV-B), and TV's V_default then drags the object
  on and makes the body step under a partner who stands. For `settle_time` after a stop
  (T0 → 0 on timeout) the start is |v_slow| > v_reverse instead: the body walking its last
  steps pushes the object by up to ±0.1 m/s, which v, filtered for speed, passes. A tick after
  a reversal, v itself starts the motion the other way (|v| > v_start).
- TV → V when δt ≥ T: V = v, clipped to ±V_max.
- V: every T seconds V = v, clipped to ±V_max.
- TV or V → T0 on braking, u < min(v_brake, brake_fraction·U), as soon as it is detected
  (regardless of T, IV-B). U is |V| in state V; in TV, V_default is not yet realised, so U is the
  peak of u since entering TV. A reversal makes u negative, so it brakes first. In TV the slow
  view must brake too (s·v_slow below the same threshold): there the plan's own V_default,
  faster than a partner who starts slowly (a minimum-jerk start), drags the object and lifts
  the peak U, while the body takes its first steps and shakes v; a dip of v then fell under
  brake_fraction·U and the FSM stopped a partner who was still accelerating. A partner who
  aborts a start within T is seen a little later (the slow view lags by about
  v_slow_tau - v_filter_tau); in V the brake stays on v alone, as fast as it is. With a
  `brisk_pace` (cocarry's default, not the paper's) the fraction in V goes from
  `brake_fraction` at half that pace to `brake_fraction_brisk` at it, and so does the view the
  brake is tested on, from `v_stop` (the planner's v without the steps' shake) to v; in TV it
  is `brake_fraction_brisk` at any pace, and so it is in V's first primitive (until its first
  re-sample): that V was sampled while TV's V_default still dragged the object past a partner
  slower than V_default, and the object easing back to the partner's pace is no stop.
- T0 → 0 when δt ≥ T, or at once when the object already moves the other way, u < -v_reverse
  and, on the slower view, s·v_slow < -v_start (cause "reversal"; v_reverse ≥ v_start). A
  reversal thus goes V → T0 → 0 → TV with the other sign, the 0 → TV a tick after the T0 → 0.
- With `drift_start` and the object's position x, distance stands in for speed where a partner
  walks back at about v_reverse: in T0 the object back by more than drift_start from its furthest
  point along s, with the slow view beyond -v_start, is a reversal too. The body's rebound at a
  stop is quick but short.

Departure from the paper: its T0 always lasts T, so a direct reversal (the task of Section II,
forward then straight back) is detected only T after the brake. IV-B itself says a primitive is
interrupted as soon as an event is detected, regardless of T; a partner who already moves the
object the other way faster than a start is such an event, so T0 ends there.

While the hands are at their reach limit (`saturated`), their clamped velocity says nothing about
the partner (an FSM that saw it would sample V ≈ 0 there and cycle), and the caller passes as
v the velocity the unclamped hands would take (`law`: eq. (2) without inertia). That
is a partner's force F_h against the limit seen through the damper, F_h/b, so a start needs the
same force b·v_start as from free hands: a partner who pulls the parked robot's hands against a
limit starts it that way. In TV and V no braking and no sampling of V take place while saturated
(the estimate holds the plan's velocity as well, and V must stay what the walker can follow); a
sample or the TV → V transition that falls due meanwhile waits until the saturation ends. On
`hold` steps (neither v nor the force says anything about the partner) nothing but a timeout
happens. The state timers keep running.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.config import FollowerCfg
from protocol.vocabulary import FsmState

# Timers compare δt to T after summing dt's; this absorbs the rounding of, e.g., 100 × 0.01.
_TIME_EPS = 1e-9  # [s]


@dataclass(frozen=True)
class FsmEvent:
    """A transition at FSM time t [s], with the V [m/s] it set and the v [m/s] that caused it."""

    t: float
    src: FsmState
    dst: FsmState
    V: float
    v: float
    cause: str  # "start", "sampled", "brake", "timeout" or "reversal"


@dataclass(frozen=True)
class FsmOutput:
    state: FsmState
    V: float  # planned velocity [m/s]
    events: tuple[FsmEvent, ...]  # transitions taken in this step (at most one)


class FollowerFsm:
    """Reactive generator of the follower's velocity target V from the object velocity v."""

    def __init__(self, cfg: FollowerCfg):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Back to state 0 with V = 0 and the clock at t = 0."""
        self.state = FsmState.ZERO
        self.V = 0.0
        self.t = 0.0  # [s]
        self._in_state = 0.0  # δt [s]
        self._since_sample = 0.0  # [s]
        self._sign = 0.0
        self._u_peak = 0.0  # [m/s]
        self._settle_left = 0.0  # [s] of settling left after a stop
        self._reversed = False  # in state 0 after a reversal
        self._first_cvp = False  # in V's first primitive, before its first re-sample
        self._x_far = 0.0  # [m] in T0: the object's furthest position along s

    def _brisk(self, U: float) -> float:
        """How brisk a pace U [m/s] is: 0 up to half of `brisk_pace`, 1 from it on (0 without)."""
        b = self.cfg.brisk_pace
        return 0.0 if b is None else min(max(2.0 * U / b - 1.0, 0.0), 1.0)

    def _braking(self, u: float, U: float, cruise: bool = True) -> bool:
        """Whether u [m/s] is a brake from the pace U [m/s]: below v_brake and below a fraction of
        U, `brake_fraction` or, with a `brisk_pace`, faded to `brake_fraction_brisk` as U nears
        it; out of a cruise (`cruise` False: TV, where U is the object's peak since the start
        and a slow start's dips are no stop) `brake_fraction_brisk` then at any pace."""
        cfg = self.cfg
        if cfg.brisk_pace is None:
            f = cfg.brake_fraction
        elif cruise:
            f = cfg.brake_fraction + self._brisk(U) * (cfg.brake_fraction_brisk - cfg.brake_fraction)
        else:
            f = cfg.brake_fraction_brisk
        return u < min(cfg.v_brake, f * U)

    def _cruise_view(self, v: float, v_stop: float | None) -> float:
        """The view of v [m/s] a brake in V is tested on: `v_stop` at a slow pace, v at a brisk
        one, linear between (`_brisk`); v without a `v_stop`."""
        return v if v_stop is None else v_stop + self._brisk(abs(self.V)) * (v - v_stop)

    def _sampled(self, v: float) -> float:
        return min(max(v, -self.cfg.V_max), self.cfg.V_max)

    def _go(self, dst: FsmState, V: float, v: float, cause: str) -> FsmEvent:
        event = FsmEvent(self.t, self.state, dst, V, v, cause)
        self.state, self.V = dst, V
        self._in_state = 0.0
        self._since_sample = 0.0
        return event

    def step(self, v: float, dt: float, saturated: bool = False, hold: bool = False,
             v_sample: float | None = None, v_slow: float | None = None,
             v_stop: float | None = None, x: float | None = None) -> FsmOutput:
        """Advance by dt [s] with the object velocity v [m/s] along the transport axis.

        `v_sample` [m/s], when given, is the velocity a sample of V takes (TV → V and the
        re-sampling in V) instead of v. `v_slow` [m/s], when given, is a slower view of v: a start
        must show on it (beyond v_reverse while the body settles after a stop), and so must a
        brake in TV and a reversal. `v_stop` [m/s], when given, is the view a brake in V is
        tested on (`planners.FollowerPlanner`: v without the steps' shake). `x` [m], when given, is
        the object's position, for the drift tests of `drift_start`. The other thresholds are
        tested on v."""
        cfg = self.cfg
        v_V = v if v_sample is None else v_sample
        v_S = v if v_slow is None else v_slow
        self.t += dt
        self._in_state += dt
        self._since_sample += dt
        u = self._sign * v
        due = self._in_state + _TIME_EPS >= cfg.T
        self._settle_left -= dt
        drifts = x is not None and cfg.drift_start > 0.0
        x_o = 0.0 if x is None else x
        event = None
        if self.state is FsmState.T0:
            if drifts:
                self._x_far = max(self._x_far, self._sign * x_o)
            # Walked back beyond the rebound's speed, or (at a pace near v_reverse) beyond its reach.
            back = u < -cfg.v_reverse or (drifts and self._sign * x_o < self._x_far - cfg.drift_start)
            if due:
                event = self._go(FsmState.ZERO, 0.0, v, "timeout")
                self._settle_left = cfg.settle_time
            elif not hold and back and self._sign * v_S < -cfg.v_start:
                event = self._go(FsmState.ZERO, 0.0, v, "reversal")
                self._reversed = True
        elif hold:
            pass
        elif self.state is FsmState.ZERO:
            # Right after a reversal the start the other way is already seen; while the body
            # settles after a stop, its own shake is tested on the slower view.
            # Otherwise the slow view must confirm the start: a push that comes back is none.
            settling = self._settle_left > _TIME_EPS
            v_test, v_thr = (v_S, cfg.v_reverse) if settling else (v, cfg.v_start)
            sustained = settling or math.copysign(1.0, v) * v_S > cfg.v_start
            if self._reversed and -self._sign * v > cfg.v_start:
                v_test, v_thr, sustained = v, cfg.v_start, True
            if abs(v_test) > v_thr and sustained:
                self._sign = math.copysign(1.0, v_test)
                self._u_peak = abs(v)
                self._reversed = False
                self._settle_left = 0.0
                event = self._go(FsmState.TV, self._sign * cfg.V_default, v, "start")
        elif saturated:
            pass
        elif self.state is FsmState.TV:
            self._u_peak = max(self._u_peak, u)
            if self._braking(u, self._u_peak, False) and self._braking(self._sign * v_S, self._u_peak, False):
                event = self._go(FsmState.T0, 0.0, v, "brake")
                self._x_far = self._sign * x_o
            elif due:
                event = self._go(FsmState.V, self._sampled(v_V), v, "sampled")
                self._first_cvp = True
        elif self._braking(self._sign * self._cruise_view(v, v_stop), abs(self.V), not self._first_cvp):
            event = self._go(FsmState.T0, 0.0, v, "brake")
            self._x_far = self._sign * x_o
        elif self._since_sample + _TIME_EPS >= cfg.T:
            self.V = self._sampled(v_V)
            self._since_sample = 0.0
            self._first_cvp = False
        return FsmOutput(self.state, self.V, () if event is None else (event,))
