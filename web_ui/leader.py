"""Who leads from the browser, and what the UI publishes on `leader/hand`. Pure: no viser, no zenoh.

Rules (one person leads at a time):
- The first tab to start dragging the handle owns it until its drag ends or it disconnects; a drag
  from another tab meanwhile is refused (its gizmo snaps back to the held target).
- From its first accepted drag on, a tab *holds* the handle: the person's hand stays on the beam at
  the last target, and the UI re-sends that target every `hold_period` even while the mouse is
  still, so the simulator's staleness rule never fires while someone holds the handle. Another tab
  takes over the hold by dragging once the owner's drag has ended.
- The grip flag (let go / take hold again) is sent with every target.
- When the holding tab disconnects, sending stops: the simulated leader then holds still.
- `home(pos)` (a reset, a new simulator) drops the hold and moves the target back to the start.

Drag targets carry the wall time of the browser's event as `t`, so the simulator's echoed
`leader_stamp` measures drag-to-simulator latency; hold re-sends carry the time they are sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

DRAG = "drag"
HOLD = "hold"


@dataclass(frozen=True)
class Publish:
    """Send `leader/hand` now."""

    pos: Vec3
    grip: bool
    t: float  # [s] wall clock: the drag event's time, or the send time of a hold re-send
    kind: str  # DRAG | HOLD


@dataclass(frozen=True)
class Refuse:
    """Snap `client_id`'s gizmo back to `pos` and tell it why."""

    client_id: int
    pos: Vec3
    reason: str


@dataclass(frozen=True)
class MoveGizmo:
    """Put the (shared) gizmo at `pos`: the target changed without a drag."""

    pos: Vec3


Action = Publish | Refuse | MoveGizmo


def _vec3(p) -> Vec3:
    x, y, z = (float(v) for v in p)
    return (x, y, z)


class HandleArbiter:
    """Ownership of the leader handle among browser tabs, and the `leader/hand` send policy."""

    def __init__(self, home: Vec3, hold_period: float = 1.0 / 30.0) -> None:
        self.target: Vec3 = _vec3(home)
        self.grip = True
        self.owner: int | None = None  # the tab dragging now
        self.holder: int | None = None  # the tab whose hand is on the handle (sending while set)
        self.hold_period = hold_period  # [s] re-send period while held
        self.last_sent = -math.inf  # [s] wall time of the last Publish
        self.last_drag = -math.inf  # [s] wall time of the last accepted drag event

    def _publish(self, t: float, kind: str) -> Publish:
        self.last_sent = t
        return Publish(self.target, self.grip, t, kind)

    def _refusal(self, client_id: int) -> Refuse:
        return Refuse(client_id, self.target,
                      f"another browser tab (#{self.owner}) is leading: watch, or wait until it lets go "
                      "of the handle")

    def drag(self, client_id: int, phase: str, pos, t: float) -> list[Action]:
        """A gizmo event ("start" | "update" | "end") from `client_id` at wall time `t`."""
        if self.owner is not None and self.owner != client_id:
            return [self._refusal(client_id)]
        if phase == "end" and self.owner is None:
            return []  # the end of a drag that was refused, or already released
        self.owner = None if phase == "end" else client_id
        self.holder = client_id
        self.target = _vec3(pos)
        self.last_drag = t
        return [self._publish(t, DRAG)]

    def set_grip(self, client_id: int | None, grip: bool, t: float) -> list[Action]:
        """The grip checkbox changed (from `client_id`, None when set by the program)."""
        if client_id is not None and self.owner is not None and self.owner != client_id:
            return [self._refusal(client_id)]
        self.grip = bool(grip)
        if client_id is not None and self.holder is None:
            self.holder = client_id
        if self.holder is None:
            return []
        return [self._publish(t, DRAG)]

    def disconnect(self, client_id: int) -> list[Action]:
        """A tab went away: if it held the handle, stop sending."""
        if self.owner == client_id:
            self.owner = None
        if self.holder == client_id:
            self.holder = None
        return []

    def home(self, pos) -> list[Action]:
        """Back to the start (reset, new simulator): drop the hold and move the target."""
        self.owner = None
        self.holder = None
        self.target = _vec3(pos)
        return [MoveGizmo(self.target)]

    def follow(self, sim_target, t: float, tolerance: float = 0.03, quiet: float = 1.0) -> list[Action]:
        """Nobody holds the handle: keep the gizmo where the simulated hand is (after a reset or a
        restart of the simulator), once it is `tolerance` [m] away and no drag for `quiet` [s]."""
        if self.holder is not None or self.owner is not None or t - self.last_drag < quiet:
            return []
        p = _vec3(sim_target)
        if math.dist(p, self.target) <= tolerance:
            return []
        self.target = p
        return [MoveGizmo(p)]

    def next_due(self) -> float:
        """[s] when `tick` will next re-send (inf while nobody holds the handle)."""
        return self.last_sent + self.hold_period if self.holder is not None else math.inf

    def tick(self, t: float) -> list[Action]:
        """Re-send the held target when `hold_period` has passed since the last send (to 1 ms: a
        loop that wakes at `next_due` must not miss it by a rounding error and wait a period more)."""
        if self.holder is None or t < self.next_due() - 1e-3:
            return []
        return [self._publish(t, HOLD)]

    def describe(self) -> str:
        """One line for the panel: who leads."""
        if self.owner is not None:
            return f"tab #{self.owner} is dragging"
        if self.holder is not None:
            return f"tab #{self.holder} holds the handle" + ("" if self.grip else " (let go)")
        return "free: drag the handle to lead"
