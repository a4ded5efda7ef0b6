"""Trajectory-referenced admittance of Section III, eqs. (1)-(4), on the three world axes.

Sign conventions (world frame, SI units):

- ``F_meas_world`` is what the wire carries: the sum of the force parts of the two wrist wrenches,
  each the force applied BY a robot hand ON the beam. When the robot holds the beam still it is
  about (0, 0, +m·g).
- The force the object (and through it the partner) applies on the hands is ``-F_meas_world``.
- ``F`` of eq. (1) is the force the manipulator applies on the object: F = -b ẋ + k(x_0 - x).

The hands render the dynamics of an inertia m_r, eq. (2) with the partner's force added:
m_r ẍ = -b ẋ + k(x_0 - x) + F_h,  F_h = -F_meas_world + m·g·e_z, where m is the robot's share of
the object (estimated from the held load) and m_r = `inertia_factor`·m (the paper renders m
itself; see `AdmittanceCfg.inertia_factor` for why the hands render more), the weight term
cancelling the static load so that z holds still at rest. In standalone mode (F_h = 0) and with
x_0 from eq. (3) (with m_r), the error x - x_d obeys eq. (4) with m_r.
"""

from __future__ import annotations

import numpy as np

from control.config import AdmittanceCfg


def impedance_force(x, xdot, x_0, k, b):
    """Eq. (1): force F = -b ẋ + k(x_0 - x) the manipulator applies on the object [N]."""
    return -np.asarray(b) * xdot + np.asarray(k) * (np.asarray(x_0) - x)


def equilibrium_trajectory(x_d, v_d, a_d, m, k, b):
    """Eq. (3): x_0 = (m ẍ_d + b ẋ_d + k x_d) / k, elementwise [m]."""
    return np.asarray(x_d) + (m * np.asarray(a_d) + np.asarray(b) * v_d) / np.asarray(k)


def _expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring of a degree-18 Taylor series."""
    norm = np.linalg.norm(M, 1)
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    A = M / 2.0**squarings
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for n in range(1, 19):
        term = term @ A / n
        E = E + term
    for _ in range(squarings):
        E = E @ E
    return E


def discretize(m: float, k: float, b: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of one axis of eq. (2), stable for any dt > 0.

    State s = (x, ẋ), input u = k x_0 + F_h [N] held over the step: s⁺ = Φ s + Γ u.
    """
    M = np.zeros((3, 3))
    M[0, 1] = 1.0
    M[1, 0] = -k / m
    M[1, 1] = -b / m
    M[1, 2] = 1.0 / m
    E = _expm(M * dt)
    return E[:2, :2], E[:2, 2]


class Admittance:
    """Hands' commanded trajectory x, ẋ [m, m/s] (world) from eq. (2), integrated exactly per step.

    After `reset` without a mass, the first ``cfg.mass_samples`` calls of `step` hold the hands
    still and average the vertical part of F_meas_world to estimate m = mean(F_z)/g (floored at
    ``cfg.m_min``); `estimating` is true meanwhile.
    """

    def __init__(self, cfg: AdmittanceCfg):
        self.cfg = cfg
        self.reset(np.zeros(3))

    @property
    def k(self) -> np.ndarray:
        """Stiffness per world axis [N/m]."""
        return np.array([self.cfg.k_xy, self.cfg.k_xy, self.cfg.k_z])

    @property
    def b(self) -> np.ndarray:
        """Damping per world axis [N·s/m]."""
        return np.array([self.cfg.b_xy, self.cfg.b_xy, self.cfg.b_z])

    @property
    def x(self) -> np.ndarray:
        return self._x.copy()

    @property
    def xdot(self) -> np.ndarray:
        return self._xdot.copy()

    @property
    def m(self) -> float | None:
        """The robot's share of the object mass [kg]; None while it is being estimated."""
        return self._m

    @property
    def m_rendered(self) -> float | None:
        """The inertia the hands render in eqs. (2)-(3) [kg]: `inertia_factor` times the share m;
        None while m is being estimated."""
        return None if self._m is None else self._m * self.cfg.inertia_factor

    @property
    def estimating(self) -> bool:
        return self._m is None

    def reset(self, x_world, xdot_world=(0.0, 0.0, 0.0), m: float | None = None) -> None:
        """Restart from x, ẋ; with `m` None, estimate m from the next samples (or use m_default)."""
        self.set_state(x_world, xdot_world)
        self._F_z_sum = 0.0
        self._F_z_count = 0
        if m is None and self.cfg.mass_samples == 0:
            m = self.cfg.m_default
        self._m = None if m is None else max(float(m), self.cfg.m_min)
        self._disc_key: tuple | None = None
        self._disc: list[tuple[np.ndarray, np.ndarray]] = []

    def set_state(self, x_world, xdot_world) -> None:
        """Overwrite x and ẋ (world) [m, m/s]."""
        self._x = np.array(x_world, dtype=float).reshape(3)
        self._xdot = np.array(xdot_world, dtype=float).reshape(3)

    def clamp(self, x_min_world, x_max_world) -> np.ndarray:
        """Anti-windup: project x into [x_min, x_max] per axis and zero ẋ where it points outward.

        Returns the per-axis mask of the bounds that are active. Bounds may be ±inf.
        """
        lo = np.asarray(x_min_world, dtype=float)
        hi = np.asarray(x_max_world, dtype=float)
        at_lo = self._x <= lo
        at_hi = self._x >= hi
        self._x = np.clip(self._x, lo, hi)
        self._xdot[(at_lo & (self._xdot < 0)) | (at_hi & (self._xdot > 0))] = 0.0
        return at_lo | at_hi

    def force(self, x_0_world) -> np.ndarray:
        """Eq. (1) at the current state: force the hands apply on the object [N] (world)."""
        return impedance_force(self._x, self._xdot, x_0_world, self.k, self.b)

    def step(self, F_meas_world, x_0_world, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance eq. (2) by dt with x_0 and F_meas held over the step; returns copies of (x, ẋ)."""
        F_meas = np.asarray(F_meas_world, dtype=float).reshape(3)
        if self._m is None:
            self._F_z_sum += F_meas[2]
            self._F_z_count += 1
            if self._F_z_count >= self.cfg.mass_samples:
                self._m = max(self._F_z_sum / self._F_z_count / self.cfg.g, self.cfg.m_min)
            return self.x, self.xdot
        m = self._m * self.cfg.inertia_factor  # the rendered inertia; the weight is the share's
        F_h = -F_meas + np.array([0.0, 0.0, self._m * self.cfg.g])
        k, b = self.k, self.b
        u = k * np.asarray(x_0_world, dtype=float) + F_h
        key = (m, tuple(k), tuple(b), dt)
        if key != self._disc_key:
            self._disc_key = key
            self._disc = [discretize(m, k[i], b[i], dt) for i in range(3)]
        for i, (Phi, Gamma) in enumerate(self._disc):
            self._x[i], self._xdot[i] = Phi @ np.array([self._x[i], self._xdot[i]]) + Gamma * u[i]
        return self.x, self.xdot
