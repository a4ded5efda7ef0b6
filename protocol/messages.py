"""Every message of protocol v1: one frozen msgspec Struct per key (see protocol/README.md).

A field's annotation is its wire shape: the aliases below (`Float`, `Vec3`, `Quat`, ...) carry
ranges and lengths as `msgspec.Meta`, string choices are the enums of `protocol.vocabulary`, and
`protocol.codec` validates every payload against them. A float is always finite: a float with no
range of its own is bounded by the largest finite double, which refuses infinities, and msgspec
refuses NaN against any bound. Vectors are tuples of floats, quaternions `(w, x, y, z)`, frames
are world unless said otherwise, SI units. `t` is seconds: simulation time for what the simulator
and controller publish, wall-clock time for clients.

A message holds exactly what goes on the wire: building one converts what a sender may hand over
(numpy arrays and scalars, lists, ints for floats, strings for enums) into the declared types, so
that a float is always written as a float and two equal messages encode alike. msgspec runs the
same `__post_init__` after decoding, where it finds nothing to convert.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Annotated, Any

import msgspec
import numpy as np
from msgspec import Meta
from msgspec.structs import astuple, force_setattr

from protocol.vocabulary import FootSide, FsmState, Mode, PrimitiveKind, StopCause, values

PROTOCOL_VERSION = 1  # the `v` of every message, written first
MAX_VECTOR_LEN = 512
MAX_STRING_LEN = 4096
MAX_LIST_LEN = 256  # nested items of a list, entries of a map
MAX_T = 1e10  # [s] time stamps past the year 2286 (wall clock) are refused as nonsense
MODES = values(Mode)
FSM_STATES = values(FsmState)
PRIMITIVE_KINDS = values(PrimitiveKind)

_DBL_MAX = sys.float_info.max
Float = Annotated[float, Meta(ge=-_DBL_MAX, le=_DBL_MAX)]  # any finite float
NonNegative = Annotated[float, Meta(ge=0.0, le=_DBL_MAX)]
Time = Annotated[float, Meta(ge=0.0, le=MAX_T)]  # [s]
Count = Annotated[int, Meta(ge=0)]
Text = Annotated[str, Meta(max_length=MAX_STRING_LEN)]
Vec = Annotated[tuple[Float, ...], Meta(max_length=MAX_VECTOR_LEN)]
Vec3 = Annotated[tuple[Float, ...], Meta(min_length=3, max_length=3)]
Vec6 = Annotated[tuple[Float, ...], Meta(min_length=6, max_length=6)]
Quat = Annotated[tuple[Annotated[float, Meta(ge=-1.0, le=1.0)], ...], Meta(min_length=4, max_length=4)]
Texts = Annotated[tuple[Text, ...], Meta(max_length=MAX_VECTOR_LEN)]
StopCauses = Annotated[tuple[StopCause, ...], Meta(max_length=len(StopCause))]  # latched causes, first engaged first


class Item(msgspec.Struct, frozen=True):
    """A frozen map nested in a message (no `v`); building one converts its fields to their wire types."""

    def __post_init__(self) -> None:
        for (name, scalar, to_wire), value in zip(_conversions(type(self)), astuple(self), strict=True):
            if value.__class__ is not scalar:
                wire = to_wire(value)
                if wire is not value:
                    force_setattr(self, name, wire)


class Message(Item, frozen=True, tag_field="v", tag=PROTOCOL_VERSION):
    """A frozen message of protocol v1: a map whose first entry is `"v": 1`, then its fields in order."""


class SimState(Message, frozen=True):
    """`sim/state`: the simulated world after control tick `tick` (world frame)."""

    t: Time  # [s] simulation time
    tick: Count
    base_pos: Vec3  # [m]
    base_quat: Quat  # (w, x, y, z)
    q: Vec  # [rad] joint positions, order of `sim/model` joint_names
    dq: Vec  # [rad/s]
    beam_pos: Vec3  # [m] beam centre
    beam_quat: Quat
    beam_vel: Vec6  # [m/s, rad/s] linear then angular, world
    wrench_left: Vec6  # [N, N·m] applied BY the left hand ON the beam
    wrench_right: Vec6  # [N, N·m] applied BY the right hand ON the beam
    leader_force: Vec3  # [N] applied by the leader on the beam
    leader_target: Vec3  # [m] the leader hand's (smoothed) target
    leader_active: bool  # a fresh leader/hand target drives the leader
    feet_contact: Annotated[tuple[bool, ...], Meta(min_length=2, max_length=2)]  # (left, right) sole touches the floor
    fallen: bool
    leader_stamp: Time = 0.0  # [s] `t` of the last leader/hand applied
    peak_torque_ratio: NonNegative = 0.0  # max |tau| / URDF effort limit since reset
    p99_torque_ratio: NonNegative = 0.0  # 99th percentile over ticks since reset of the tick's max |tau| / effort
    paused: bool = False
    lockstep: bool = False
    resets: Count = 0  # scene resets since the simulator started: a tick 0 with a new count starts a new run
    # the tick of the state that the robot/command in force answers: on time, `tick` - 1 (the
    # command answering state k acts from tick k + 1); -1 while the targets in force answer no
    # state (the standing posture before the first command or after a reset, a safe hold's blend)
    command_tick: Annotated[int, Meta(ge=-1)] = -1


class SimModel(Message, frozen=True):
    """`sim/model` reply: what a client needs to interpret `sim/state`."""

    t: Time
    robot: Text
    joint_names: Texts
    joint_lower: Vec  # [rad]
    joint_upper: Vec  # [rad]
    dt_physics: Annotated[float, Meta(ge=1e-5, le=0.1)]  # [s]
    dt_control: Annotated[float, Meta(ge=1e-4, le=0.1)]  # [s]
    beam_mass: Annotated[float, Meta(ge=0.0, le=1000.0)]  # [kg]
    beam_length: Annotated[float, Meta(ge=0.0, le=20.0)]  # [m]
    leader_handle_pos: Vec3  # [m] where the leader's hand starts
    robot_handle_left: Vec3  # [m] initial left robot handle
    robot_handle_right: Vec3  # [m] initial right robot handle
    standing_q: Vec  # [rad] the initial posture (joint order above)
    standing_base_pos: Vec3
    standing_base_quat: Quat
    lockstep: bool
    rig: Text = "default"


class ResetReply(Message, frozen=True):
    """`sim/reset` reply, sent once the scene is back at its initial state."""

    t: Time
    ok: bool


class PauseReply(Message, frozen=True):
    """`sim/pause` reply (`?set=true|false`): whether the physics is paused."""

    t: Time
    paused: bool


class RobotCommand(Message, frozen=True):
    """`robot/command`: joint position targets answering `sim/state` tick `tick`."""

    t: Time
    tick: Count
    q: Vec  # [rad] joint order of `sim/model`


class LeaderHand(Message, frozen=True):
    """`leader/hand`: the leader's hand target (world); `grip` false lets go of the beam."""

    t: Time  # [s] sender's wall clock, or in lockstep the `t` of the sim/state it answers (echoed as `leader_stamp`)
    pos: Annotated[tuple[Annotated[float, Meta(ge=-100.0, le=100.0)], ...], Meta(min_length=3, max_length=3)]  # [m]
    grip: bool


class Support(Item, frozen=True):
    """One foot support: position and yaw on the floor."""

    x: Float  # [m]
    y: Float  # [m]
    yaw: Float  # [rad]
    side: FootSide


class ControllerTelemetry(Message, frozen=True):
    """`controller/telemetry`: the paper's signals along the transport axis, every tick."""

    t: Time  # [s] simulation time of the answered state
    tick: Count
    mode: Mode
    fsm: FsmState
    x: Float  # [m] admittance output, eq. (1)
    x_d: Float  # [m] desired trajectory
    x_0: Float  # [m] equilibrium trajectory, eq. (3)
    X: Float  # [m] motion primitives, integral of V
    xdot: Float  # [m/s] the paper's v = dx/dt ("v" on the wire is the protocol version)
    v_d: Float  # [m/s] eq. (9)
    V: Float  # [m/s] primitive velocity from the FSM or the plan
    F: Float  # [N] force applied by the robot on the object
    F_passive: Float  # [N] -b v
    cycle_ms: NonNegative  # [ms] compute time of this tick
    walking: bool = False
    walk_vx: Float = 0.0  # [m/s] walking velocity command
    hands_pos: Vec3 = (0.0, 0.0, 0.0)  # [m] admittance output x (3-axis)
    supports: Annotated[tuple[Support, ...], Meta(max_length=MAX_LIST_LEN)] = ()  # current and planned footprints
    estop: bool = False  # the safety stop is engaged: standing, the hands pure dampers along the axis
    estop_causes: StopCauses = ()  # why, while engaged
    # the planar follower (issue 14): the object's planar degrees of freedom (x, y on the ground,
    # yaw ψ about the vertical), world frame; while `planar` is false they are zero and empty
    planar: bool = False  # the planar law and intention run; the 1-DoF fields above are then its x axis
    plane_x: Vec3 = (0.0, 0.0, 0.0)  # [m, m, rad] admittance output x on (x, y, ψ), eq. (1)
    plane_x_d: Vec3 = (0.0, 0.0, 0.0)  # [m, m, rad] desired trajectory
    plane_x_0: Vec3 = (0.0, 0.0, 0.0)  # [m, m, rad] equilibrium trajectory, eq. (3)
    plane_X: Vec3 = (0.0, 0.0, 0.0)  # [m, m, rad] motion primitives, integral of V
    plane_xdot: Vec3 = (0.0, 0.0, 0.0)  # [m/s, m/s, rad/s] the paper's v on each axis
    plane_v_d: Vec3 = (0.0, 0.0, 0.0)  # [m/s, m/s, rad/s] eq. (9)
    plane_V: Vec3 = (0.0, 0.0, 0.0)  # [m/s, m/s, rad/s] primitive velocity
    plane_F: Vec3 = (0.0, 0.0, 0.0)  # [N, N, N·m] robot on object: forces along x, y; moment about the vertical
    plane_fsm: Annotated[tuple[FsmState, ...], Meta(max_length=3)] = ()  # the intention FSMs' states ...
    plane_fsm_axes: Annotated[tuple[Text, ...], Meta(max_length=3)] = ()  # ... and what each runs on
    walk_vy: Float = 0.0  # [m/s] lateral walking velocity command (robot frame)
    walk_wz: Float = 0.0  # [rad/s] turning rate command


class ModeReply(Message, frozen=True):
    """`controller/mode` reply."""

    t: Time
    mode: Mode


class EstopReply(Message, frozen=True):
    """`controller/estop` reply (`?set=true|false`): whether the safety stop is engaged, and why."""

    t: Time
    engaged: bool
    causes: StopCauses = ()


class ConfigReply(Message, frozen=True):
    """`controller/config` reply: the current gains and planner parameters by name."""

    t: Time
    params: Annotated[dict[str, Float], Meta(max_length=MAX_LIST_LEN)]


class Primitive(Item, frozen=True):
    """One CVP motion primitive along the transport axis (Section IV-A)."""

    kind: PrimitiveKind  # "change": to V in T; "stay": at V for T
    V: Annotated[float, Meta(ge=-2.0, le=2.0)]  # [m/s]
    T: Annotated[float, Meta(ge=0.01, le=600.0)]  # [s]


class Plan(Message, frozen=True):
    """`controller/plan` request payload: a CVP sequence for the standalone and leader modes."""

    t: Time
    primitives: Annotated[tuple[Primitive, ...], Meta(max_length=MAX_LIST_LEN)]
    start: bool = True  # start executing at once


class PlanReply(Message, frozen=True):
    """`controller/plan` reply."""

    t: Time
    ok: bool
    n: Count  # number of primitives accepted
    duration: NonNegative  # [s] total duration of the sequence


class ErrorReport(Message, frozen=True):
    """`errors/<service>`: an input a service refused, in words a person understands."""

    t: Time
    service: Text
    key: Text
    reason: Text


# key suffix (see protocol.keys) -> message class published or replied on it
MESSAGE_OF_KEY: dict[str, type[Message]] = {
    "sim/state": SimState,
    "sim/model": SimModel,
    "sim/reset": ResetReply,
    "sim/pause": PauseReply,
    "robot/command": RobotCommand,
    "leader/hand": LeaderHand,
    "controller/telemetry": ControllerTelemetry,
    "controller/mode": ModeReply,
    "controller/config": ConfigReply,
    "controller/plan": Plan,
    "controller/estop": EstopReply,
}


def message_class_for(suffix: str) -> type[Message] | None:
    """The message class of a key suffix (`errors/<service>` included), or None."""
    if suffix.startswith("errors/"):
        return ErrorReport
    return MESSAGE_OF_KEY.get(suffix)


# -- conversion to the wire types -----------------------------------------------------------------
# Each field has the class its value has on the wire (None for a container) and the conversion to
# it: a scalar of its wire class is left alone, and a container's conversion returns its argument
# itself when that already holds the wire types (always so after decoding).

_FLOAT_ONLY = frozenset((float,))
_Conversion = tuple[str, "type | None", Callable[[Any], Any]]


def _floats(x: Any) -> tuple[float, ...]:
    if x.__class__ is tuple and _FLOAT_ONLY.issuperset(map(type, x)):
        return x
    if x.__class__ is np.ndarray and x.dtype.kind == "f":  # the simulator's vectors: converted in C
        return tuple(x.tolist())
    return tuple(map(float, x))


def _bools(x: Any) -> tuple[bool, ...]:
    return x if x.__class__ is tuple and all(v.__class__ is bool for v in x) else tuple(map(bool, x))


def _texts(x: Any) -> tuple[str, ...]:
    return x if x.__class__ is tuple and all(v.__class__ is str for v in x) else tuple(map(str, x))


def _items(x: Any) -> tuple[Any, ...]:
    return x if x.__class__ is tuple else tuple(x)


def _enums(cls: type) -> Callable[[Any], tuple[Any, ...]]:
    def convert(x: Any) -> tuple[Any, ...]:
        return x if x.__class__ is tuple and all(v.__class__ is cls for v in x) else tuple(map(cls, x))

    return convert


def _float_map(x: Any) -> dict[str, float]:
    if all(n.__class__ is str and v.__class__ is float for n, v in x.items()):
        return x
    return {str(n): float(v) for n, v in x.items()}


def _as_given(x: Any) -> Any:
    return x


def _conversion(field: msgspec.inspect.Field) -> _Conversion:
    mi, t = msgspec.inspect, field.type
    if isinstance(t, mi.FloatType):
        return field.name, float, float
    if isinstance(t, mi.IntType):
        return field.name, int, int
    if isinstance(t, mi.BoolType):
        return field.name, bool, bool
    if isinstance(t, mi.EnumType):
        return field.name, t.cls, t.cls
    if isinstance(t, mi.StrType):
        return field.name, str, _as_given
    if isinstance(t, mi.VarTupleType):
        if isinstance(t.item_type, mi.EnumType):
            return field.name, None, _enums(t.item_type.cls)
        item = type(t.item_type)
        return field.name, None, {mi.FloatType: _floats, mi.BoolType: _bools, mi.StrType: _texts}.get(item, _items)
    if isinstance(t, mi.DictType):
        return field.name, None, _float_map
    raise TypeError(f"{field.name}: no wire conversion for {t}")


_CONVERSIONS: dict[type, tuple[_Conversion, ...]] = {}


def _conversions(cls: type) -> tuple[_Conversion, ...]:
    """The conversions of every field of a message or item class, in order (cached)."""
    out = _CONVERSIONS.get(cls)
    if out is None:
        info = msgspec.inspect.type_info(cls)
        assert isinstance(info, msgspec.inspect.StructType)
        out = _CONVERSIONS[cls] = tuple(map(_conversion, info.fields))
    return out
