"""Settings of the pure control core (admittance, primitives, follower FSM, leader), with units.

Every numeric field declares its admissible range next to its default; the same ranges validate a
directly built cfg (``__post_init__``) and the run-time updates of `apply_updates`, which the
``controller/config`` queryable uses.

Update names are dotted, ``<section>.<field>`` (``admittance.k_xy``, ``follower.T``). A bare field
name (``k_xy``) is accepted when exactly one section has it; ``T`` is in both ``primitive`` and
``follower`` and must be dotted.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

INTERPOLATORS = ("critically_damped", "min_jerk")


def _num(default: float, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False):
    """A numeric field with the closed range [lo, hi] (open at lo when `lo_open`)."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open})


def _choice(default: str, choices: tuple[str, ...]):
    return field(default=default, metadata={"choices": choices})


def parse_number(name: str, value: object, integer: bool = False) -> float | int:
    """`value` (a number or its text) as a finite float, or an int when `integer`.

    Raises ValueError naming `name` and the reason."""
    if isinstance(value, bool):
        raise ValueError(f"{name}={value!r}: not a number")
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r}: not a number") from None
    if not math.isfinite(number):
        raise ValueError(f"{name}={value!r}: not a finite number")
    if integer:
        if number != int(number):
            raise ValueError(f"{name}={value!r}: must be an integer")
        return int(number)
    return number


def _coerce(cfg_cls: type, name: str, value: object) -> object:
    """`value` converted to the type of field `name` of `cfg_cls` and checked against its range.

    Raises ValueError naming `name` and the reason.
    """
    f = {f.name: f for f in dataclasses.fields(cfg_cls)}[name]
    meta = f.metadata
    if "choices" in meta:
        if value not in meta["choices"]:
            raise ValueError(f"{name}={value!r}: must be one of {', '.join(meta['choices'])}")
        return value
    is_int = isinstance(f.default, int) and not isinstance(f.default, bool)
    number = parse_number(name, value, is_int)
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (number <= lo if meta.get("lo_open") else number < lo):
        raise ValueError(f"{name}={value!r}: out of range, must be {'>' if meta['lo_open'] else '>='} {lo}")
    if hi is not None and number > hi:
        raise ValueError(f"{name}={value!r}: out of range, must be <= {hi}")
    return number


def _validate(cfg: object) -> None:
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        if f.metadata:
            _coerce(type(cfg), f.name, getattr(cfg, f.name))


@dataclass(frozen=True)
class AdmittanceCfg:
    """Gains of eq. (1) per world axis and the start-up estimation of the robot's mass share m."""

    k_xy: float = _num(40.0, 0.0, lo_open=True)  # stiffness k on world x and y [N/m] (paper, V-A)
    b_xy: float = _num(85.0, 0.0, lo_open=True)  # damping b on world x and y [N·s/m]
    k_z: float = _num(250.0, 0.0, lo_open=True)  # stiffness k on world z [N/m]
    b_z: float = _num(200.0, 0.0, lo_open=True)  # damping b on world z [N·s/m]
    # m is the mean vertical force over the first `mass_samples` samples (hands held still) / g;
    # 0 skips the estimation and uses m_default.
    mass_samples: int = _num(50, 0, 100_000)  # [samples]
    m_default: float = _num(5.0, 0.0, lo_open=True)  # [kg]
    m_min: float = _num(0.5, 0.0, lo_open=True)  # floor of the estimate (no object held) [kg]
    g: float = _num(9.81, 0.0, lo_open=True)  # gravity [m/s²]

    def __post_init__(self) -> None:
        _validate(self)
        if self.m_default < self.m_min:
            raise ValueError(f"m_default={self.m_default!r}: must be >= m_min={self.m_min!r}")


@dataclass(frozen=True)
class PrimitiveCfg:
    """Interpolation of motion primitives (Section IV-A) and limits of a CVP sequence."""

    T: float = _num(1.0, 0.0, 60.0, lo_open=True)  # transition time when a primitive gives none [s]
    interpolator: str = _choice("critically_damped", INTERPOLATORS)  # eq. (9) or minimum jerk
    # eq. (9): omega0 is chosen so that the step response reaches this fraction of the step at T
    settle_fraction: float = _num(0.99, 0.0, 0.999999, lo_open=True)  # [-]
    V_max: float = _num(1.0, 0.0, 5.0, lo_open=True)  # largest |V| in a CVP sequence [m/s]
    T_max: float = _num(60.0, 0.0, 3600.0, lo_open=True)  # longest primitive of a CVP sequence [s]
    max_primitives: int = _num(256, 1, 100_000)  # longest CVP sequence [primitives]

    def __post_init__(self) -> None:
        _validate(self)


@dataclass(frozen=True)
class FollowerCfg:
    """The four-state FSM of Section IV-B and its velocity thresholds (IV-C).

    Speeds are along the current motion direction s = sign(V) (u = s·v), so one set of thresholds
    serves both signs of motion. Braking is detected when u < min(v_brake, brake_fraction·U), U
    being |V| in state V and the peak u since entering TV in state TV: a slow-down to a speed that
    is still above v_brake (or above brake_fraction of the planned speed) is not a stop.
    With v_filter_tau > 0 the FSM sees v low-passed (`planners.FollowerPlanner`).
    """

    T: float = _num(1.0, 0.0, 60.0, lo_open=True)  # primitive duration T of the FSM [s]
    V_default: float = _num(0.2, 0.0, 2.0, lo_open=True)  # velocity planned on a start [m/s] (IV-B)
    # Largest |V| a sample may plan [m/s]: the partner's speed the robot can match. The default is
    # the human dyad's 0.6 m/s (IV-B); a walking robot's is its walking speed cap.
    V_max: float = _num(0.6, 0.0, 2.0, lo_open=True)
    v_start: float = _num(0.05, 0.0, 1.0, lo_open=True)  # |v| above this in state 0 is a start [m/s]
    v_brake: float = _num(0.06, 0.0, 1.0, lo_open=True)  # absolute braking threshold on u [m/s]
    brake_fraction: float = _num(0.5, 0.0, 1.0, lo_open=True)  # relative braking threshold [-]
    # Time constant of a first-order low-pass on the v the FSM sees [s]; 0 is the paper's raw v.
    # Stepping shakes the object velocity (the paper's Fig. 6 oscillations): one noisy sample of v
    # would become V for a whole T.
    v_filter_tau: float = _num(0.0, 0.0, 5.0)

    def __post_init__(self) -> None:
        _validate(self)
        if self.V_default <= self.v_start:
            raise ValueError(f"V_default={self.V_default!r}: must be > v_start={self.v_start!r}")
        if self.V_max < self.V_default:
            raise ValueError(f"V_max={self.V_max!r}: must be >= V_default={self.V_default!r}")


@dataclass(frozen=True)
class LeaderCfg:
    """Leader planner: slow down when the partner resists the motion, hold when they resist hard.

    The resisting force is the force the robot applies on the beam along the planned motion; the
    sequence's speed is scaled by 1 below F_resist, 0 above F_stop, linearly in between. F_resist
    should stay well above the inertial force m·a_d of the robot's share of the object.
    """

    F_resist: float = _num(15.0, 0.0)  # resisting force where slowing starts [N]
    F_stop: float = _num(30.0, 0.0, lo_open=True)  # resisting force that holds the motion [N]

    def __post_init__(self) -> None:
        _validate(self)
        if self.F_stop <= self.F_resist:
            raise ValueError(f"F_stop={self.F_stop!r}: must be > F_resist={self.F_resist!r}")


@dataclass(frozen=True)
class ControllerCfg:
    """Settings of the whole control core, built once at start-up and passed down."""

    admittance: AdmittanceCfg = field(default_factory=AdmittanceCfg)
    primitive: PrimitiveCfg = field(default_factory=PrimitiveCfg)
    follower: FollowerCfg = field(default_factory=FollowerCfg)
    leader: LeaderCfg = field(default_factory=LeaderCfg)
    # The walking settings (`WalkCfg`, control/walk_config.py) join here as `walk`.


def _sections(cfg: ControllerCfg) -> dict[str, Any]:
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


def _resolve(cfg: ControllerCfg, name: str) -> tuple[str, str]:
    """(section, field) of a dotted or bare parameter name; ValueError when unknown or ambiguous."""
    sections = _sections(cfg)
    if "." in name:
        section, _, fname = name.partition(".")
        if section in sections and fname in {f.name for f in dataclasses.fields(sections[section])}:
            return section, fname
        raise ValueError(f"{name}: unknown parameter")
    owners = [s for s, sub in sections.items() if name in {f.name for f in dataclasses.fields(sub)}]
    if not owners:
        raise ValueError(f"{name}: unknown parameter")
    if len(owners) > 1:
        raise ValueError(f"{name}: ambiguous, use one of {', '.join(f'{s}.{name}' for s in owners)}")
    return owners[0], name


def apply_updates(cfg: ControllerCfg, updates: Mapping[str, object]) -> ControllerCfg:
    """A copy of `cfg` with `updates` ({name: value}) applied; `cfg` itself is left untouched.

    Values may be numbers or their text (query parameters arrive as text). All updates are checked
    before any is applied; the first bad one raises ValueError whose message starts with the dotted
    parameter name and says why (unknown name, ambiguous name, not a number, out of range, or a
    constraint between two fields of a section).
    """
    per_section: dict[str, dict[str, object]] = {}
    for name, value in updates.items():
        section, fname = _resolve(cfg, name)
        sub = getattr(cfg, section)
        try:
            per_section.setdefault(section, {})[fname] = _coerce(type(sub), fname, value)
        except ValueError as e:
            raise ValueError(f"{section}.{e}") from None
    new_sections = {}
    for section, changes in per_section.items():
        try:
            new_sections[section] = dataclasses.replace(getattr(cfg, section), **changes)
        except ValueError as e:
            raise ValueError(f"{section}.{e}") from None
    return dataclasses.replace(cfg, **new_sections)
