"""The names the wire and the control core share: controller modes, the follower FSM's states
(Section IV-B), motion-primitive kinds (Section IV-A), safety-stop causes and foot sides.

Each is a `StrEnum`: inside the program it is a type (`FsmState.TV is not "TV"` to a type
checker), on the wire and in text (`str`, f-strings, logs) it is the string the protocol
documents. Defined here, below both `protocol.messages` and `control`, so that neither spells a
name of the other.
"""

from __future__ import annotations

from enum import Enum, StrEnum


class Mode(StrEnum):
    """The controller's planner; the control law is the same in every mode (Section III-C)."""

    FOLLOWER = "follower"  # the FSM of Section IV-B plans from the measured object velocity
    LEADER = "leader"  # a CVP plan, slowed down when the partner resists
    STANDALONE = "standalone"  # a CVP plan, whatever the forces
    PASSIVE = "passive"  # x_0 = x: a pure damper, F = -b v


class FsmState(StrEnum):
    """The follower FSM's four states (Section IV-B)."""

    ZERO = "0"  # zero CVP, V = 0
    TV = "TV"  # acceleration to V = ±V_default
    V = "V"  # CVP, V re-sampled from the object velocity every T
    T0 = "T0"  # braking to V = 0


class PrimitiveKind(StrEnum):
    """A CVP motion primitive (Section IV-A)."""

    CHANGE = "change"  # change to V within T
    STAY = "stay"  # stay at V for T


class StopCause(StrEnum):
    """Why the controller's safety stop is engaged (`control.safety`)."""

    OPERATOR = "operator"  # the emergency stop: controller/estop, `cocarry estop`, the UI's button
    FALLEN = "fallen"  # the robot has fallen
    FORCE = "force"  # the partner's force stayed above its limit
    BEAM_SPEED = "beam_speed"  # the beam moved faster than its limit


class FootSide(StrEnum):
    """Which foot a support is under."""

    LEFT = "left"
    RIGHT = "right"
    BOTH = "both"  # double support


def values(enum: type[Enum]) -> tuple[str, ...]:
    """The wire strings of an enum, in declaration order."""
    return tuple(str(member.value) for member in enum)
