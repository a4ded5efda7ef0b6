"""Every message of protocol v1: one frozen dataclass per key (see protocol/README.md).

Each field declares its wire shape (`protocol.codec` spec helpers); vectors are tuples of floats
when decoded (a sender may fill them with float numpy arrays, which encode faster),
quaternions `(w, x, y, z)`, frames are world unless said otherwise, SI units. `t` is seconds:
simulation time for what the simulator and controller publish, wall-clock time for clients.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.codec import boolean, bools, floatmap, flt, integer, items, string, strings, vec

MODES = ("follower", "leader", "standalone", "passive")
FSM_STATES = ("0", "TV", "V", "T0")
PRIMITIVE_KINDS = ("change", "stay")
MAX_JOINTS = 128
MAX_T = 1e10  # [s] time stamps past the year 2286 (wall clock) are refused as nonsense


@dataclass(frozen=True)
class SimState:
    """`sim/state`: the simulated world after control tick `tick` (world frame)."""

    t: float = flt(0.0, MAX_T)  # [s] simulation time
    tick: int = integer(0)
    base_pos: tuple[float, ...] = vec(3)  # [m]
    base_quat: tuple[float, ...] = vec(4, -1.0, 1.0)  # (w, x, y, z)
    q: tuple[float, ...] = vec()  # [rad] joint positions, order of `sim/model` joint_names
    dq: tuple[float, ...] = vec()  # [rad/s]
    beam_pos: tuple[float, ...] = vec(3)  # [m] beam centre
    beam_quat: tuple[float, ...] = vec(4, -1.0, 1.0)
    beam_vel: tuple[float, ...] = vec(6)  # [m/s, rad/s] linear then angular, world
    wrench_left: tuple[float, ...] = vec(6)  # [N, N·m] applied BY the left hand ON the beam
    wrench_right: tuple[float, ...] = vec(6)  # [N, N·m] applied BY the right hand ON the beam
    leader_force: tuple[float, ...] = vec(3)  # [N] applied by the leader on the beam
    leader_target: tuple[float, ...] = vec(3)  # [m] the leader hand's (smoothed) target
    leader_active: bool = boolean()  # a fresh leader/hand target drives the leader
    feet_contact: tuple[bool, ...] = bools(2)  # (left, right) sole touches the floor
    fallen: bool = boolean()
    leader_stamp: float = flt(0.0, MAX_T, default=0.0)  # [s] `t` of the last leader/hand applied
    peak_torque_ratio: float = flt(0.0, default=0.0)  # max |tau| / URDF effort limit since reset
    paused: bool = boolean(default=False)
    lockstep: bool = boolean(default=False)


@dataclass(frozen=True)
class SimModel:
    """`sim/model` reply: what a client needs to interpret `sim/state`."""

    t: float = flt(0.0, MAX_T)
    robot: str = string()
    joint_names: tuple[str, ...] = strings()
    joint_lower: tuple[float, ...] = vec()  # [rad]
    joint_upper: tuple[float, ...] = vec()  # [rad]
    dt_physics: float = flt(1e-5, 0.1)  # [s]
    dt_control: float = flt(1e-4, 0.1)  # [s]
    beam_mass: float = flt(0.0, 1000.0)  # [kg]
    beam_length: float = flt(0.0, 20.0)  # [m]
    leader_handle_pos: tuple[float, ...] = vec(3)  # [m] where the leader's hand starts
    robot_handle_left: tuple[float, ...] = vec(3)  # [m] initial left robot handle
    robot_handle_right: tuple[float, ...] = vec(3)  # [m] initial right robot handle
    standing_q: tuple[float, ...] = vec()  # [rad] the initial posture (joint order above)
    standing_base_pos: tuple[float, ...] = vec(3)
    standing_base_quat: tuple[float, ...] = vec(4, -1.0, 1.0)
    lockstep: bool = boolean()
    rig: str = string(default="default")


@dataclass(frozen=True)
class ResetReply:
    """`sim/reset` reply, sent once the scene is back at its initial state."""

    t: float = flt(0.0, MAX_T)
    ok: bool = boolean()


@dataclass(frozen=True)
class PauseReply:
    """`sim/pause` reply (`?set=true|false`): whether the physics is paused."""

    t: float = flt(0.0, MAX_T)
    paused: bool = boolean()


@dataclass(frozen=True)
class RobotCommand:
    """`robot/command`: joint position targets answering `sim/state` tick `tick`."""

    t: float = flt(0.0, MAX_T)
    tick: int = integer(0)
    q: tuple[float, ...] = vec()  # [rad] joint order of `sim/model`


@dataclass(frozen=True)
class LeaderHand:
    """`leader/hand`: the leader's hand target (world); `grip` false lets go of the beam."""

    t: float = flt(0.0, MAX_T)  # [s] sender's wall clock (echoed as `leader_stamp`)
    pos: tuple[float, ...] = vec(3, -100.0, 100.0)  # [m]
    grip: bool = boolean()


@dataclass(frozen=True)
class Support:
    """One foot support: position and yaw on the floor."""

    x: float = flt()  # [m]
    y: float = flt()  # [m]
    yaw: float = flt()  # [rad]
    side: str = string(("left", "right", "both"))


@dataclass(frozen=True)
class ControllerTelemetry:
    """`controller/telemetry`: the paper's signals along the transport axis, every tick."""

    t: float = flt(0.0, MAX_T)  # [s] simulation time of the answered state
    tick: int = integer(0)
    mode: str = string(MODES)
    fsm: str = string(FSM_STATES)
    x: float = flt()  # [m] admittance output, eq. (1)
    x_d: float = flt()  # [m] desired trajectory
    x_0: float = flt()  # [m] equilibrium trajectory, eq. (3)
    X: float = flt()  # [m] motion primitives, integral of V
    xdot: float = flt()  # [m/s] the paper's v = dx/dt ("v" on the wire is the protocol version)
    v_d: float = flt()  # [m/s] eq. (9)
    V: float = flt()  # [m/s] primitive velocity from the FSM or the plan
    F: float = flt()  # [N] force applied by the robot on the object
    F_passive: float = flt()  # [N] -b v
    cycle_ms: float = flt(0.0)  # [ms] compute time of this tick
    walking: bool = boolean(default=False)
    walk_vx: float = flt(default=0.0)  # [m/s] walking velocity command
    hands_pos: tuple[float, ...] = vec(3, default=(0.0, 0.0, 0.0))  # [m] admittance output x (3-axis)
    supports: tuple[Support, ...] = items(Support, default=())  # current and planned footprints


@dataclass(frozen=True)
class ModeReply:
    """`controller/mode` reply."""

    t: float = flt(0.0, MAX_T)
    mode: str = string(MODES)


@dataclass(frozen=True)
class ConfigReply:
    """`controller/config` reply: the current gains and planner parameters by name."""

    t: float = flt(0.0, MAX_T)
    params: dict[str, float] = floatmap()


@dataclass(frozen=True)
class Primitive:
    """One CVP motion primitive along the transport axis (Section IV-A)."""

    kind: str = string(PRIMITIVE_KINDS)  # "change": to V in T; "stay": at V for T
    V: float = flt(-2.0, 2.0)  # [m/s]
    T: float = flt(0.01, 600.0)  # [s]


@dataclass(frozen=True)
class Plan:
    """`controller/plan` request payload: a CVP sequence for the standalone and leader modes."""

    t: float = flt(0.0, MAX_T)
    primitives: tuple[Primitive, ...] = items(Primitive)
    start: bool = boolean(default=True)  # start executing at once


@dataclass(frozen=True)
class PlanReply:
    """`controller/plan` reply."""

    t: float = flt(0.0, MAX_T)
    ok: bool = boolean()
    n: int = integer(0)  # number of primitives accepted
    duration: float = flt(0.0)  # [s] total duration of the sequence


@dataclass(frozen=True)
class ErrorReport:
    """`errors/<service>`: an input a service refused, in words a person understands."""

    t: float = flt(0.0, MAX_T)
    service: str = string()
    key: str = string()
    reason: str = string()


# key suffix (see protocol.keys) -> message class published or replied on it
MESSAGE_OF_KEY: dict[str, type] = {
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
}


def message_class_for(suffix: str) -> type | None:
    """The message class of a key suffix (`errors/<service>` included), or None."""
    if suffix.startswith("errors/"):
        return ErrorReport
    return MESSAGE_OF_KEY.get(suffix)
