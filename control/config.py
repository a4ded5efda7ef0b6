"""Settings of the pure control core (admittance, primitives, follower FSM, leader).

Every field declares its range, unit and whether it may change while running (`cfg`) next to its
default; the same declaration validates a directly built cfg and the updates of `apply_updates`.
Every field here may change while running: `AdmittanceController.set_cfg` hands a new cfg to the
running law and planner.

Update names are dotted, ``<section>.<field>`` (``admittance.k_xy``, ``follower.T``). A bare field
name (``k_xy``) is accepted when exactly one section has it; ``T`` is in both ``primitive`` and
``follower`` and must be dotted.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from cfg import CfgError, apply, check, choice, integer, num, read

INTERPOLATORS = ("critically_damped", "min_jerk")


@dataclass(frozen=True)
class AdmittanceCfg:
    """Gains of eq. (1) per world axis and the start-up estimation of the robot's mass share m."""

    k_xy: float = num(40.0, gt=0.0, unit="N/m", live=True)  # stiffness k on world x and y (paper, V-A)
    b_xy: float = num(85.0, gt=0.0, unit="N·s/m", live=True)  # damping b on world x and y
    k_z: float = num(250.0, gt=0.0, unit="N/m", live=True)  # stiffness k on world z
    b_z: float = num(200.0, gt=0.0, unit="N·s/m", live=True)  # damping b on world z
    # Yaw about the vertical (the planar law, `control.planar`): the partner's lateral force F at
    # `yaw_arm` from the grasp is a moment F·yaw_arm, and yaw moves their hand sideways by
    # yaw_arm·ψ, so k_xy·yaw_arm² and b_xy·yaw_arm² (1.8 m: 130, 275) feel to them like x and y;
    # the inertia is m·yaw_arm² (m the robot's share of the object).
    k_yaw: float = num(130.0, gt=0.0, unit="N·m/rad", live=True)
    b_yaw: float = num(275.0, gt=0.0, unit="N·m·s/rad", live=True)
    yaw_arm: float = num(1.8, gt=0.0, le=10.0, unit="m", live=True)  # grasp to the partner's hand
    # m is the mean vertical force over the first `mass_samples` samples (hands held still) / g;
    # 0 skips the estimation and uses m_default.
    mass_samples: int = integer(50, ge=0, le=100_000, unit="samples", live=True)
    m_default: float = num(5.0, gt=0.0, unit="kg", live=True)
    m_min: float = num(0.5, gt=0.0, unit="kg", live=True)  # floor of the estimate (no object held)
    # The inertia the hands render in eqs. (2)-(3) is this times the robot's estimated share m of
    # the object (the paper renders m itself: 1). Along the transport axis the hands accelerate
    # the whole beam, twice the share, the partner's hand being compliant, and the wrist force
    # that measures it acts on targets a command's latency late: rendering less inertia than the
    # hands carry gives the force loop a gain above 1 where that delay turns its phase, and it
    # rings. In process with commands applied L ticks late (paper task, 5 ms ticks): at 1 the
    # leader's peak goes from 12 N to 48-62 N at 15-30 ms and the robot falls at 40 ms (the
    # passive follower at 30 ms); at 2 it falls at 40 ms; at 3 it follows to 40 ms at 12-15 N.
    # The weight term (m·g) and the telemetry's m stay the share.
    inertia_factor: float = num(3.0, ge=1.0, le=20.0, unit="-", live=True)
    g: float = num(9.81, gt=0.0, unit="m/s²", live=True)  # gravity
    # Hands held at a reach limit leave it only once the velocity they would take free of it
    # (`law`: eq. (2) without inertia) points inside, relative to the moving limit, by more than
    # this; the stepping body shakes that velocity by about ±0.1 m/s (±8 N through b = 85 N·s/m),
    # and a zero release would let the saturation toggle at tick rate.
    v_release: float = num(0.1, ge=0.0, le=1.0, unit="m/s", live=True)

    def __post_init__(self) -> None:
        check(self)
        if self.m_default < self.m_min:
            raise CfgError("m_default", self.m_default, f"must be >= m_min={self.m_min!r}")


@dataclass(frozen=True)
class PrimitiveCfg:
    """Interpolation of motion primitives (Section IV-A) and limits of a CVP sequence."""

    T: float = num(1.0, gt=0.0, le=60.0, unit="s", live=True)  # transition time when a primitive gives none
    interpolator: str = choice("critically_damped", INTERPOLATORS, live=True)  # eq. (9) or minimum jerk
    # eq. (9): omega0 is chosen so that the step response reaches this fraction of the step at T
    settle_fraction: float = num(0.99, gt=0.0, le=0.999999, unit="-", live=True)
    V_max: float = num(1.0, gt=0.0, le=5.0, unit="m/s", live=True)  # largest |V| in a CVP sequence
    T_max: float = num(60.0, gt=0.0, le=3600.0, unit="s", live=True)  # longest primitive of a CVP sequence
    max_primitives: int = integer(256, ge=1, le=100_000, unit="primitives", live=True)  # longest CVP sequence

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class FollowerCfg:
    """The four-state FSM of Section IV-B and its velocity thresholds (IV-C).

    Speeds are along the current motion direction s = sign(V) (u = s·v), so one set of thresholds
    serves both signs of motion. Braking is detected when u < min(v_brake, brake_fraction·U), U
    being |V| in state V and the peak u since entering TV in state TV: a slow-down to a speed that
    is still above v_brake (or above brake_fraction of the planned speed) is not a stop.
    With v_filter_tau > 0 the FSM sees v low-passed (`planners.FollowerPlanner`).
    """

    T: float = num(1.0, gt=0.0, le=60.0, unit="s", live=True)  # primitive duration T of the FSM
    V_default: float = num(0.2, gt=0.0, le=2.0, unit="m/s", live=True)  # velocity planned on a start (IV-B)
    # Largest |V| a sample may plan [m/s]: the partner's speed the robot can match. The default is
    # the human dyad's 0.6 m/s (IV-B); a walking robot's is its walking speed cap.
    V_max: float = num(0.6, gt=0.0, le=2.0, unit="m/s", live=True)
    v_start: float = num(0.05, gt=0.0, le=1.0, unit="m/s", live=True)  # |v| above this in state 0 is a start
    # In T0, u below -v_reverse is a reversal (`fsm`): at least v_start, a start the other way.
    # Twice v_start, so that the object's rebound when the stopping body pushes it back is not
    # taken for the partner reversing, while a partner who walks back still ends T0 early.
    v_reverse: float = num(0.1, gt=0.0, le=1.0, unit="m/s", live=True)
    v_brake: float = num(0.06, gt=0.0, le=1.0, unit="m/s", live=True)  # absolute braking threshold on u
    brake_fraction: float = num(0.5, gt=0.0, le=1.0, unit="-", live=True)  # relative braking threshold
    # A brisk pace [m/s] (None: one brake test at every pace, the paper's): in V, from half of
    # it to it, the relative threshold goes linearly in U from `brake_fraction` to
    # `brake_fraction_brisk` and the brake from the notch's view of v (`v_notch_q`) to v; in TV
    # it is `brake_fraction_brisk` at any pace.
    brisk_pace: float | None = num(None, gt=0.0, le=2.0, unit="m/s", live=True)
    brake_fraction_brisk: float = num(0.5, gt=0.0, le=1.0, unit="-", live=True)
    # Time constant of a first-order low-pass on the v the FSM sees [s]; 0 is the paper's raw v.
    # Stepping shakes the object velocity (the paper's Fig. 6 oscillations): one noisy sample of v
    # would become V for a whole T.
    v_filter_tau: float = num(0.0, ge=0.0, le=5.0, unit="s", live=True)
    # Quality factor of a notch at the walker's step frequency on that view of v, before the
    # low-pass (`filters.StepNotch`; 0: none, the paper's). The steps shake v at that frequency
    # by about ±0.03 m/s, which moves the instant a braking partner's v crosses a threshold
    # with the gait's phase at their stop; a narrow notch (Q 2 delays slow motion by about
    # 1/(2π f0 Q), 0.04 s at 2 Hz) takes that away where a low-pass would delay everything.
    v_notch_q: float = num(0.0, ge=0.0, le=10.0, unit="-", live=True)
    # Time constant of a second, slower low-pass of v [s]; 0 is v itself. A start must show on it
    # beyond v_start (a push that comes back, e.g. a third person's hit, does not), for
    # settle_time after a stop (T0 → 0 on timeout) beyond v_reverse (the body that walks its last
    # steps pushes the object by up to ±0.1 m/s); a brake in TV and a reversal must show on it.
    v_slow_tau: float = num(0.0, ge=0.0, le=5.0, unit="s", live=True)
    settle_time: float = num(1.0, ge=0.0, le=60.0, unit="s", live=True)  # after a stop, see v_slow_tau
    # A drift of the object [m] back from its furthest point that is a reversal in T0 where its
    # speed alone is not (0: none, the paper's). A partner who walks back at about v_reverse
    # (0.1 m/s) does not pass the reversal's speed test, and then waits out T and settle_time
    # while the spring k(x_0 - x) holds them back. The body's own rebound at a stop moves the
    # object by up to about 0.03 m. (As a start from rest too, for a partner slower than
    # v_start, it started the follower early in the min-jerk profile but, after the corner of
    # `profiles.corner`, a turning body's grasp drifting along x restarted it against a partner
    # who stood: not used.)
    drift_start: float = num(0.0, ge=0.0, le=1.0, unit="m", live=True)
    # In T0, x_d's rest point (where the braking plan comes to rest) eases onto the object with this
    # time constant [s]; 0 leaves it where the plan would stop (the paper's). The brake is seen once
    # the object has slowed, while the plan still runs at V: braking from there, the plan would
    # stop 0.3·V·T past a partner who already stands, and they would hold k·(x_d - x) against it.
    brake_tau: float = num(0.0, ge=0.0, le=60.0, unit="s", live=True)

    def __post_init__(self) -> None:
        check(self)
        if self.V_default <= self.v_start:
            raise CfgError("V_default", self.V_default, f"must be > v_start={self.v_start!r}")
        if self.v_reverse < self.v_start:
            raise CfgError("v_reverse", self.v_reverse, f"must be >= v_start={self.v_start!r}")
        if self.V_max < self.V_default:
            raise CfgError("V_max", self.V_max, f"must be >= V_default={self.V_default!r}")


@dataclass(frozen=True)
class LeaderCfg:
    """Leader planner: slow down when the partner resists the motion, hold when they resist hard.

    The resisting force is the force the robot applies on the beam along the planned motion; the
    sequence's speed is scaled by 1 below F_resist, 0 above F_stop, linearly in between. F_resist
    should stay well above the inertial force m·a_d of the robot's share of the object.
    """

    F_resist: float = num(15.0, ge=0.0, unit="N", live=True)  # resisting force where slowing starts
    F_stop: float = num(30.0, gt=0.0, unit="N", live=True)  # resisting force that holds the motion

    def __post_init__(self) -> None:
        check(self)
        if self.F_stop <= self.F_resist:
            raise CfgError("F_stop", self.F_stop, f"must be > F_resist={self.F_resist!r}")


@dataclass(frozen=True)
class ControllerCfg:
    """Settings of the whole control core, built once at start-up and passed down (the walking
    settings join them in `carry.CarryCfg`)."""

    admittance: AdmittanceCfg = field(default_factory=AdmittanceCfg)
    primitive: PrimitiveCfg = field(default_factory=PrimitiveCfg)
    follower: FollowerCfg = field(default_factory=FollowerCfg)
    leader: LeaderCfg = field(default_factory=LeaderCfg)

    def __post_init__(self) -> None:
        check(self)


def apply_updates(cfg: ControllerCfg, updates: Mapping[str, object]) -> ControllerCfg:
    """A copy of `cfg` with `updates` ({name: value}, values typed or as text) applied, all or
    none; `cfg` itself is left untouched. A bad update raises ValueError whose message starts with
    the dotted parameter name and says why (unknown or ambiguous name, not a number, out of range
    with the field's range and unit, or a constraint between two fields of a section)."""
    return apply(cfg, read(cfg, updates), startup=False)
