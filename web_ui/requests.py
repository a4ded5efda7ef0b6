"""What the UI's threads hand each other on their inboxes: small frozen values, one class per kind,
matched on type by the loop that drains them (see `web_ui.app` for who owns which inbox).

- `PanelInput`: a person's input in the panel, from viser's callback threads (`SetGrip` goes to
  the leader thread, `Estop` straight to the e-stop worker, the rest to the view loop);
- `Query`: a blocking query the view loop hands the worker, which answers with an `Answer`;
- `LeaderInput`: a drag, a grip, a tab gone, a new start point, for the leader thread;
- `LeaderStatus`: what the leader thread tells the view loop to show (with the arbiter's
  `Refuse` and `MoveGizmo` decisions);
- `StateArrived`, `Liveliness`: zenoh callbacks' samples for the view loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from protocol.messages import SimState
from protocol.vocabulary import Mode

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ReadModel:
    """Query `sim/model`."""


@dataclass(frozen=True)
class ReadConfig:
    """Query `controller/config` (every parameter, unchanged)."""


@dataclass(frozen=True)
class SetMode:
    """Switch the controller's mode (the panel's selector)."""

    mode: Mode


@dataclass(frozen=True)
class SetParam:
    """Set one controller parameter (a number input of the panel)."""

    name: str
    value: float


@dataclass(frozen=True)
class Reset:
    """Reset the simulator to its initial scene (the panel's button)."""


@dataclass(frozen=True)
class Pause:
    """Pause (`paused`) or resume the simulator."""

    paused: bool


@dataclass(frozen=True)
class TogglePause:
    """The panel's pause button: the view loop knows whether that pauses or resumes."""


@dataclass(frozen=True)
class Estop:
    """Engage (`engaged`) or release the controller's safety stop (the panel's E-STOP and Release
    buttons: two buttons, so that pressing E-STOP never releases, whatever the panel last showed)."""

    engaged: bool


@dataclass(frozen=True)
class SetGrip:
    """The grip checkbox changed in tab `client_id`."""

    client_id: int | None
    grip: bool


@dataclass(frozen=True)
class ShowAxis:
    """The plots' axis selector: which planar axis (x, y, yaw) the plots show."""

    axis: str


PanelInput = SetMode | SetParam | Reset | TogglePause | SetGrip | Estop | ShowAxis
Query = ReadModel | ReadConfig | SetMode | SetParam | Reset | Pause | Estop


@dataclass(frozen=True)
class Answer:
    """The worker's reply to `query`: its `value`, or the `error` it raised."""

    query: Query
    value: Any = None
    error: Exception | None = None


@dataclass(frozen=True)
class GizmoEvent:
    """Tab `client_id` dragged the handle's gizmo."""

    client_id: int
    phase: str  # "start" | "update" | "end"
    pos: Vec3  # [m] world
    t: float  # [s] wall clock when viser delivered the event


@dataclass(frozen=True)
class Disconnect:
    """Tab `client_id` went away."""

    client_id: int


@dataclass(frozen=True)
class Home:
    """A reset or a (new) simulator: the leader's handle starts at `pos` again."""

    pos: tuple[float, ...]  # [m] world (x, y, z), as `SimModel.leader_handle_pos`


LeaderInput = GizmoEvent | SetGrip | Disconnect | Home


@dataclass(frozen=True)
class LeaderStatus:
    """The leader thread's state for the panel and the figures, sent when it changes."""

    holder: str  # who leads, in words
    grip: bool
    published: int  # `leader/hand` messages sent


@dataclass(frozen=True)
class StateArrived:
    """A `sim/state` and the wall time it arrived (the drag-latency clock)."""

    wall: float  # [s]
    state: SimState


@dataclass(frozen=True)
class Liveliness:
    """The `alive/<service>` token of `service` went up or down."""

    service: str
    up: bool
