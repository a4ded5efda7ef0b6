"""The person at the beam's far end: a smoothed hand target and a human-arm impedance.

Pure numerics (no MuJoCo): the simulator feeds the handle's position and velocity in and applies
the returned force to the beam. Model and parameter sources: `sim.config.LeaderArmCfg`.
Vectors are 3-lists of floats: this runs every control tick, and on 3 elements numpy's per-call
overhead would be most of its cost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sim.config import LeaderArmCfg

Vec3 = list[float]


class LeaderArm:
    """The leader's hand (position, velocity) and the force it applies on the handle.

    The hand follows a reference `p_ref` through a critically damped 2nd-order filter,
    `a = w² (p_ref - p) - 2 w v` with `w = 1/tau`; its force on the handle is
    `F = K (p - p_handle) + D (v - v_handle) + share·m·g·z`, clipped to `max_force` in norm.
    """

    def __init__(self, cfg: LeaderArmCfg, beam_weight: float, p_hand0: Sequence[float]) -> None:
        self.cfg = cfg
        self._K = [float(k) for k in cfg.stiffness]
        self._D = [float(b) for b in cfg.damping]
        self._w = 1.0 / cfg.filter_tau
        self._f_ff = [0.0, 0.0, cfg.weight_share * beam_weight]
        self._p_hand0 = [float(v) for v in p_hand0]
        self.reset()

    def reset(self) -> None:
        """Hand at rest at its initial position, holding the handle, no target yet."""
        self.p_hand: Vec3 = list(self._p_hand0)  # [m] the smoothed hand position, world
        self.v_hand: Vec3 = [0.0, 0.0, 0.0]  # [m/s]
        self.p_ref: Vec3 = list(self._p_hand0)  # [m] where the hand goes: the target, or where it stopped
        self.force: Vec3 = [0.0, 0.0, 0.0]  # [N] the last force applied on the handle
        self.grip = True  # the person holds the handle
        self.active = False  # the last set_target() gave a target

    def place(self, p_hand: Sequence[float]) -> None:
        """Make `p_hand` the hand's initial position (used by `reset()`) and put it there, at rest."""
        self._p_hand0 = [float(v) for v in p_hand]
        self.reset()

    def set_target(
        self,
        pos: Sequence[float] | None,
        grip: bool,
        p_handle: Sequence[float],
        v_handle: Sequence[float],
    ) -> None:
        """New target (finite, world [m]) or None: the hand stops where it is.

        Taking hold again after letting go grasps the handle where it is: the hand is reset onto
        the handle (position and velocity), so gripping adds no spring force, only the feed-forward.
        """
        if grip and not self.grip:
            self.p_hand = [float(v) for v in p_handle]
            self.v_hand = [float(v) for v in v_handle]
            if pos is None:
                self.p_ref = list(self.p_hand)
        self.grip = bool(grip)
        if pos is None:
            if self.active:
                self.p_ref = list(self.p_hand)  # a person who stops, not one who drops the beam
            self.active = False
        else:
            self.p_ref = [float(v) for v in pos]
            self.active = True

    def step(self, dt: float) -> None:
        """Advance the hand filter by `dt` [s] (semi-implicit Euler; w·dt = 0.05 at 200 Hz).

        The hand's lists are replaced, never changed in place: a snapshot may hold them."""
        w = self._w
        kp, kd = w * w * dt, 2.0 * w * dt
        (px, py, pz), (vx, vy, vz), (rx, ry, rz) = self.p_hand, self.v_hand, self.p_ref
        vx += kp * (rx - px) - kd * vx
        vy += kp * (ry - py) - kd * vy
        vz += kp * (rz - pz) - kd * vz
        self.v_hand = [vx, vy, vz]
        self.p_hand = [px + vx * dt, py + vy * dt, pz + vz * dt]

    def compute_force(self, p_handle: Sequence[float], v_handle: Sequence[float]) -> Vec3:
        """The force on the handle [N, world] (also kept in `force`); zero when not gripping."""
        if not self.grip:
            self.force = [0.0, 0.0, 0.0]
            return self.force
        (kx, ky, kz), (dx, dy, dz), (_, _, fz) = self._K, self._D, self._f_ff
        (px, py, pz), (vx, vy, vz) = self.p_hand, self.v_hand
        hx, hy, hz = p_handle
        ux, uy, uz = v_handle
        f = [
            kx * (px - hx) + dx * (vx - ux),
            ky * (py - hy) + dy * (vy - uy),
            kz * (pz - hz) + dz * (vz - uz) + fz,
        ]
        norm = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        if norm > self.cfg.max_force:
            s = self.cfg.max_force / norm
            f = [s * c for c in f]
        self.force = f
        return f
