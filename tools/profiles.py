"""Scripted leaders: the leader hand's motion as a pure function of time (no I/O but `load_csv`).

A profile gives the offset [m] of the leader's hand target from where the hand starts (sim/model
`leader_handle_pos`), at time t [s] since the profile started, along the transport axis +x unless
said otherwise (world frame: +x is the robot's initial heading, +y its left, +z up). Before t = 0 a
profile is at its first offset, after `duration` at its last.

Built-in profiles along the transport axis (`BUILTIN`; `build_profile` makes these and `PLANAR`):

- `paper`: the paper's task (Section II-A): hold, the beam forward `distance`, straight back to the
  start, hold. The velocity is the four-CVP trapezoid of Section II-D (zero, forwards, backwards,
  zero) with smooth (minimum-jerk) velocity blends, at a speed a walking Talos can follow.
- `trapezoid`: one forward move with a trapezoidal velocity (linear ramps), the human velocity
  V = 0.6 m/s (Section IV-B) scaled by `speed_scale` to what the robot can follow.
- `minjerk`: a minimum-jerk point-to-point move forward, hold, and the same back.
- `hit`: the hand still, then a brief push (Section III-A's "third person punctually hits the
  hand"): a smooth forward-and-back displacement pulse, then still again.

Planar profiles (`PLANAR`) move the hand on the ground plane at constant height along a path whose
tangent is continuous, at a speed along the path that starts and ends at rest with minimum-jerk
blends (as `paper`'s), so the hand's velocity is continuous everywhere:

- `sideways`: a sideways step of `distance` (default 0.5 m) along +y, the robot's left.
- `corner`: an L: `distance` (default 1.5 m, the paper's transport) forward along +x to the corner,
  a 90° turn to the left rounded on `radius` (default 0.5 m), then `distance` along +y.
- `circle`: a full circle of `radius` (default 2 m) at `speed` (default 0.15 m/s), counter-clockwise
  seen from above, back to the start. A partner who walks a circle while leading walks forward, away
  from the robot, and curves off to one side: the hand starts on the circle heading +x, with the
  centre `radius` to its left (+y), the side `corner` turns to.

- `csv:FILE`: rows of `t, x, y, z` (or `t, x, y` at the start height) offsets, linearly
  interpolated.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cfg import check, flag, num

V_HUMAN = 0.6  # [m/s] a human dyad's transport velocity (Section IV-B: "about 0.6 m/s")
MIN_JERK_PEAK = 1.875  # peak velocity of a minimum-jerk move of distance D in time T is 1.875 D / T
BUILTIN = ("paper", "trapezoid", "minjerk", "hit")  # along the transport axis +x
PLANAR = ("sideways", "corner", "circle")  # on the ground plane


@dataclass(frozen=True)
class ArmImpedance:
    """A human-arm endpoint impedance between the leader's hand and the beam handle."""

    stiffness: float  # [N/m]
    damping: float  # [N·s/m]
    note: str


# Human arm endpoint stiffness is a few hundred N/m relaxed (Mussa-Ivaldi, Hogan & Bizzi,
# J. Neurosci. 1985: ~200-700 N/m) and up to ~1000 N/m co-contracting (Burdet et al., Nature 2001);
# endpoint damping ~5-50 N·s/m (Tsuji et al., IEEE SMC 1995). `normal` is the simulator's default
# (sim/config.py LeaderArmCfg). The simulator owns the arm impedance and takes it only at start-up
# (`cocarry sim --leader-stiffness K --leader-damping D`); protocol v1 has no key to change it.
ARM_PRESETS: dict[str, ArmImpedance] = {
    "relaxed": ArmImpedance(200.0, 40.0, "low end of the relaxed range"),
    "normal": ArmImpedance(350.0, 60.0, "middle of the relaxed range; the simulator's default"),
    "stiff": ArmImpedance(800.0, 90.0, "co-contracting arm"),
}


def _blend(u: np.ndarray, smooth: bool) -> tuple[np.ndarray, np.ndarray]:
    """A velocity blend s(u) from 0 to 1 on u in [0, 1] and its integral S(u) = ∫0^u s.

    Linear (s = u) gives a trapezoid; smooth is the minimum-jerk blend 10u³ - 15u⁴ + 6u⁵, whose
    acceleration is continuous. Both satisfy s(u) + s(1 - u) = 1, so S(1) = 1/2.
    """
    if smooth:
        return u**3 * (10 - 15 * u + 6 * u**2), u**4 * (2.5 - 3 * u + u**2)
    return u, u**2 / 2


class _AlongX:
    """A motion along +x only: subclasses give `x(t)`."""

    def x(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def offsets(self, t: np.ndarray) -> np.ndarray:
        """The (x, y, z) offsets [m] at times t [s], shape (len(t), 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((t.size, 3))
        out[:, 0] = self.x(t)
        return out

    def offset(self, t: float) -> tuple[float, float, float]:
        x, y, z = self.offsets(np.array([t]))[0]
        return float(x), float(y), float(z)


@dataclass(frozen=True)
class VelocityKnots(_AlongX):
    """A velocity along +x through knots (t_i, v_i), blended between knots, integrated exactly."""

    name: str
    times: tuple[float, ...]  # [s] non-decreasing, times[0] = 0
    velocities: tuple[float, ...]  # [m/s]
    smooth: bool = False

    @property
    def duration(self) -> float:
        return self.times[-1]

    def x(self, t: np.ndarray) -> np.ndarray:
        """The offset along x [m] at times t [s]."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        ts = np.asarray(self.times)
        vs = np.asarray(self.velocities)
        dt = np.diff(ts)
        # position at each knot: the area of each blended segment is its mean velocity x dt
        x_knots = np.concatenate(([0.0], np.cumsum((vs[:-1] + vs[1:]) / 2 * dt)))
        i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(dt) - 1)
        tau = t - ts[i]
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(dt[i] > 0, tau / np.where(dt[i] > 0, dt[i], 1.0), 0.0)
        _, S = _blend(u, self.smooth)
        return x_knots[i] + vs[i] * tau + (vs[i + 1] - vs[i]) * dt[i] * S


@dataclass(frozen=True)
class MinJerk(_AlongX):
    """Hold, a minimum-jerk move of `distance` in `move_time`, hold, the same back, hold."""

    name: str
    distance: float  # [m]
    move_time: float  # [s]
    hold_start: float  # [s]
    hold_mid: float  # [s]
    hold_end: float  # [s]

    @property
    def duration(self) -> float:
        return self.hold_start + 2 * self.move_time + self.hold_mid + self.hold_end

    def x(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)

        def mj(tau: np.ndarray) -> np.ndarray:
            u = np.clip(tau / self.move_time, 0.0, 1.0)
            return u**3 * (10 - 15 * u + 6 * u**2)

        t_back = self.hold_start + self.move_time + self.hold_mid
        return self.distance * (mj(t - self.hold_start) - mj(t - t_back))


@dataclass(frozen=True)
class Hit(_AlongX):
    """The hand still, then a brief push: a sin² pulse of height `amplitude` lasting `push_time`."""

    name: str
    amplitude: float  # [m] peak forward displacement of the hand
    push_time: float  # [s]
    hold_start: float  # [s]
    hold_end: float  # [s]

    @property
    def duration(self) -> float:
        return self.hold_start + self.push_time + self.hold_end

    def x(self, t: np.ndarray) -> np.ndarray:
        u = np.clip((np.asarray(t, dtype=float) - self.hold_start) / self.push_time, 0.0, 1.0)
        return self.amplitude * np.sin(np.pi * u) ** 2


@dataclass(frozen=True)
class Table:
    """Offsets (x, y, z) [m] at times t [s], linearly interpolated (a `csv:FILE` profile)."""

    name: str
    t: tuple[float, ...]
    xyz: tuple[tuple[float, float, float], ...]

    @property
    def duration(self) -> float:
        return self.t[-1]

    def offsets(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ts, xyz = np.asarray(self.t), np.asarray(self.xyz)
        return np.stack([np.interp(t, ts, xyz[:, j]) for j in range(3)], axis=1)

    def offset(self, t: float) -> tuple[float, float, float]:
        x, y, z = self.offsets(np.array([t]))[0]
        return float(x), float(y), float(z)


@dataclass(frozen=True)
class PlanarPath:
    """The hand along a planar path of line and arc segments at height 0, with speed profile `s(t)`.

    The path starts at the origin heading `heading` [rad] (from +x towards +y); each segment is
    (length [m], curvature [1/m], + turning left). The tangent is continuous across segments, so a
    continuous speed along the path gives a continuous velocity.
    """

    name: str
    heading: float  # [rad] initial direction of travel
    segments: tuple[tuple[float, float], ...]  # (length [m], curvature [1/m])
    s: VelocityKnots  # distance along the path [m] against time, from rest to rest

    @property
    def duration(self) -> float:
        return self.s.duration

    @property
    def length(self) -> float:
        """The path's length [m]."""
        return sum(L for L, _ in self.segments)

    def _starts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each segment's start: distance along the path [m], position (x, y) [m], heading [rad]."""
        s0, p, th = [0.0], [np.zeros(2)], [self.heading]
        for L, k in self.segments:
            p.append(p[-1] + _advance(th[-1], k, np.array([L]))[0])
            th.append(th[-1] + k * L)
            s0.append(s0[-1] + L)
        return np.array(s0), np.array(p), np.array(th)

    def xy(self, s: np.ndarray) -> np.ndarray:
        """The position (x, y) [m] at distance s [m] along the path, shape (len(s), 2)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, self.length)
        s0, p0, th0 = self._starts()
        i = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(self.segments) - 1)
        k = np.array([c for _, c in self.segments])[i]
        return p0[i] + _advance(th0[i], k, s - s0[i])

    def offsets(self, t: np.ndarray) -> np.ndarray:
        """The (x, y, z) offsets [m] at times t [s], shape (len(t), 3); z stays 0."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((t.size, 3))
        out[:, :2] = self.xy(self.s.x(t))
        return out

    def offset(self, t: float) -> tuple[float, float, float]:
        x, y, z = self.offsets(np.array([t]))[0]
        return float(x), float(y), float(z)


def _advance(th: np.ndarray | float, k: np.ndarray | float, u: np.ndarray) -> np.ndarray:
    """The displacement (x, y) [m] after u [m] along a curve of curvature k from heading th.

    A line (k = 0) advances u along th; an arc by (sin(th + k u) - sin th, cos th - cos(th + k u)) / k.
    """
    th, k, u = np.broadcast_arrays(np.asarray(th, float), np.asarray(k, float), np.asarray(u, float))
    straight = np.abs(k) < 1e-12
    k_safe = np.where(straight, 1.0, k)
    th1 = th + k * u
    dx = np.where(straight, u * np.cos(th), (np.sin(th1) - np.sin(th)) / k_safe)
    dy = np.where(straight, u * np.sin(th), (np.cos(th) - np.cos(th1)) / k_safe)
    return np.stack([dx, dy], axis=-1)


Profile = VelocityKnots | MinJerk | Hit | Table | PlanarPath


@dataclass(frozen=True)
class ProfileOpts:
    """Options of a profile (`cocarry lead`'s flags); None takes the profile's default."""

    distance: float | None = num(None, gt=0.0, le=100.0, unit="m")  # how far forward (the push's height for `hit`)
    speed: float | None = num(None, gt=0.0, le=2.0, unit="m/s")  # cruise speed (peak speed for `minjerk`)
    radius: float | None = num(None, gt=0.0, le=100.0, unit="m")  # `corner`: the corner's, `circle`: the circle's
    speed_scale: float = num(1 / 3, gt=0.0, le=3.0, unit="-")  # `trapezoid`: V = 0.6 m/s x speed_scale
    ramp: float = num(1.0, gt=0.0, le=60.0, unit="s")  # time to reach the cruise speed from rest
    hold_start: float | None = num(None, ge=0.0, le=3600.0, unit="s")  # still before moving
    hold_mid: float | None = num(None, ge=0.0, le=3600.0, unit="s")  # still at the far point (`paper`, `minjerk`)
    hold_end: float | None = num(None, ge=0.0, le=3600.0, unit="s")  # still at the end
    push_time: float = num(0.3, gt=0.0, le=60.0, unit="s")  # `hit`: duration of the push
    short: bool = flag(False)  # shorter defaults (tests, `cocarry experiment --short`)

    def __post_init__(self) -> None:
        check(self)


def _pick(value: float | None, default: float) -> float:
    return default if value is None else value


def paper(opts: ProfileOpts = ProfileOpts()) -> VelocityKnots:
    """The paper's transport task: forward `distance`, straight back, four CVPs (Section II-D).

    Velocity knots: 0 until hold_start, ramp to +V, cruise, ramp (twice as long, same
    acceleration) through 0 to -V, cruise, ramp to 0, hold. The cruises are as long as puts the far
    point `distance` ahead; the hand comes back to the start. A `hold_mid` > 0
    stops at the far point instead (then the velocity is no longer four CVPs).
    """
    D = _pick(opts.distance, 0.6 if opts.short else 1.5)
    V = _pick(opts.speed, 0.15)
    r = opts.ramp
    h0 = _pick(opts.hold_start, 2.0 if opts.short else 3.0)
    hm = _pick(opts.hold_mid, 0.0)
    h1 = _pick(opts.hold_end, 3.0 if opts.short else 4.0)
    # distance covered while ramping, over the forward leg: r/2 at each ramp from or to rest, and
    # over the first half of a reversal 2r (1 - 4 S(1/2)) r (r/2 for linear blends, 0.6875 r here)
    _, S_half = _blend(np.array(0.5), smooth=True)
    ramps = r if hm > 0 else r / 2 + (1 - 4 * float(S_half)) * r
    cruise = D / V - ramps
    if cruise < 0:
        raise ValueError(f"--distance {D} m is too short for --speed {V} m/s and --ramp {r} s: "
                         f"it must be at least {V * ramps:.3g} m")
    if hm > 0:
        knots = [(0, 0), (h0, 0), (r, V), (cruise, V), (r, 0), (hm, 0), (r, -V), (cruise, -V), (r, 0), (h1, 0)]
    else:
        knots = [(0, 0), (h0, 0), (r, V), (cruise, V), (2 * r, -V), (cruise, -V), (r, 0), (h1, 0)]
    return _from_steps("paper", knots, smooth=True)


def trapezoid(opts: ProfileOpts = ProfileOpts()) -> VelocityKnots:
    """One forward move of `distance` with a trapezoidal velocity: linear ramps of `ramp` s to
    V = 0.6 m/s x speed_scale (or `speed`), cruise, linear ramp down."""
    D = _pick(opts.distance, 0.5 if opts.short else 1.0)
    V = _pick(opts.speed, V_HUMAN * opts.speed_scale)
    r = opts.ramp
    h0 = _pick(opts.hold_start, 2.0)
    h1 = _pick(opts.hold_end, 3.0)
    cruise = D / V - r
    if cruise < 0:
        raise ValueError(f"--distance {D} m is too short for a trapezoid at {V:.3g} m/s with --ramp {r} s: "
                         f"it must be at least speed x ramp = {V * r:.3g} m")
    return _from_steps("trapezoid", [(0, 0), (h0, 0), (r, V), (cruise, V), (r, 0), (h1, 0)], smooth=False)


def minjerk(opts: ProfileOpts = ProfileOpts()) -> MinJerk:
    """Minimum-jerk point-to-point forward `distance` and back; `speed` is the peak speed."""
    D = _pick(opts.distance, 0.5 if opts.short else 1.0)
    V = _pick(opts.speed, 0.15)
    return MinJerk(
        "minjerk", D, MIN_JERK_PEAK * D / V,
        hold_start=_pick(opts.hold_start, 2.0),
        hold_mid=_pick(opts.hold_mid, 2.0),
        hold_end=_pick(opts.hold_end, 3.0),
    )


def hit(opts: ProfileOpts = ProfileOpts()) -> Hit:
    """The hand still, a push of height `distance` (default 5 cm) for `push_time`, still again."""
    return Hit(
        "hit",
        amplitude=_pick(opts.distance, 0.05),
        push_time=opts.push_time,
        hold_start=_pick(opts.hold_start, 2.0),
        hold_end=_pick(opts.hold_end, 3.0),
    )


def _along_path(name: str, heading: float, segments: list[tuple[float, float]], V: float,
                opts: ProfileOpts) -> PlanarPath:
    """A planar path walked from rest: hold, minimum-jerk ramp to V, cruise, ramp to rest, hold."""
    L = sum(length for length, _ in segments)
    r = opts.ramp
    cruise = L / V - r  # each ramp from or to rest covers V r / 2
    if cruise < 0:
        raise ValueError(f"{name}: a path of {L:.3g} m is too short for --speed {V} m/s and --ramp {r} s: "
                         f"it must be at least {V * r:.3g} m")
    h0 = _pick(opts.hold_start, 2.0)
    h1 = _pick(opts.hold_end, 3.0)
    s = _from_steps(name, [(0, 0), (h0, 0), (r, V), (cruise, V), (r, 0), (h1, 0)], smooth=True)
    return PlanarPath(name, heading, tuple((float(length), float(k)) for length, k in segments), s)


def sideways(opts: ProfileOpts = ProfileOpts()) -> PlanarPath:
    """A sideways step of `distance` (default 0.5 m) along +y at `speed` (default 0.1 m/s).

    The default speed is below the forward profiles' 0.15 m/s: a humanoid's side steps are shorter
    than its forward ones (its feet must not collide), so it side-steps more slowly.
    """
    D = _pick(opts.distance, 0.5)
    return _along_path("sideways", math.pi / 2, [(D, 0.0)], _pick(opts.speed, 0.1), opts)


def corner(opts: ProfileOpts = ProfileOpts()) -> PlanarPath:
    """An L: `distance` forward (+x) to the corner, a left turn on `radius`, `distance` along +y.

    The legs are measured to the corner's vertex at (distance, 0); the end is (distance, distance).
    The default radius 0.5 m, about a walking person's turn while carrying, makes the hand's heading
    turn at V / radius = 0.3 rad/s at the default 0.15 m/s.
    """
    D = _pick(opts.distance, 1.0 if opts.short else 1.5)
    R = _pick(opts.radius, 0.5)
    if R > D:
        raise ValueError(f"corner: --radius {R} m must be at most --distance {D} m (the corner's legs)")
    V = _pick(opts.speed, 0.15)
    return _along_path("corner", 0.0, [(D - R, 0.0), (math.pi / 2 * R, 1 / R), (D - R, 0.0)], V, opts)


def circle(opts: ProfileOpts = ProfileOpts()) -> PlanarPath:
    """A full circle of `radius` (default 2 m, 1 m short) at `speed` (default 0.15 m/s), from rest to
    rest: heading +x from the start, the centre at (0, radius), counter-clockwise, back to the start."""
    R = _pick(opts.radius, 1.0 if opts.short else 2.0)
    return _along_path("circle", 0.0, [(2 * math.pi * R, 1 / R)], _pick(opts.speed, 0.15), opts)


def _from_steps(name: str, steps: list[tuple[float, float]], smooth: bool) -> VelocityKnots:
    """Knots from (duration since the previous knot, velocity reached) steps."""
    times, t = [], 0.0
    for dt, _ in steps:
        t += dt
        times.append(t)
    return VelocityKnots(name, tuple(times), tuple(float(v) for _, v in steps), smooth)


def parse_csv(text: str, source: str = "<csv>") -> Table:
    """A `Table` from `t, x, y, z` rows, or `t, x, y` rows at the start height (offsets [s, m, m, m]).

    An optional first row `t,x,y,z` (or `t,x,y`) is a header; blank lines and lines starting with '#'
    are skipped. Every row has as many columns as the first. Raises ValueError naming the line and
    column of the first bad value: times must be finite, >= 0 and strictly increasing, offsets
    finite and within 10 m.
    """
    names = ("t", "x", "y", "z")
    t_rows: list[float] = []
    xyz: list[tuple[float, float, float]] = []
    width = 0  # columns of the first row: 3 (t, x, y) or 4 (t, x, y, z)
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in row]
        if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
            continue
        if not width:
            if len(cells) not in (3, 4):
                raise ValueError(f"{source}: line {lineno}: expected 4 columns (t, x, y, z) or 3 (t, x, y), "
                                 f"got {len(cells)}")
            width = len(cells)
            if [c.lower() for c in cells] == list(names[:width]):
                continue
        columns = names[:width]
        if len(cells) != width:
            raise ValueError(f"{source}: line {lineno}: expected {width} columns ({', '.join(columns)}) as in "
                             f"the first row, got {len(cells)}")
        values = []
        for col, (name, cell) in enumerate(zip(columns, cells, strict=True), start=1):
            try:
                value = float(cell)
            except ValueError:
                raise ValueError(f"{source}: line {lineno}, column {col} ({name}): {cell!r} is not a number") from None
            if not math.isfinite(value):
                raise ValueError(f"{source}: line {lineno}, column {col} ({name}): {cell!r} is not finite")
            if name != "t" and abs(value) > 10.0:
                raise ValueError(f"{source}: line {lineno}, column {col} ({name}): offset {value} m is beyond 10 m")
            values.append(value)
        if values[0] < 0:
            raise ValueError(f"{source}: line {lineno}, column 1 (t): time {values[0]} s is negative")
        if t_rows and values[0] <= t_rows[-1]:
            raise ValueError(f"{source}: line {lineno}, column 1 (t): time {values[0]} s does not increase "
                             f"(previous row {t_rows[-1]} s)")
        t_rows.append(values[0])
        xyz.append((values[1], values[2], values[3] if width == 4 else 0.0))
    if not t_rows:
        raise ValueError(f"{source}: no data rows (expected t, x, y, z or t, x, y)")
    return Table(f"csv:{source}", tuple(t_rows), tuple(xyz))


def load_csv(path: str | Path) -> Table:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"csv profile {str(p)!r}: {exc.strerror or exc}") from None
    return parse_csv(text, str(p))


def build_profile(spec: str, opts: ProfileOpts = ProfileOpts()) -> Profile:
    """The profile named `spec` (one of BUILTIN or PLANAR, or `csv:FILE`)."""
    if spec.startswith("csv:"):
        return load_csv(spec[4:])
    makers: dict[str, Callable[[ProfileOpts], Profile]] = {
        "paper": paper, "trapezoid": trapezoid, "minjerk": minjerk, "hit": hit,
        "sideways": sideways, "corner": corner, "circle": circle}
    if spec not in makers:
        raise ValueError(f"unknown profile {spec!r}: choose one of {', '.join(BUILTIN + PLANAR)} or csv:FILE")
    return makers[spec](opts)
