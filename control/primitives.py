"""Motion primitives of Section IV-A along the transport axis: interpolation and CVP sequences.

Two primitive classes: "stay at velocity V during T seconds" and "change to velocity V in T
seconds". The `Interpolator` turns the current target V into a smooth desired motion
(x_d, v_d, a_d), and integrates X, the paper's "motion primitives" trajectory (X' = V, Fig. 5).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache

from control.config import PrimitiveCfg
from protocol.vocabulary import PrimitiveKind, values


@lru_cache(maxsize=64)
def omega0_from_T(T: float, settle_fraction: float = 0.99) -> float:
    """ω0 [rad/s] of eq. (9) whose step response 1 - (1 + ω0 t) e^{-ω0 t} reaches `settle_fraction`
    of the step at t = T.

    Solves (1 + u) e^{-u} = 1 - settle_fraction for u = ω0 T by Newton's method on
    ln(1 + u) - u - ln(1 - settle_fraction), concave and decreasing for u > 0, from a start on the
    right of the root so the iterates decrease monotonically onto it (u ≈ 6.638 for 99%).
    """
    log_r = math.log(1.0 - settle_fraction)
    u = 1.0 - 2.0 * log_r
    for _ in range(100):
        step = (math.log1p(u) - u - log_r) / (-u / (1.0 + u))
        u -= step
        if abs(step) < 1e-15 * u:
            break
    return u / T


@dataclass(frozen=True)
class _CubicSegment:
    """Minimum-jerk velocity change from (v0, a0) to (V, 0) in T (cubic v_d, see `Interpolator`)."""

    x0: float
    v0: float
    a0: float
    V: float
    T: float

    def at(self, tau: float) -> tuple[float, float, float]:
        """(x_d, v_d, a_d) at time tau [s] after the segment's start."""
        T, v0, a0 = self.T, self.v0, self.a0
        delta = self.V - v0 - a0 * T
        c2 = 3.0 * delta / T**2 + a0 / T
        c3 = -(a0 + 2.0 * delta / T) / T**2
        t = min(tau, T)
        x = self.x0 + v0 * t + a0 * t**2 / 2 + c2 * t**3 / 3 + c3 * t**4 / 4 + self.V * (tau - t)
        if tau >= T:
            return x, self.V, 0.0
        return x, v0 + a0 * t + c2 * t**2 + c3 * t**3, a0 + 2 * c2 * t + 3 * c3 * t**2


class Interpolator:
    """Desired motion (x_d [m], v_d [m/s], a_d [m/s²]) toward the velocity target V.

    ``cfg.interpolator`` selects:

    - "critically_damped": v_d is the step response of eq. (9),
      v̈_d + 2ω0 v̇_d + ω0²(v_d - V) = 0 with ω0 = `omega0_from_T`(T), integrated exactly (any dt);
      x_d, v_d and a_d are continuous when V changes.
    - "min_jerk": the x_d minimising ∫ (d³x_d/dt³)² over the transition, from the current
      (v_d, a_d) to (V, 0) in exactly T with the final position free; the Euler-Lagrange
      equation and that free end make v_d a cubic. x_d, v_d and a_d are continuous when V
      changes; a_d is zero at the end (and at the start when starting from a constant velocity).

    `set_target` may be called at any time (early interruption of a primitive).
    """

    def __init__(self, cfg: PrimitiveCfg, x_d: float = 0.0):
        self.cfg = cfg
        self.reset(x_d)

    def reset(self, x_d: float, v_d: float = 0.0, a_d: float = 0.0) -> None:
        """Restart from (x_d, v_d, a_d) with target V = v_d, transition time cfg.T and X = x_d."""
        self.x_d, self.v_d, self.a_d = float(x_d), float(v_d), float(a_d)
        self.X = self.x_d
        self.V = self.v_d
        self.T = self.cfg.T
        self._start_segment()

    def _start_segment(self) -> None:
        self._segment = _CubicSegment(self.x_d, self.v_d, self.a_d, self.V, self.T)
        self._tau = 0.0

    def set_target(self, V: float, T: float | None = None) -> None:
        """Change to velocity V [m/s] in T [s] (cfg.T when None), starting from the current state.

        A target equal to the current one changes nothing (its transition goes on unchanged).
        """
        if V == self.V:
            return
        self.V = float(V)
        self.T = self.cfg.T if T is None else float(T)
        self._start_segment()

    def shift(self, dx: float) -> None:
        """Move x_d by dx [m], keeping v_d, a_d, X and the transition in progress (anti-windup)."""
        self.x_d += dx
        self._segment = dataclasses.replace(self._segment, x0=self._segment.x0 + dx)

    def step(self, dt: float) -> None:
        """Advance x_d, v_d, a_d and X by dt [s]."""
        self.X += self.V * dt
        if self.cfg.interpolator == "min_jerk":
            self._tau += dt
            self.x_d, self.v_d, self.a_d = self._segment.at(self._tau)
            return
        # Exact solution of eq. (9) over dt: with e = v_d - V, e(t) = (e0 + c t) e^{-ω0 t}.
        w = omega0_from_T(self.T, self.cfg.settle_fraction)
        e0 = self.v_d - self.V
        c = self.a_d + w * e0
        decay = math.exp(-w * dt)
        one_minus_decay = -math.expm1(-w * dt)
        integral_e = e0 * one_minus_decay / w + c * (one_minus_decay - w * dt * decay) / w**2
        self.x_d += self.V * dt + integral_e
        self.v_d = self.V + (e0 + c * dt) * decay
        self.a_d = (self.a_d - w * c * dt) * decay


@dataclass(frozen=True)
class Primitive:
    """One motion primitive: "change" to V [m/s] in T [s], or "stay" at V [m/s] for T [s]."""

    kind: PrimitiveKind
    V: float
    T: float


@dataclass(frozen=True)
class CvpSequence:
    """A sequence of primitives along the transport axis, for the standalone and leader modes.

    `axis` is an optional world direction of transport (any nonzero length; the controller
    normalises it); None means the controller's axis.
    """

    primitives: tuple[Primitive, ...]
    axis: tuple[float, float, float] | None = None

    def validate(self, cfg: PrimitiveCfg) -> CvpSequence:
        """The sequence, its kinds as `PrimitiveKind`, if valid against cfg's limits; else raise
        ValueError saying which field and why."""
        if not self.primitives:
            raise ValueError("primitives: empty sequence")
        if len(self.primitives) > cfg.max_primitives:
            raise ValueError(f"primitives: {len(self.primitives)} primitives, at most {cfg.max_primitives}")
        for i, p in enumerate(self.primitives):
            where = f"primitives[{i}]"
            if p.kind not in values(PrimitiveKind):  # a sequence built from outside data
                raise ValueError(f"{where}.kind={p.kind!r}: must be one of {', '.join(values(PrimitiveKind))}")
            for name, value in (("V", p.V), ("T", p.T)):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    raise ValueError(f"{where}.{name}={value!r}: not a finite number")
            if abs(p.V) > cfg.V_max:
                raise ValueError(f"{where}.V={p.V!r}: out of range, |V| must be <= {cfg.V_max} m/s")
            if not 0.0 < p.T <= cfg.T_max:
                raise ValueError(f"{where}.T={p.T!r}: out of range, must be in (0, {cfg.T_max}] s")
        if self.axis is not None:
            if len(self.axis) != 3 or not all(
                isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in self.axis
            ):
                raise ValueError(f"axis={self.axis!r}: must be 3 finite numbers")
            if math.hypot(*self.axis) < 1e-6:
                raise ValueError(f"axis={self.axis!r}: must have a nonzero length")
        typed = tuple(dataclasses.replace(p, kind=PrimitiveKind(p.kind)) for p in self.primitives)
        return dataclasses.replace(self, primitives=typed)

    @property
    def duration(self) -> float:
        """Total duration [s] of the sequence."""
        return sum(p.T for p in self.primitives)
