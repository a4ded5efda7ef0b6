"""What the live plots show on each planar axis, and their y-axis ticks. Pure: no viser.

The planar follower's telemetry carries the paper's signals on the object's three planar degrees
of freedom (x, y on the ground, yaw ψ about the vertical: `plane_*`, world frame); a 1-DoF
controller (`planar` false) fills only the transport-axis fields, which are then axis x. Yaw is
shown in degrees, which a person reads at a glance (the wire carries radians).

uPlot's default tick labels print at most three decimals, so the ticks of a scale spanning a few
thousandths all read "0" or "-0". The plots instead get a fixed y range and their own ticks and
labels (static arrays, which uPlot takes as they are), chosen here with a minimum span per unit and
kept until the data leaves the range or fills less than a quarter of it: the axis neither shows
noise at the millimetre scale nor rescales on every update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.messages import ControllerTelemetry

AXES = ("x", "y", "yaw")
PLANE_INDEX = {"x": 0, "y": 1, "yaw": 2}
# the FSM that decides each axis's intention: an FSM per axis, or one on the travel direction
FSM_OF_AXIS = {"x": ("x", "travel"), "y": ("y", "travel"), "yaw": ("yaw",)}
DEG = 180.0 / math.pi

# telemetry signal -> the planar field that carries it on every axis (F_passive has none)
PLANE_FIELD = {"x": "plane_x", "x_d": "plane_x_d", "x_0": "plane_x_0", "X": "plane_X", "xdot": "plane_xdot",
               "v_d": "plane_v_d", "V": "plane_V", "F": "plane_F"}
# figure key -> unit on (x, y, yaw) as shown
UNITS = {"positions": ("m", "m", "deg"), "velocities": ("m/s", "m/s", "deg/s"), "forces": ("N", "N", "N·m")}
# the smallest span [shown unit] a y axis covers: below it the plot would magnify noise
MIN_SPAN = {"m": 0.05, "m/s": 0.05, "N": 5.0, "deg": 5.0, "deg/s": 5.0, "N·m": 2.0}


def signal(tel: ControllerTelemetry, name: str, axis: str) -> float:
    """The value of the paper's signal `name` on `axis`, in the unit the plots show it in (NaN
    where the telemetry has none: the passive force off the 1-DoF axis)."""
    if axis not in PLANE_INDEX:
        raise ValueError(f"axis {axis!r}: not one of {', '.join(AXES)}")
    if not tel.planar:
        if axis == "x":
            return float(getattr(tel, name))
        return math.nan
    if name not in PLANE_FIELD:
        return float(getattr(tel, name)) if axis == "x" else math.nan  # the 1-DoF fields are axis x
    value = float(getattr(tel, PLANE_FIELD[name])[PLANE_INDEX[axis]])
    return value * DEG if axis == "yaw" and name != "F" else value  # a moment stays in N·m


def fsm_of(tel: ControllerTelemetry, axis: str) -> str | None:
    """The state of the FSM that runs `axis`'s intention, or None when none does."""
    if not tel.planar:
        return tel.fsm if axis == "x" else None
    for name in FSM_OF_AXIS[axis]:
        if name in tel.plane_fsm_axes:
            i = tel.plane_fsm_axes.index(name)
            if i < len(tel.plane_fsm):
                return tel.plane_fsm[i]
    return None


def unit_of(figure: str, axis: str) -> str:
    return UNITS[figure][AXES.index(axis)]


def nice_step(span: float, n: int = 4) -> float:
    """A tick step of 1, 2 or 5 times a power of ten that cuts `span` into about `n` intervals."""
    raw = max(span, 1e-12) / n
    mag = 10.0 ** math.floor(math.log10(raw))
    return next(m * mag for m in (1.0, 2.0, 5.0, 10.0) if m * mag >= raw * (1 - 1e-9))


def tick_label(value: float, step: float) -> str:
    """`value` with as many decimals as `step` needs (never "-0")."""
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    text = f"{value:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


@dataclass(frozen=True)
class Ticks:
    """A fixed y range with its ticks and their labels."""

    lo: float
    hi: float
    splits: tuple[float, ...]
    labels: tuple[str, ...]

    def holds(self, lo: float, hi: float) -> bool:
        return self.lo <= lo and hi <= self.hi


def ticks_for(lo: float, hi: float, min_span: float, n: int = 4) -> Ticks:
    """A range that holds [lo, hi] (at least `min_span` wide, centred on the data when wider than
    it), with ends on ticks of a 1-2-5 step."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
        lo, hi = 0.0, 0.0
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    step = nice_step(hi - lo, n)
    k0, k1 = math.floor(lo / step + 1e-9), math.ceil(hi / step - 1e-9)
    splits = tuple(k * step for k in range(k0, k1 + 1))
    return Ticks(k0 * step, k1 * step, splits, tuple(tick_label(s, step) for s in splits))


class AxisScale:
    """The y axis of one plot: `update(lo, hi)` returns new `Ticks` when the data left the range or
    fills less than a quarter of it (or on the first data), else None: the axis stays put."""

    def __init__(self, min_span: float) -> None:
        self.min_span = min_span
        self.ticks: Ticks | None = None

    def reset(self) -> None:
        self.ticks = None

    def update(self, lo: float, hi: float) -> Ticks | None:
        if not (math.isfinite(lo) and math.isfinite(hi)):
            return None
        t = self.ticks
        if t is not None and t.holds(lo, hi) and hi - lo >= 0.25 * (t.hi - t.lo):
            return None
        new = ticks_for(lo, hi, self.min_span)
        if new == t:  # already the smallest range for these data
            return None
        self.ticks = new
        return new
