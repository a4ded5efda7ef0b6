"""Every zenoh key expression of protocol v1, in one place.

All keys live under `cocarry/<rig>/`, so several simulated set-ups share one zenoh network.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "cocarry"
DEFAULT_RIG = "default"

SIM_STATE = "sim/state"
SIM_MODEL = "sim/model"
SIM_RESET = "sim/reset"
SIM_PAUSE = "sim/pause"
ROBOT_COMMAND = "robot/command"
LEADER_HAND = "leader/hand"
CONTROLLER_TELEMETRY = "controller/telemetry"
CONTROLLER_MODE = "controller/mode"
CONTROLLER_CONFIG = "controller/config"
CONTROLLER_PLAN = "controller/plan"
CONTROLLER_ESTOP = "controller/estop"
ERRORS = "errors"
ALIVE = "alive"

SERVICES = ("sim", "controller", "ui")

# Rigs whose name starts with this take recordings republished by `cocarry replay` as the
# secured rig's `replay` role (`services.security`), and no live robot should run on them.
REPLAY_RIG = "replay"

_NAME_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


def check_name(kind: str, name: str) -> str:
    """Validate a rig or service name: 1-64 of letters, digits, '_' and '-'."""
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ValueError(
            f"{kind} name {name!r} is invalid: use 1-64 letters, digits, '_' or '-' "
            "(no '/', '*', '$', '?', '#' or spaces, which zenoh key expressions reserve)"
        )
    return name


def split_key(key: str) -> tuple[str, str] | None:
    """(rig, suffix) of a protocol key `cocarry/<rig>/<suffix>`; None for any other key."""
    root, _, rest = key.partition("/")
    rig, sep, suffix = rest.partition("/")
    if root != ROOT or not sep or not rig:
        return None
    return rig, suffix


def service_of(key: str) -> str | None:
    """The service named by a key `cocarry/<rig>/alive/<service>` or `.../errors/<service>`."""
    parts = split_key(key)
    if parts is None:
        return None
    kind, sep, service = parts[1].partition("/")
    return service if sep and kind in (ALIVE, ERRORS) and service else None


@dataclass(frozen=True)
class RigKeys:
    """The key expressions of one rig."""

    rig: str = DEFAULT_RIG

    def __post_init__(self) -> None:
        check_name("rig", self.rig)

    def key(self, suffix: str) -> str:
        return f"{ROOT}/{self.rig}/{suffix}"

    @property
    def all(self) -> str:
        return f"{ROOT}/{self.rig}/**"

    @property
    def sim_state(self) -> str:
        return self.key(SIM_STATE)

    @property
    def sim_model(self) -> str:
        return self.key(SIM_MODEL)

    @property
    def sim_reset(self) -> str:
        return self.key(SIM_RESET)

    @property
    def sim_pause(self) -> str:
        return self.key(SIM_PAUSE)

    @property
    def robot_command(self) -> str:
        return self.key(ROBOT_COMMAND)

    @property
    def leader_hand(self) -> str:
        return self.key(LEADER_HAND)

    @property
    def controller_telemetry(self) -> str:
        return self.key(CONTROLLER_TELEMETRY)

    @property
    def controller_mode(self) -> str:
        return self.key(CONTROLLER_MODE)

    @property
    def controller_config(self) -> str:
        return self.key(CONTROLLER_CONFIG)

    @property
    def controller_plan(self) -> str:
        return self.key(CONTROLLER_PLAN)

    @property
    def controller_estop(self) -> str:
        return self.key(CONTROLLER_ESTOP)

    def errors(self, service: str = "*") -> str:
        return self.key(f"{ERRORS}/{service}")

    def alive(self, service: str = "*") -> str:
        return self.key(f"{ALIVE}/{service}")

    def suffix_of(self, key: str) -> str:
        """The part of a full key after `cocarry/<rig>/` (the key unchanged if not of this rig)."""
        parts = split_key(key)
        return parts[1] if parts is not None and parts[0] == self.rig else key
