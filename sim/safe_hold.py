"""The posture the simulator's servos hold when the controller's commands stop.

Freezing the last joint targets is safe while both feet are on the floor, but not in single
support: a walk pattern keeps the CoM between the feet (the ZMP, not the CoM, is over the stance
foot), so a robot frozen on one foot tips towards its lifted foot and falls about a second later.
When commands stop in single support, the held targets are kept for `delay` (a short loss, a
loaded machine's late command, is a freeze and nothing more), then the legs' targets are blended
to the standing posture (feet flat side by side, CoM over their midpoint) over `blend_time`: the
lifted foot comes down beside the stance foot before the body has tipped far,
and the robot ends standing on both feet. The arms, torso and head keep their held targets, so
the beam stays where the hands held it. With both feet (or neither) on the floor the held targets
are kept as they are.

A pure object: `SafeHold.begin(q_held, feet_contact)` when the watchdog fires, then
`targets(elapsed)` each tick until commands resume.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

LEG_PREFIX = "leg_"


def smoothstep(s: float) -> float:
    """0 -> 1 with zero slope at both ends (s clipped to [0, 1])."""
    s = min(1.0, max(0.0, s))
    return s * s * (3.0 - 2.0 * s)


class SafeHold:
    """Joint targets [rad] that keep a robot whose commands stopped on its feet."""

    def __init__(self, joint_names: Sequence[str], q_standing: np.ndarray, blend_time: float,
                 delay: float = 0.0) -> None:
        if not blend_time > 0.0:
            raise ValueError(f"blend_time: {blend_time!r} s must be positive")
        if not delay >= 0.0:
            raise ValueError(f"delay: {delay!r} s must be at least 0")
        self.delay = delay
        self._legs = np.array([n.startswith(LEG_PREFIX) for n in joint_names], dtype=bool)
        self._q_standing = np.array(q_standing, dtype=float)
        if self._q_standing.shape != self._legs.shape:
            raise ValueError(f"q_standing: {self._q_standing.shape[0]} values for {len(joint_names)} joints")
        self.blend_time = blend_time
        self._q_held = self._q_standing.copy()
        self.blending = False  # whether the legs go to the standing posture (single support)

    def begin(self, q_held: np.ndarray, feet_contact: Sequence[bool]) -> bool:
        """Commands stopped with targets `q_held` and the feet's contacts `feet_contact`; returns
        whether the legs will be brought to standing (exactly one foot on the floor)."""
        self._q_held = np.array(q_held, dtype=float)
        self.blending = sum(bool(c) for c in feet_contact) == 1
        return self.blending

    def cancel(self) -> None:
        """Commands resumed or the scene was reset: nothing to blend any more."""
        self.blending = False

    def targets(self, elapsed: float) -> np.ndarray:
        """The targets `elapsed` [s] after `begin`."""
        q = self._q_held.copy()
        if self.blending:
            s = smoothstep((elapsed - self.delay) / self.blend_time)
            legs = self._legs
            q[legs] = (1.0 - s) * self._q_held[legs] + s * self._q_standing[legs]
        return q
