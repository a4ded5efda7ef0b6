"""The controller's pure core: admittance (eqs. (1)-(2)) + a planner + eq. (3), one tick at a time.

The planner plans along the transport axis `a` (a unit world vector set at `reset`); the desired
position across it stays at the hands' initial position. Per tick, with x_0 held from the previous
tick (zero-order hold, so x trails a ramp x_d by about dt/2):

1. the admittance integrates eq. (2) over dt from the measured wrist forces;
2. the hands are clamped to the optional reach box (anti-windup), which marks the tick saturated;
   the planner then sees, instead of the clamped ẋ (zero outward, which says nothing about the
   partner), the velocity the unclamped hands would take: eq. (2) without its inertia term,
   b·v_free = F_h + k(x_0 - x), with x_0 held from the previous tick. Along the transport axis
   (a world axis) saturation is one continuous state: the hands ride the limit, x at the bound
   and ẋ the bound's own velocity (the box moves with the walking body), until v_free points
   inside relative to the bound by more than `AdmittanceCfg.v_release`. Zeroing ẋ at a moving
   bound instead, and releasing whenever the bound outruns the hands for a tick, makes x, ẋ and
   F chatter at tick rate while a partner pulls the hands against their reach;
3. the planner steps from the new x, ẋ; with a reach box and an axis along a world axis, x_d is
   kept inside the box too (a `ShiftablePlanner`): a plan that runs ahead of the hands'
   reach would otherwise leave a lasting k·(x_d - x) force once the motion is over;
4. eq. (3) (or the planner's override) gives x_0.

Everything reported is at the tick's end time t. Planners can be switched at any tick
(Section III-C): the new planner starts from the current x_d, v_d, a_d, so x_d does not jump.

In the plane (`set_cross_planner`, issue 14) a second planner plans the world axis across `a` on
the ground, n = e_z × a, the same way: eq. (2) already runs on every world axis, and the cross
planner's plan replaces the held desired position across the axis in eq. (3). Saturation across
is the clamp's (no riding of a moving bound there). Without a cross planner nothing changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.admittance import Admittance, equilibrium_trajectory, impedance_force
from control.config import ControllerCfg
from control.fsm import FsmEvent
from control.planners import FollowerPlanner, Planner, PlannerObs, PlanOutput, ShiftablePlanner
from protocol.vocabulary import FsmState, Mode

# An axis component below this does not count the reach bound on that world axis as saturating the
# transport motion.
_AXIS_EPS = 1e-6


@dataclass(frozen=True)
class LawOutput:
    """One tick of the control law: scalars along the transport axis, plus the hands' command."""

    t: float  # [s] since reset
    x: float  # hands (object) position [m]
    x_d: float  # desired position [m]
    x_0: float  # equilibrium position [m]
    X: float  # primitives trajectory, integral of V [m]
    v: float  # hands velocity [m/s]
    # The object velocity the planner saw [m/s]: the follower FSM's (low-passed; while saturated,
    # that of the unclamped hands), else v
    v_object: float
    v_d: float  # desired velocity [m/s]
    V: float  # primitive velocity [m/s]
    F: float  # eq. (1): force the robot applies on the object [N]
    F_passive: float  # -b·v, the force of a passive damper (Fig. 7) [N]
    fsm: FsmState | None  # follower FSM state, None for the other planners
    planner: Mode  # the mode of the planner that planned this tick
    saturated: bool  # hands clamped to the reach box along the axis this tick
    estimating: bool  # still estimating m; the hands are held still
    m: float  # robot's share of the object mass [kg], nan while estimating
    x_world: np.ndarray  # (3,) hands' commanded position for IK [m]
    events: tuple[FsmEvent, ...]
    cross: AxisOutput | None = None  # the axis across `a` on the ground, with a cross planner


@dataclass(frozen=True)
class AxisOutput:
    """One tick of the law on one more planar axis (across the transport axis, or yaw)."""

    x: float  # [m] or [rad]
    x_d: float
    x_0: float
    X: float
    v: float  # [m/s] or [rad/s]
    v_object: float  # what the planner's FSM saw (see `LawOutput.v_object`)
    v_d: float
    V: float
    F: float  # eq. (1) on this axis: [N] or [N·m]
    fsm: FsmState | None
    saturated: bool
    events: tuple[FsmEvent, ...]


class AdmittanceController:
    """Admittance + planner + eq. (3), switching planners without a jump in x_d."""

    def __init__(self, cfg: ControllerCfg, planner: Planner | None = None):
        self.cfg = cfg
        self.admittance = Admittance(cfg.admittance)
        self.planner: Planner = planner or FollowerPlanner(cfg.follower, cfg.primitive)
        self.reset(np.zeros(3))

    def reset(self, x_world, axis=(1.0, 0.0, 0.0), m: float | None = None) -> None:
        """Start at rest at the hands' position x_world [m] with the transport axis `axis` (world).

        With m None, m is estimated from the first samples (AdmittanceCfg.mass_samples).
        """
        a = np.asarray(axis, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < _AXIS_EPS:
            raise ValueError(f"axis={axis!r}: must be a nonzero, finite 3-vector")
        self.axis = a / np.linalg.norm(a)
        self.admittance.reset(x_world, m=m)
        x = self.admittance.x
        s = float(self.axis @ x)
        self._x_perp = x - s * self.axis  # held desired position across the axis [m]
        self.t = 0.0
        self._last = PlanOutput(x_d=s, v_d=0.0, a_d=0.0, X=s, V=0.0)
        self.planner.reset(s)
        self._x_0_world = x
        self._sat_side = 0  # +1 at the reach box's far bound along the axis, -1 at its near one, 0 free
        self._bounds: tuple[float, float] | None = None  # the box along the axis at the last tick [m]
        self.n_axis = np.array([-self.axis[1], self.axis[0], 0.0])  # across the axis on the ground
        self.cross: Planner | None = None
        self._last_cross = PlanOutput(x_d=float(self.n_axis @ x), v_d=0.0, a_d=0.0, X=float(self.n_axis @ x), V=0.0)

    def set_cross_planner(self, planner: Planner | None) -> None:
        """Plan the axis across `a` too (None: hold it, the 1-DoF law); the new planner starts from
        the current cross x_d, v_d, a_d."""
        if planner is not None:
            c = self._last_cross
            planner.reset(c.x_d, c.v_d, c.a_d)
        self.cross = planner

    def set_planner(self, planner: Planner) -> None:
        """Switch planners; the new one starts from the current x_d, v_d, a_d (Section III-C)."""
        planner.reset(self._last.x_d, self._last.v_d, self._last.a_d)
        self.planner = planner

    def set_cfg(self, cfg: ControllerCfg) -> None:
        """Use new settings from the next tick on, keeping every state (the plan goes on)."""
        self.cfg = cfg
        self.admittance.cfg = cfg.admittance
        self.planner.set_cfg(cfg)
        if self.cross is not None:
            self.cross.set_cfg(cfg)

    def _axis_bounds(self, lo_world, hi_world) -> tuple[float, float] | None:
        """The reach box's range along the axis, when the axis is a world axis (else None)."""
        i = int(np.argmax(np.abs(self.axis)))
        if abs(abs(self.axis[i]) - 1.0) > _AXIS_EPS:
            return None
        lo, hi = float(np.asarray(lo_world)[i]), float(np.asarray(hi_world)[i])
        return (lo, hi) if self.axis[i] > 0 else (-hi, -lo)

    def _ride_bound(self, s_free: float, F_axis: float, bounds: tuple[float, float], hit: bool,
                    dt: float) -> bool:
        """Keep the hands on the reach bound along the axis while the partner holds them there.

        `s_free` is the hands' position along the axis before the clamp, `hit` whether the clamp
        found them beyond the box along the axis. While saturated, puts the admittance's state on
        the bound (x there, ẋ the bound's velocity); returns whether it is saturated.
        """
        adm, a = self.admittance, self.axis
        prev = self._bounds if self._bounds is not None else bounds
        side = self._sat_side
        if side == 0 and hit:
            side = 1 if s_free >= bounds[1] else -1
        elif side != 0:
            i = 1 if side > 0 else 0
            b_axis, k_axis = float(a @ (adm.b * a)), float(a @ (adm.k * a))
            v_free = (-F_axis + k_axis * (float(a @ self._x_0_world) - bounds[i])) / b_axis
            if side * (v_free - (bounds[i] - prev[i]) / dt) < -self.cfg.admittance.v_release:
                side = 0
        self._sat_side = side
        if side == 0:
            return False
        i = 1 if side > 0 else 0
        x, xdot = adm.x, adm.xdot
        adm.set_state(x + (bounds[i] - float(a @ x)) * a, xdot + ((bounds[i] - prev[i]) / dt - float(a @ xdot)) * a)
        return True

    def step(self, F_meas_world, dt: float, reach=None, hold: bool = False) -> LawOutput:
        """One tick of dt [s] from F_meas_world, the sum of the wrist forces robot-on-beam [N].

        `reach` is an optional (x_min_world, x_max_world) box for the hands [m] (anti-windup).
        `hold` tells the planner that neither v nor the force says anything about the partner this
        tick (the follower FSM then neither starts, brakes nor samples V).
        """
        a = self.axis
        adm = self.admittance
        self.t += dt
        was_estimating = adm.estimating
        x, xdot = adm.step(F_meas_world, self._x_0_world, dt)
        saturated = False
        F_axis = float(a @ np.asarray(F_meas_world, dtype=float))
        bounds = None if reach is None else self._axis_bounds(*reach)
        mask = np.zeros(3, dtype=bool)
        if reach is not None and not was_estimating:
            mask = adm.clamp(*reach)
            saturated = bool(np.any(mask & (np.abs(a) > _AXIS_EPS)))
            if bounds is not None:
                saturated = self._ride_bound(float(a @ x), F_axis, bounds, saturated, dt)
            x, xdot = adm.x, adm.xdot
        self._bounds = bounds
        s, v = float(a @ x), float(a @ xdot)
        if was_estimating:
            plan = self._last
        else:
            v_free = None
            if saturated:
                # F_h = -F_meas along the axis (its weight term is vertical); b and k along a.
                b_axis, k_axis = float(a @ (adm.b * a)), float(a @ (adm.k * a))
                v_free = (-F_axis + k_axis * float(a @ (self._x_0_world - x))) / b_axis
            plan = self.planner.step(PlannerObs(s, v, F_axis, saturated, hold, v_free), dt)
            if bounds is not None and not bounds[0] <= plan.x_d <= bounds[1]:
                if isinstance(self.planner, ShiftablePlanner):
                    plan = self.planner.shift_x_d(min(max(plan.x_d, bounds[0]), bounds[1]) - plan.x_d)
            self._last = plan
        if plan.x_0 is not None:
            x_0_world = self._x_perp + plan.x_0 * a
        elif was_estimating:
            x_0_world = self._x_0_world
        else:
            x_0_world = equilibrium_trajectory(
                self._x_perp + plan.x_d * a, plan.v_d * a, plan.a_d * a, adm.m_rendered, adm.k, adm.b
            )
        cross = None
        if self.cross is not None:
            x_0_world, cross = self._cross_step(F_meas_world, x, xdot, x_0_world, mask, reach, hold,
                                                was_estimating, dt)
        self._x_0_world = x_0_world
        F = float(a @ impedance_force(x, xdot, x_0_world, adm.k, adm.b))
        return LawOutput(
            t=self.t,
            x=s,
            x_d=plan.x_d,
            x_0=float(a @ x_0_world),
            X=plan.X,
            v=v,
            v_object=v if plan.v_fsm is None or was_estimating else plan.v_fsm,
            v_d=plan.v_d,
            V=plan.V,
            F=F,
            F_passive=float(a @ (-adm.b * xdot)),
            fsm=plan.fsm_state,
            planner=self.planner.mode,
            saturated=saturated,
            estimating=adm.estimating,
            m=float("nan") if adm.m is None else adm.m,
            x_world=x,
            events=() if was_estimating else plan.events,
            cross=cross,
        )

    def _cross_step(self, F_meas_world, x, xdot, x_0_world, mask, reach, hold: bool, was_estimating: bool,
                    dt: float) -> tuple[np.ndarray, AxisOutput]:
        """The cross planner's tick: x_0 across from its plan by eq. (3) (or its override)."""
        adm, n = self.admittance, self.n_axis
        j = int(np.argmax(np.abs(n)))
        k_n, b_n = float(adm.k[j]), float(adm.b[j])
        s, v = float(n @ x), float(n @ xdot)
        F_n = float(n @ np.asarray(F_meas_world, dtype=float))
        saturated = bool(mask[j])
        plan = self._last_cross
        if not was_estimating:
            v_free = (-F_n + k_n * float(n @ (self._x_0_world - x))) / b_n if saturated else None
            plan = self.cross.step(PlannerObs(s, v, F_n, saturated, hold, v_free), dt)  # type: ignore[union-attr]
            if reach is not None:
                lo, hi = sorted((float(n @ np.asarray(reach[0])), float(n @ np.asarray(reach[1]))))
                if not lo <= plan.x_d <= hi and isinstance(self.cross, ShiftablePlanner):
                    plan = self.cross.shift_x_d(min(max(plan.x_d, lo), hi) - plan.x_d)
            self._last_cross = plan
        if plan.x_0 is not None:
            x_0_n = plan.x_0
        elif was_estimating:
            x_0_n = float(n @ x_0_world)
        else:
            x_0_n = plan.x_d + (float(adm.m_rendered or 0.0) * plan.a_d + b_n * plan.v_d) / k_n  # eq. (3)
        x_0_world = x_0_world + (x_0_n - float(n @ x_0_world)) * n
        out = AxisOutput(
            x=s, x_d=plan.x_d, x_0=x_0_n, X=plan.X, v=v,
            v_object=v if plan.v_fsm is None or was_estimating else plan.v_fsm,
            v_d=plan.v_d, V=plan.V, F=-b_n * v + k_n * (x_0_n - s), fsm=plan.fsm_state,
            saturated=saturated, events=() if was_estimating else plan.events,
        )
        return x_0_world, out
