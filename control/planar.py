"""The law and the intention in the plane (issue 14): yaw about the vertical beside x and y.

The paper's trajectory-referenced admittance, eqs. (1)-(4), runs on each planar degree of freedom
of the object: x and y on the ground (`law.AdmittanceController`, the y axis through its cross
planner) and the yaw ψ of the hands' grasp about the vertical (`YawLaw`, here), driven by the
moment about the vertical of the wrist wrenches (`yaw_moment`). Sign conventions are those of
`control.admittance`: M_meas is the moment BY the hands ON the object, the partner's is
M_h = -M_meas (no weight term: the weight has no moment about the vertical), and
I ψ̈ = -b_ψ ψ̇ + k_ψ (ψ_0 - ψ) + M_h, eq. (2) about the vertical.

Intention: one follower FSM per world axis (x, y) and one on the yaw rate, each the paper's
four-state machine of Section IV-B on its own scalar (`planners.FollowerPlanner`), rather than
one FSM on the speed along the current direction of travel plus one on yaw rate. The reasons:
on a straight leader along the robot's initial heading the x FSM is exactly the 1-DoF paper
core (the y and yaw FSMs stay in state 0 while there is no lateral force, so the paper task's
figures are those of the 1-DoF law); the world axes do not rotate, so no filtered velocity, no
sampled V, no primitive and no eq. (3) state needs re-expressing in a turning frame (a travel
FSM's direction of travel is itself a noisy estimate, undefined at a standstill and flipping at a
reversal); and with k and b the same on x and y (`AdmittanceCfg.k_xy`, `b_xy`) the law in the
world frame is the same law in any rotated frame. The cost: a path along neither world axis runs
two FSMs whose speeds change along the path (a circle starts, brakes and reverses each of them
twice a turn, each seen as the paper's start, stop and move-back are), while the walker turns
the body to face the beam whichever FSM moves it (`control.carry`).

Yaw gains (`AdmittanceCfg.k_yaw`, `b_yaw`, `yaw_arm`): the partner holds the beam at
`yaw_arm` (the beam's length, 1.8 m) from the robot's grasp, so a lateral force F there is a
moment F·L about the grasp, and a yaw rate ψ̇ moves their hand sideways at L·ψ̇. The yaw law
feels to the partner like the translational one when k_ψ = k_xy·L² and b_ψ = b_xy·L²
(40 N/m·(1.8 m)² = 130 N·m/rad, 85 N·s/m·(1.8 m)² = 275 N·m·s/rad), and its inertia is the
one the hands render along x (`inertia_factor` times the robot's share m) at that arm, I =
inertia_factor·m·L² (the same time constant and natural frequency as x). The yaw FSM's
thresholds are the follower's speeds at the partner's hand, v/L (`yaw_follower_cfg`): a start
at 0.05 m/s sideways at the handle is 0.028 rad/s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from control.admittance import discretize, equilibrium_trajectory
from control.config import AdmittanceCfg, FollowerCfg
from control.law import AxisOutput
from control.planners import Planner, PlannerObs, PlanOutput, ShiftablePlanner
from protocol.vocabulary import FsmState

FloatVec = Sequence[float] | np.ndarray


def yaw_moment(wrench_left: FloatVec, wrench_right: FloatVec, p_left: FloatVec, p_right: FloatVec) -> float:
    """The moment about the vertical [N·m] BY the hands ON the object, about the vertical through
    the midpoint of the wrenches' reference points p_left, p_right [m] (world).

    Each wrench is (force [N], torque [N·m] about its own reference point), world frame:
    M_z = Σ τ_z + (r × f)_z with r the reference point minus the midpoint."""
    pl, pr = np.asarray(p_left, dtype=float), np.asarray(p_right, dtype=float)
    mid = 0.5 * (pl + pr)
    M = 0.0
    for w, p in ((wrench_left, pl), (wrench_right, pr)):
        r = p - mid
        M += float(w[5]) + float(r[0] * w[1] - r[1] * w[0])
    return M


def yaw_follower_cfg(follower: FollowerCfg, arm: float) -> FollowerCfg:
    """The follower's speed thresholds seen at the partner's hand, `arm` [m] from the grasp: every
    speed of `follower` [m/s] divided by the arm gives the yaw FSM's [rad/s]."""
    speeds = ("V_default", "V_max", "v_start", "v_reverse", "v_brake")
    yaw = {name: getattr(follower, name) / arm for name in speeds}
    if follower.brisk_pace is not None:
        yaw["brisk_pace"] = follower.brisk_pace / arm
    return dataclasses.replace(follower, **yaw)


def wrap_angle(a: float) -> float:
    """a [rad] wrapped into [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def R_z2(theta: float) -> np.ndarray:
    """The 2x2 rotation by theta [rad] about the vertical."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


class YawLaw:
    """Eq. (2) about the vertical, a planner on ψ and eq. (3): the yaw ψ [rad] of the hands' grasp.

    `step` integrates eq. (2) exactly over dt (`admittance.discretize`, I =
    inertia_factor·m·yaw_arm²), clamps ψ to the reach (anti-windup, as on x: the planner then
    sees the rate the unclamped hands would take, (M_h + k_ψ(ψ_0 - ψ))/b_ψ), steps the planner,
    and gives ψ_0 by eq. (3) or the planner's override."""

    def __init__(self, cfg: AdmittanceCfg, planner: Planner):
        self.cfg = cfg
        self.planner = planner
        self.reset(0.0)

    def reset(self, psi: float) -> None:
        """At rest at ψ [rad]; the planner starts there."""
        self.psi, self.psi_dot = float(psi), 0.0
        self.psi_0 = float(psi)
        self._last = PlanOutput(x_d=self.psi, v_d=0.0, a_d=0.0, X=self.psi, V=0.0)
        self.planner.reset(self.psi)
        self._disc_key: tuple | None = None
        self._disc: tuple[np.ndarray, np.ndarray] | None = None
        self._reach: tuple[float, float] | None = None  # the reach of the last step [rad]

    def _clamp(self, reach: tuple[float, float], dt: float) -> bool:
        """Anti-windup: ψ into the reach, which turns with the body; at a bound the grasp turns
        with it rather than against it (ψ̇ outward relative to the bound becomes the bound's
        rate). Returns whether a bound is active."""
        lo, hi = reach
        if lo < self.psi < hi:
            return False
        prev = self._reach if self._reach is not None else reach
        i = 0 if self.psi <= lo else 1
        rate = (reach[i] - prev[i]) / dt
        if (self.psi_dot - rate) * (1.0 if i else -1.0) > 0.0:
            self.psi_dot = rate
        self.psi = reach[i]
        return True

    def set_planner(self, planner: Planner) -> None:
        """Switch planners; the new one starts from the current ψ_d, its rate and acceleration."""
        planner.reset(self._last.x_d, self._last.v_d, self._last.a_d)
        self.planner = planner

    def planner_state(self) -> FsmState | None:
        """The yaw planner's FSM state after the last step (None for a planner without one)."""
        return self._last.fsm_state

    def inertia(self, m: float) -> float:
        """I = inertia_factor·m·yaw_arm² [kg·m²]: the inertia the hands render along x and y (the
        robot's share m [kg] of the object times `inertia_factor`) at the partner's arm."""
        return m * self.cfg.inertia_factor * self.cfg.yaw_arm**2

    def step(self, M_meas: float, m: float | None, dt: float, reach: tuple[float, float] | None = None,
             hold: bool = False) -> AxisOutput:
        """One tick of dt [s] from M_meas [N·m] (hands on object); m None (being estimated) holds ψ.

        `reach` is an optional (ψ_min, ψ_max) [rad] for the grasp's yaw."""
        cfg = self.cfg
        k, b = cfg.k_yaw, cfg.b_yaw
        M_h = -float(M_meas)
        saturated = False
        if m is None:
            plan = self._last
        else:
            I = self.inertia(m)
            key = (I, k, b, dt)
            if key != self._disc_key or self._disc is None:
                self._disc_key, self._disc = key, discretize(I, k, b, dt)
            Phi, Gamma = self._disc
            self.psi, self.psi_dot = (float(v) for v in Phi @ np.array([self.psi, self.psi_dot])
                                      + Gamma * (k * self.psi_0 + M_h))
            if reach is not None:
                saturated = self._clamp(reach, dt)
            self._reach = reach
            v_free = (M_h + k * (self.psi_0 - self.psi)) / b if saturated else None
            plan = self.planner.step(PlannerObs(self.psi, self.psi_dot, float(M_meas), saturated, hold, v_free), dt)
            if reach is not None and not reach[0] <= plan.x_d <= reach[1] and isinstance(self.planner,
                                                                                        ShiftablePlanner):
                plan = self.planner.shift_x_d(min(max(plan.x_d, reach[0]), reach[1]) - plan.x_d)
            self._last = plan
        if plan.x_0 is not None:
            self.psi_0 = plan.x_0
        elif m is not None:
            self.psi_0 = float(equilibrium_trajectory(plan.x_d, plan.v_d, plan.a_d, self.inertia(m), k, b))  # eq. (3)
        return AxisOutput(
            x=self.psi, x_d=plan.x_d, x_0=self.psi_0, X=plan.X, v=self.psi_dot,
            v_object=self.psi_dot if plan.v_fsm is None or m is None else plan.v_fsm,
            v_d=plan.v_d, V=plan.V, F=-b * self.psi_dot + k * (self.psi_0 - self.psi),  # eq. (1)
            fsm=plan.fsm_state, saturated=saturated, events=() if m is None else plan.events,
        )
