"""Analysis of one run, on plain arrays: onsets of the leader's motion, the FSM's detections and
their delays, the four-CVP trapezoidal fit of Section II-D, force and work statistics.

Pure functions of numpy arrays (no I/O); `tools.report` loads a recording into them. Times are
simulation seconds, positions metres along the transport axis, velocities m/s, forces newtons.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.integrate import trapezoid as integrate
from scipy.optimize import least_squares

# A leader's motion starts (or reverses, or ends) when its velocity departs by this much from what
# it was: 0.02 m/s is 10-13% of the 0.15-0.2 m/s a walking Talos follows, well above the numerical
# noise of a finite-differenced smoothed target and below the FSM's 0.05 m/s start threshold.
V_ONSET = 0.02  # [m/s]


def velocity(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """dx/dt by central differences (one-sided at the ends)."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if t.size < 2:
        return np.zeros_like(x)
    return np.gradient(x, t)


# -- onsets and detections -------------------------------------------------------------------


@dataclass(frozen=True)
class Events:
    """Times [s] of a motion's start, move-back and stop (None when absent)."""

    start: float | None = None
    move_back: float | None = None
    stop: float | None = None


def leader_onsets(t: np.ndarray, v: np.ndarray, v_thr: float = V_ONSET) -> Events:
    """The leader's start, move-back and stop from its velocity v(t).

    - start: the first time |v| exceeds v_thr; its sign s is the forward direction;
    - move-back: the first later time s·v falls below -v_thr (the backward motion begins);
    - stop: the leader begins to brake at the end of its last motion: the first sample after the
      last time the speed is within v_thr of that motion's peak speed U (so a dip during the
      cruise does not count) and |v| < U - v_thr.
    """
    t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
    moving = np.flatnonzero(np.abs(v) > v_thr)
    if moving.size == 0:
        return Events()
    i0 = int(moving[0])
    s = math.copysign(1.0, v[i0])
    back = np.flatnonzero((s * v < -v_thr) & (np.arange(v.size) > i0))
    i_back = int(back[0]) if back.size else None
    i_last = i_back if i_back is not None else i0
    speed = np.abs(v[i_last:])
    U = float(speed.max())
    near_peak = np.flatnonzero(speed >= U - v_thr)
    after = i_last + int(near_peak[-1]) + 1
    stop = float(t[after]) if after < t.size and U > 2 * v_thr else None
    return Events(float(t[i0]), float(t[i_back]) if i_back is not None else None, stop)


@dataclass(frozen=True)
class Switch:
    """One FSM transition at time t [s], with the V [m/s] planned just after it."""

    t: float
    src: str
    dst: str
    V: float


def fsm_switches(t: np.ndarray, fsm: list[str] | np.ndarray, V: np.ndarray) -> list[Switch]:
    """The transitions of an FSM state sequence sampled at times t."""
    out = []
    for i in range(1, len(fsm)):
        if fsm[i] != fsm[i - 1]:
            out.append(Switch(float(t[i]), str(fsm[i - 1]), str(fsm[i]), float(V[i])))
    return out


def fsm_detections(switches: list[Switch]) -> Events:
    """When the FSM detected the start (first 0 → TV), the move-back (first later 0 → TV planning
    the opposite direction) and the stop (first braking, → T0, after the move-back; after the
    start when there is no move-back)."""
    starts = [s for s in switches if s.src == "0" and s.dst == "TV" and s.V != 0.0]
    if not starts:
        return Events()
    first = starts[0]
    back = next((s for s in starts if s.t > first.t and math.copysign(1, s.V) != math.copysign(1, first.V)),
                None)
    after = back if back is not None else first
    stop = next((s for s in switches if s.t > after.t and s.dst == "T0"), None)
    return Events(first.t, back.t if back else None, stop.t if stop else None)


MOVING = ("TV", "V")  # the FSM states of a motion under way
PLANE_AXES = ("x", "y")  # the translational axes of the planar follower's FSMs


def plane_detections(t: np.ndarray, plane_fsm: list[dict[str, str]]) -> Events:
    """When the planar follower detected the start and the stop of its partner's motion on the
    ground plane, from each tick's FSM state per axis (`plane_fsm[i]["x"]`, `["y"]`): the start
    is the first tick on which an axis's FSM is in motion (TV or V), the stop the last tick on
    which the last axis in motion left it (its brake, → T0). A planar leader starts and stops
    (its speed on the plane is never negative), so there is no move-back; a leader who turns a
    corner hands the motion from one axis to the other, which is no stop. The grasp's yaw FSM
    is left out: a turn of the grasp alone is not a motion of the object. An axis still in motion
    on the last tick has not seen the stop (None): an earlier brake, after which an axis started
    again, is none (it gave delays of -30 s and -69 s after circles whose FSMs were still
    moving at the end of the run)."""
    t = np.asarray(t, dtype=float)
    moving = np.array([any(f.get(a) in MOVING for a in PLANE_AXES) for f in plane_fsm], dtype=bool)
    if not moving.any():
        return Events()
    start = int(np.argmax(moving))
    drops = np.flatnonzero(moving[:-1] & ~moving[1:]) + 1
    stop = float(t[drops[-1]]) if drops.size and not moving[-1] else None
    return Events(float(t[start]), None, stop)


def delays(onsets: Events, detections: Events) -> dict[str, float | None]:
    """Detection delay [s] of each event: FSM detection minus the leader's onset."""
    out: dict[str, float | None] = {}
    for name in ("start", "move_back", "stop"):
        a, b = getattr(onsets, name), getattr(detections, name)
        out[name] = None if a is None or b is None else b - a
    return out


# -- the four-CVP trapezoid (Section II-D) ------------------------------------------------------


def four_cvp(t: np.ndarray, V1: float, V2: float, times: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Four CVPs, zero, V1, V2, zero, joined by linear transitions at switch times t1..t6."""
    knots = np.maximum.accumulate(np.asarray(times, dtype=float))
    return np.interp(np.asarray(t, dtype=float), knots, [0.0, V1, V1, V2, V2, 0.0], left=0.0, right=0.0)


@dataclass(frozen=True)
class TrapezoidFit:
    """Least-squares four-CVP fit: 2 velocities, 6 switch times, and the fit's quality."""

    V1: float  # [m/s] forward CVP
    V2: float  # [m/s] backward CVP
    times: tuple[float, ...]  # [s] t1..t6
    r: float  # correlation coefficient between the data and the fit
    rmse: float  # [m/s]

    def __call__(self, t: np.ndarray) -> np.ndarray:
        return four_cvp(t, self.V1, self.V2, self.times)

    def as_dict(self) -> dict:
        return asdict(self)


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson's correlation coefficient (nan when either is constant)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    da, db = a - a.mean(), b - b.mean()
    den = math.sqrt(float(np.dot(da, da)) * float(np.dot(db, db)))
    return float(np.clip(np.dot(da, db) / den, -1.0, 1.0)) if den > 0 else float("nan")


def _initial_guesses(t: np.ndarray, v: np.ndarray) -> list[np.ndarray]:
    """Starting points from half-level crossings of the two CVPs, for several ramp widths."""
    V1 = float(np.percentile(v, 98)) if v.max() > 0 else 0.0
    V2 = float(np.percentile(v, 2)) if v.min() < 0 else 0.0
    span = float(t[-1] - t[0])

    def first(mask: np.ndarray, after: float) -> float | None:
        idx = np.flatnonzero(mask & (t > after))
        return float(t[idx[0]]) if idx.size else None

    a = first(v > V1 / 2, t[0] - 1) if V1 > 0 else None
    a = t[0] + span / 4 if a is None else a
    b = first(v < V1 / 2, a)
    b = a + span / 4 if b is None else b
    c = first(v < V2 / 2, b) if V2 < 0 else None
    c = b + span / 8 if c is None else c
    later = np.flatnonzero((v < V2 / 2) & (t > c)) if V2 < 0 else np.array([], dtype=int)
    d = float(t[later[-1]]) if later.size else c + span / 8
    guesses = []
    for w in (0.1, 0.25, 0.5, 1.0):
        times = np.array([a - w, a + w, b - w, c + w, d - w, d + w])
        times = np.maximum.accumulate(times)
        guesses.append(np.concatenate(([V1, V2, times[0]], np.maximum(np.diff(times), 1e-3))))
    return guesses


def fit_trapezoid(t: np.ndarray, v: np.ndarray, max_samples: int = 2000) -> TrapezoidFit:
    """Fit four CVPs to the velocity v(t) by least squares (scipy), from several starts.

    Parameters are V1, V2, t1 and the five gaps t(i+1) - t(i) >= 0, so the switch times stay
    ordered; the best of the starts (`_initial_guesses`) is kept. Longer series are fitted on
    means over bins of samples; r and rmse are those of the fit on every sample.
    """
    t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
    if t.size < 8:
        raise ValueError(f"a four-CVP fit needs at least 8 samples, got {t.size}")
    full_t, full_v = t, v
    if t.size > max_samples:  # bin means: a 6-knot trapezoid needs no more, and the fit stays fast
        n = t.size // max_samples + 1
        m = t.size // n * n
        t, v = t[:m].reshape(-1, n).mean(axis=1), v[:m].reshape(-1, n).mean(axis=1)
    span = float(t[-1] - t[0])
    lo = np.array([-np.inf, -np.inf, t[0] - span] + [0.0] * 5)
    hi = np.array([np.inf, np.inf, t[-1]] + [span] * 5)

    def model(p: np.ndarray) -> np.ndarray:
        return four_cvp(t, p[0], p[1], p[2] + np.concatenate(([0.0], np.cumsum(p[3:]))))

    best = None
    for p0 in _initial_guesses(t, v):
        p0 = np.clip(p0, lo, hi)
        sol = least_squares(lambda p: model(p) - v, p0, bounds=(lo, hi), x_scale="jac",
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=600)
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    p = best.x
    times = tuple(float(x) for x in p[2] + np.concatenate(([0.0], np.cumsum(p[3:]))))
    fitted = four_cvp(full_t, p[0], p[1], times)
    rmse = float(np.sqrt(np.mean((fitted - full_v) ** 2)))
    return TrapezoidFit(float(p[0]), float(p[1]), times, correlation(full_v, fitted), rmse)


# -- forces, gaps, tracking ---------------------------------------------------------------------


def window(t: np.ndarray, t0: float | None, t1: float | None) -> np.ndarray:
    """Boolean mask of t0 <= t <= t1 (an open end when None)."""
    t = np.asarray(t, dtype=float)
    m = np.ones(t.shape, dtype=bool)
    if t0 is not None:
        m &= t >= t0
    if t1 is not None:
        m &= t <= t1
    return m


def level(t: np.ndarray, y: np.ndarray, t0: float | None, t1: float | None) -> float | None:
    """The median of y over [t0, t1] (None when no sample falls in it)."""
    m = window(t, t0, t1)
    return float(np.median(np.asarray(y)[m])) if m.any() else None


@dataclass(frozen=True)
class ForceStats:
    """A force's RMS and peak |F| [N], and the work ∫ F·v dt [J] it did on a body moving at v."""

    rms: float
    peak: float
    work: float
    duration: float  # [s] of the window

    def as_dict(self) -> dict:
        return asdict(self)


def force_stats(t: np.ndarray, F: np.ndarray, v: np.ndarray, t0: float | None = None,
                t1: float | None = None) -> ForceStats:
    """RMS (time-weighted), peak and work of the force F on a body at velocity v over [t0, t1].

    F and v are along one axis (shape (N,)) or vectors (shape (N, k)): then RMS and peak are of |F|
    and the work is the integral of the dot product F·v.
    """
    m = window(t, t0, t1)
    t, F, v = np.asarray(t, dtype=float)[m], np.asarray(F, dtype=float)[m], np.asarray(v, dtype=float)[m]
    if t.size < 2:
        return ForceStats(float("nan"), float("nan"), float("nan"), 0.0)
    duration = float(t[-1] - t[0])
    size, power = (np.abs(F), F * v) if F.ndim == 1 else (np.linalg.norm(F, axis=1), (F * v).sum(axis=1))
    rms = math.sqrt(float(integrate(size**2, t)) / duration) if duration > 0 else float(size[0])
    return ForceStats(rms, float(np.max(size)), float(integrate(power, t)), duration)


@dataclass(frozen=True)
class Spread:
    """Median and largest |value| of a signal over a selection, with the sample count."""

    median: float | None
    max: float | None
    n: int


def spread(values: np.ndarray, mask: np.ndarray | None = None) -> Spread:
    a = np.abs(np.asarray(values, dtype=float))
    if mask is not None:
        a = a[np.asarray(mask, dtype=bool)]
    if a.size == 0:
        return Spread(None, None, 0)
    return Spread(float(np.median(a)), float(a.max()), int(a.size))


def missing_ticks(ticks: np.ndarray) -> int:
    """How many ticks are absent between the first and last of an increasing tick sequence."""
    ticks = np.unique(np.asarray(ticks, dtype=np.int64))
    if ticks.size < 2:
        return 0
    return int(ticks[-1] - ticks[0] + 1 - ticks.size)
