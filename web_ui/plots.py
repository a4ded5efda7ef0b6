"""What the live plots show on each planar axis, and their y-axis ticks. Pure: no viser.

The planar follower's telemetry carries the paper's signals on the object's three planar degrees
of freedom (x, y on the ground, yaw ψ about the vertical: `plane_*`, world frame); a 1-DoF
controller (`planar` false) fills only the transport-axis fields, which are then axis x. Yaw is
shown in degrees, which a person reads at a glance (the wire carries radians).

uPlot's default tick labels print at most three decimals, so the ticks of a scale spanning a few
ten-thousandths all read "0" or "-0". The plots' y axes therefore take their tick increments only
from `TICK_INCREMENTS` (1-2-5 steps from 0.001 up): every label is exact to three decimals, and a
range tinier than a millimetre shows one tick or none rather than a column of "-0".
"""

from __future__ import annotations

import math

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


TICK_INCREMENTS = tuple(m * 10.0 ** e for e in range(-3, 6) for m in (1.0, 2.0, 5.0))
