"""The safety stop of the carrying controller, pure: a latch with causes, and the planner it puts
in charge while it is engaged.

One path for every stop. The operator's emergency stop (`controller/estop`, `cocarry estop`, the
UI's button) and the protective stops latch the same way and act the same way (`control.carry`):
the walker is commanded zero velocity, so it finishes the step it is in and stands on both feet
whatever the forces, and the hands become pure dampers along the transport axis (x_0 = x in
eq. (1): F = -b ẋ; across the axis and in height they keep holding the beam). In IEC 60204-1's
terms this is a category 2 stop, a controlled stop with power kept: a biped without power falls.

Causes (`protocol.vocabulary.StopCause`) and when each engages, checked every tick:

=============  ==========================================================================
cause          engages when
=============  ==========================================================================
operator       `SafetyLatch.engage()` (at once)
fallen         the simulator reports the robot fallen (at once)
force          the partner's force on the robot's hands stays above `F_limit` longer than
               `t_limit`
beam_speed     the beam's speed stays above `v_beam_limit` longer than `t_limit`
=============  ==========================================================================

The partner's force is what the wrists measure beyond holding the robot's share m of the beam's
weight, |F_meas - m·g·e_z| (`partner_force`): with the beam quasi-static it is the force the
robot and the partner exchange through it. A cause stays latched until `release()`, which clears
the operator's cause and every protective cause whose condition is gone at the last tick; a
condition still present keeps its cause (a robot still lying on the floor stays stopped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cfg import check, num
from control.config import ControllerCfg
from control.planners import PlannerObs, PlanOutput
from protocol.vocabulary import Mode, StopCause

# The held time sums dt's; this absorbs the rounding of, e.g., 40 × 0.005 against 0.2 s.
_TIME_EPS = 1e-9  # [s]


@dataclass(frozen=True)
class SafetyCfg:
    """The limits of the protective stops, with their sources.

    F_limit: ISO/TS 15066:2016, Annex A (Table A.2) gives 140 N as the maximum permissible
    quasi-static contact force for the hands and fingers (transient contact may reach twice it);
    the partner's hand on the beam is the body region in contact. t_limit: the time the force (or
    the speed) must stay above its limit, 0.2 s: a step's impact and a brief tug pass (transient
    contact), a sustained pull or push does not; the figure is the project's choice, not the
    standard's. v_beam_limit: 1.6 m/s, the walking speed of a person that ISO 13855 assumes
    (K = 1600 mm/s), which ISO/TS 15066's speed and separation monitoring also uses for the
    person: a beam moving faster than a person walks is not being carried at walking pace (it
    falls, or is thrown). ISO 10218-1's 250 mm/s is the speed limit of manual reduced-speed
    operation, not a collaborative limit; the follower carries at up to 0.4 m/s, above it.
    """

    F_limit: float = num(140.0, gt=0.0, le=2000.0, unit="N", live=True)
    t_limit: float = num(0.2, ge=0.0, le=10.0, unit="s", live=True)
    v_beam_limit: float = num(1.6, gt=0.0, le=20.0, unit="m/s", live=True)

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class SafetyInput:
    """What the latch sees each tick."""

    fallen: bool  # the robot is down
    F_partner: float  # [N] the partner's force on the hands (`partner_force`); 0 while unknown
    v_beam: float  # [m/s] the beam's speed


@dataclass(frozen=True)
class Trip:
    """A cause that engaged this tick, and why in words a person understands."""

    cause: StopCause
    reason: str


@dataclass(frozen=True)
class StopState:
    """The latch after a tick (or a request)."""

    engaged: bool
    causes: tuple[StopCause, ...]  # every cause latched, in the order they engaged
    trips: tuple[Trip, ...] = ()  # the causes that engaged this tick


def partner_force(F_meas_world, m: float | None, g: float) -> float:
    """|F_meas - m·g·e_z| [N]: the wrists' force beyond holding the robot's share m [kg] of the
    weight; 0 while m is not known yet (the admittance is still estimating it)."""
    if m is None:
        return 0.0
    fx, fy, fz = (float(v) for v in F_meas_world)
    return math.sqrt(fx * fx + fy * fy + (fz - m * g) ** 2)


class SafetyLatch:
    """The stop latch: causes engage (the operator's at once, the protective ones from
    `step`'s input) and stay until `release`."""

    def __init__(self, cfg: SafetyCfg) -> None:
        self.cfg = cfg
        self._causes: list[StopCause] = []
        self._over: dict[StopCause, float] = {}  # [s] how long each timed condition has held
        self._last = SafetyInput(False, 0.0, 0.0)

    @property
    def state(self) -> StopState:
        return StopState(bool(self._causes), tuple(self._causes))

    def engage(self, cause: StopCause = StopCause.OPERATOR) -> StopState:
        """Latch `cause` (the operator's e-stop by default) from now on."""
        if cause not in self._causes:
            self._causes.append(cause)
        return self.state

    def release(self) -> StopState:
        """Clear the operator's cause and every protective cause whose condition is gone."""
        present = self._present(self._last)
        self._causes = [c for c in self._causes if c in present]
        return self.state

    def step(self, inp: SafetyInput, dt: float) -> StopState:
        """Check the protective conditions over one tick of dt [s]; returns the latch after it."""
        cfg = self.cfg
        self._last = inp
        trips: list[Trip] = []
        if inp.fallen and StopCause.FALLEN not in self._causes:
            trips.append(Trip(StopCause.FALLEN, "protective stop: the robot has fallen"))
        timed = (
            (StopCause.FORCE, inp.F_partner, cfg.F_limit, "N", "the partner's force"),
            (StopCause.BEAM_SPEED, inp.v_beam, cfg.v_beam_limit, "m/s", "the beam's speed"),
        )
        for cause, value, limit, unit, what in timed:
            if not value > limit:
                self._over.pop(cause, None)
                continue
            held = self._over[cause] = self._over.get(cause, 0.0) + dt
            if held > cfg.t_limit + _TIME_EPS and cause not in self._causes:
                trips.append(Trip(cause, f"protective stop: {what} {value:.0f} {unit} stayed above "
                                         f"{limit:g} {unit} for more than {cfg.t_limit:g} s"))
        for trip in trips:
            self._causes.append(trip.cause)
        return StopState(bool(self._causes), tuple(self._causes), tuple(trips))

    def _present(self, inp: SafetyInput) -> set[StopCause]:
        """The protective causes whose condition holds at `inp`."""
        out = set()
        if inp.fallen:
            out.add(StopCause.FALLEN)
        if inp.F_partner > self.cfg.F_limit:
            out.add(StopCause.FORCE)
        if inp.v_beam > self.cfg.v_beam_limit:
            out.add(StopCause.BEAM_SPEED)
        return out


class StopPlanner:
    """The planner of a stopped robot: x_0 = x (eq. (1) leaves F = -b ẋ) and x_d = x, V = 0.

    Unlike `planners.PassivePlanner`, x_d does not keep the previous plan's offset from the
    hands: the plan that takes over at the release starts from where the hands are, so following
    resumes from where the robot stands.
    """

    mode = Mode.PASSIVE

    def reset(self, x_d: float, v_d: float = 0.0, a_d: float = 0.0) -> None:
        """Nothing to keep: every step starts from the hands."""

    def set_cfg(self, cfg: ControllerCfg) -> None:
        """No settings."""

    def step(self, obs: PlannerObs, dt: float) -> PlanOutput:
        return PlanOutput(obs.x, 0.0, 0.0, obs.x, 0.0, x_0=obs.x)
