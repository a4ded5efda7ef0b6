"""The posture the simulator's servos hold when the controller's commands stop.

Freezing the last joint targets is safe while both feet are on the floor, but not in single
support: a walk pattern keeps the CoM between the feet (the ZMP, not the CoM, is over the stance
foot), so a robot frozen on one foot tips towards its lifted foot and falls about a second later.
When commands stop in single support, the held targets are kept for `delay` (a short loss, a
loaded machine's late command, is a freeze and nothing more), then the legs' targets are blended
over `blend_time` to a posture on both feet: the lifted foot comes down before the body has
tipped far, and the robot ends standing on both feet. The arms, torso and head keep their held
targets, so the beam stays where the hands held it. With both feet (or neither) on the floor the
held targets are kept as they are.

Without `CaptureSteps` that posture is the standing one, feet flat side by side and the CoM over
their midpoint. A brisk walk's momentum tips that over (at 0.4 m/s 3 of 16 cuts fell, across
the phases of single support): it takes a step. With them it is a **capture step**: the lifted
foot lands `stride` ahead of the stance foot along the body's heading (behind when negative),
the CoM over their midpoint, through a posture with the swing foot lifted (`lift`) half-way
through the blend, so that a foot that has only just left the floor does not land early and
short. The caller chooses the stride from the body's motion (`capture_stride`): the midpoint
on the linear inverted pendulum's capture point, where the CoM comes to rest over the feet.
The postures are solved once (`sim.Simulator.capture_steps`) on a grid of strides and
interpolated in joint space between them.

A pure object: `SafeHold.begin(q_held, feet_contact, stride)` when the watchdog fires, then
`targets(elapsed)` each tick until commands resume.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

LEG_PREFIX = "leg_"
SIDES = ("left", "right")
# The stride puts the midpoint of the feet on the capture point: twice the capture point's
# distance ahead of the stance foot.
CAPTURE_GAIN = 2.0


def capture_stride(com_xy: Sequence[float], v_com_xy: Sequence[float], stance_xy: Sequence[float], heading: float,
                   com_height: float, gravity: float = 9.81) -> float:
    """The stride [m] along `heading` [rad] (world yaw) from the stance sole at `stance_xy` [m] that
    puts the feet's midpoint on the capture point ξ = c + ċ/ω of the linear inverted pendulum
    (CoM c, velocity ċ [m, m/s], world; ω = sqrt(g / com_height)): CAPTURE_GAIN·(ξ - stance)·h."""
    omega = math.sqrt(gravity / com_height)
    h = np.array([math.cos(heading), math.sin(heading)])
    xi = np.asarray(com_xy, dtype=float)[:2] + np.asarray(v_com_xy, dtype=float)[:2] / omega
    return CAPTURE_GAIN * float((xi - np.asarray(stance_xy, dtype=float)[:2]) @ h)


@dataclass(frozen=True)
class CaptureSteps:
    """Joint targets [rad] (the model's joint order) of capture steps, per swing foot ("left",
    "right"): for each stride of `strides` [m] (increasing; the swing sole that far ahead of the
    stance sole, negative behind) the posture it lands in (`land`: both soles flat, CoM over their
    midpoint) and the one it passes through (`lift`: the swing sole `lift` [m] up)."""

    strides: np.ndarray  # [m] (n,)
    land: Mapping[str, np.ndarray]  # swing side -> (n, joints)
    lift: Mapping[str, np.ndarray]  # swing side -> (n, joints)

    def __post_init__(self) -> None:
        n = len(self.strides)
        if n < 2 or np.any(np.diff(self.strides) <= 0.0):
            raise ValueError(f"strides: {list(self.strides)} must be at least two, increasing")
        for name, table in (("land", self.land), ("lift", self.lift)):
            for side in SIDES:
                if np.shape(table[side])[0] != n:
                    raise ValueError(f"{name}[{side!r}]: {np.shape(table[side])[0]} postures for {n} strides")

    def clip(self, stride: float) -> float:
        """`stride` [m] clipped to the grid's range."""
        return min(max(float(stride), float(self.strides[0])), float(self.strides[-1]))

    def postures(self, swing: str, stride: float) -> tuple[np.ndarray, np.ndarray]:
        """(lift, land) for the `swing` foot at `stride` [m], clipped to the grid and interpolated
        linearly between its two nearest strides."""
        g = self.strides
        d = self.clip(stride)
        i = min(int(np.searchsorted(g, d, side="right")) - 1, len(g) - 2)
        f = (d - g[i]) / (g[i + 1] - g[i])
        lift, land = self.lift[swing], self.land[swing]
        return (1.0 - f) * lift[i] + f * lift[i + 1], (1.0 - f) * land[i] + f * land[i + 1]


def smoothstep(s: float) -> float:
    """0 -> 1 with zero slope at both ends (s clipped to [0, 1])."""
    s = min(1.0, max(0.0, s))
    return s * s * (3.0 - 2.0 * s)


class SafeHold:
    """Joint targets [rad] that keep a robot whose commands stopped on its feet."""

    def __init__(self, joint_names: Sequence[str], q_standing: np.ndarray, blend_time: float,
                 delay: float = 0.0, captures: CaptureSteps | None = None) -> None:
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
        self.captures = captures
        self._q_held = self._q_standing.copy()
        self._q_land = self._q_standing
        self._q_lift: np.ndarray | None = None
        self.blending = False  # whether the legs go to a posture on both feet (single support)
        self.stride: float | None = None  # [m] the capture step's, while blending with one

    def begin(self, q_held: np.ndarray, feet_contact: Sequence[bool], stride: float | None = None) -> bool:
        """Commands stopped with targets `q_held` and the feet's contacts `feet_contact` (left,
        right); returns whether the legs will be brought onto both feet (exactly one foot on the
        floor): by a capture step of `stride` [m] (`capture_stride`) given `CaptureSteps` and a
        stride, else to the standing posture."""
        self._q_held = np.array(q_held, dtype=float)
        self.blending = sum(bool(c) for c in feet_contact) == 1
        self._q_land, self._q_lift, self.stride = self._q_standing, None, None
        if self.blending and self.captures is not None and stride is not None and math.isfinite(stride):
            swing = SIDES[1] if feet_contact[0] else SIDES[0]
            self._q_lift, self._q_land = self.captures.postures(swing, stride)
            self.stride = self.captures.clip(stride)
        return self.blending

    def cancel(self) -> None:
        """Commands resumed or the scene was reset: nothing to blend any more."""
        self.blending = False

    def targets(self, elapsed: float) -> np.ndarray:
        """The targets `elapsed` [s] after `begin`."""
        q = self._q_held.copy()
        if not self.blending:
            return q
        legs = self._legs
        u = (elapsed - self.delay) / self.blend_time
        if self._q_lift is None:
            a, b, s = self._q_held, self._q_land, smoothstep(u)
        elif u < 0.5:  # up and across to the lifted posture, then down onto the landing one
            a, b, s = self._q_held, self._q_lift, smoothstep(2.0 * u)
        else:
            a, b, s = self._q_lift, self._q_land, smoothstep(2.0 * u - 1.0)
        q[legs] = (1.0 - s) * a[legs] + s * b[legs]
        return q
