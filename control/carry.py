"""The whole carrying controller, pure: admittance + planner + FSM (Sections III-IV) driving the
reactive walker and whole-body IK (Section V-A), one control tick at a time.

`CarryController.step(obs)` takes a simulator state (any `ObsLike`: `sim.SimulatorState` or the
wire's `protocol.messages.SimState`) and returns joint targets, the tick's
`protocol.messages.ControllerTelemetry` and the core's own diagnostics. It opens no socket,
starts no thread and reads no clock; the zenoh service wraps it and stamps the telemetry's
`cycle_ms`.

One tick:

1. F_meas = sum of the wrist forces robot-on-beam (world);
2. the admittance (eq. (2)) moves the hands' midpoint x, clamped to the arms' reach about the
   planned CoM (anti-windup: at the clamp the FSM neither starts, brakes nor samples V, and x_d
   stays in the box); while the walker closes a walk, the FSM does not start either (the
   stopping body pushes the beam, which the wrists cannot tell from the partner);
3. the planner (follower FSM, plan, or passive) gives x_d, V and, by eq. (3), x_0;
4. the walker is commanded v_walk = V + k_c·dz(x - s_walk - (reach_nominal - walk_lead·V)),
   capped at v_max, zero below v_walk_min, where V is the planner's velocity or the object's
   when the object moves the same way faster (a partner faster than the plan), and for the
   follower in TV and V that blended toward the hands' velocity as the plan's pace nears
   V_max (`_V_walk`: a walker a step behind a brisk plan would otherwise turn and stop some
   0.2 m past its partner); within
   `reach_push_band` of the reach box's edge the command rises to v_max toward that edge, so
   that hands at their reach make the body step instead of letting the partner drag it; the
   command changes by at most `WalkCfg.a_max` per second. The object's velocity enters it
   through a notch at the walker's step frequency (`StepNotch`): the steps shake the object at
   that frequency, and the walker fixes each step's length from the command at one phase of the
   gait, so a ripple at that frequency would lengthen or shorten every step alike and take the
   planned body away from s_walk, unseen by the correction (in the plane, across the axis and
   in yaw the object's velocity enters as it is: `_planar_walk`). s_walk
   is the integral of the walk command since the walker last stood, where the body will be: the
   body trails it by about a step (`control.walking`), and feeding back the body itself would put
   that lag in the loop, which then oscillates; walk_lead·V lets the command run ahead of the
   hands so that the lagging body keeps them near mid-reach.
   It steps as soon as the FSM enters TV (V = ±V_default); the dead band keeps a still leader's
   residual force from making the robot shuffle;
5. the whole-body IK puts the hands at x in the world and returns the joint targets; the
   measured base's sway about the IK's planned one is taken off the hands' targets, so that the
   hands, not only the IK's model of them, hold x while the trunk sways with the steps.

The safety stop (`control.safety`) rides on the same path: its latch sees each tick's state
first; while it is engaged, the planner is `StopPlanner` (x_0 = x, the hands pure dampers along
the axis) and the walk command's target is zero whatever the forces (the reach push included),
so the walker finishes its step and stands (it closes its walk at once, without `stop_delay`);
at the release the mode's planner starts again from where the hands are.

The transport axis is the robot's initial heading, which must be a world axis (the reach box of
`AdmittanceController.step` is per world axis); the simulator's robot faces +x.

In the plane (`CouplingCfg.planar`, the default; issue 14, `control.planar`) the same law runs on
x, y and the grasp's yaw ψ, each with its planner (the mode's along the transport axis, the
follower's FSMs on y and ψ in the follower mode, dampers in the passive one, held in the
standalone and leader modes, `StopPlanner` while stopped): the reach box is the arms' reach
about the planned CoM in the planned heading frame (its world bounding box, as the law clamps
per world axis), ψ stays within `yaw_reach` of the planned heading, and step 4 runs on each
heading-frame axis (`_planar_walk`): the walker is commanded (vx, vy, ωz) in the planned
heading frame, ωz turning the body (by stepping: placo turns the footsteps) toward the grasp, so
that the beam stays in front. The yaw FSM starts only while the body walks forward, or once the
grasp has turned half its reach: a partner who steps sideways from a standing robot is
side-stepped under, one who turns while walking is turned with. The body's measured yaw off the
IK's (soles slip in yaw under the beam's moment) counts as a turn still to make, so that the
plan's world stays the real one. On a straight leader along x, y and ψ see no force beyond the
dead bands and x is the 1-DoF law.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from cfg import apply, check, check_live, choice, flag, num, read
from cfg import params as cfg_params
from control.config import ControllerCfg
from control.filters import MAX_TICKS, StepNotch
from control.fsm import FsmEvent
from control.law import AdmittanceController, AxisOutput, LawOutput
from control.planar import R_z2, YawLaw, wrap_angle, yaw_follower_cfg, yaw_moment
from control.planners import FollowerPlanner, LeaderPlanner, PassivePlanner, Planner, StandalonePlanner
from control.primitives import CvpSequence, Primitive
from control.safety import SafetyCfg, SafetyInput, SafetyLatch, StopPlanner, StopState, partner_force
from control.walk_config import WalkCfg
from control.walking import ReachLimits, RobotState, WalkCommand, WalkingController, walk_velocity
from protocol.messages import ControllerTelemetry, Support
from protocol.vocabulary import FsmState, Mode, PrimitiveKind, StopCause, values

# The heading may be this far off a world axis [rad] (the reach box is per world axis).
_AXIS_TOL = math.radians(2.0)
# ... and this far when taking over a robot already in use (`CarryController.take_over`): a walk
# turns the feet a few degrees in yaw (they slide), and the transport axis stays the world axis.
_TAKEOVER_AXIS_TOL = math.radians(30.0)
# A step over more ticks than this (a stall: the shell takes the robot over afresh long before,
# `services.controller`) runs the admittance and planner tick by tick over these, then one step of
# the time left, so that its cost stays bounded (about 50 µs a tick).
_MAX_LAW_TICKS = MAX_TICKS  # 200, the filters' bound too


@dataclass(frozen=True)
class CouplingCfg:
    """The glue between the admittance and the walker: reach box, dead band, start mode."""

    mode: Mode = choice(Mode.FOLLOWER)  # mode at start-up (`CarryController.set_mode` changes it)
    # The admittance's reach box lies this far inside the walker's reach limits along the axis, so
    # the IK is never asked for an arm at its joint limits.
    reach_margin: float = num(0.02, ge=0.0, le=0.1, unit="m", live=True)
    # Reach error (x - x_trunk - nominal) below this gives no walk correction: 0.05 m of reach is
    # the admittance's answer (F = k·dx) to a 2 N residual at k = 40 N/m.
    reach_deadband: float = num(0.05, ge=0.0, le=0.2, unit="m", live=True)
    # The walk command leads the hands by walk_lead·V [m] while moving, so that the walker, which
    # trails its command integral, keeps the hands near mid-reach.
    walk_lead: float = num(0.6, ge=0.0, le=3.0, unit="s", live=True)
    # Walk commands slower than this are zero, so that the walker closes its walk and stands
    # instead of shuffling on with millimetre steps (which it does not stop from).
    v_walk_min: float = num(0.02, ge=0.0, le=0.2, unit="m/s", live=True)
    # In the plane, an axis the walk command stands on restarts only beyond this much more
    # reach error [m] (a hysteresis about `reach_deadband`). Without it a body left 0.117 m off
    # its nominal reach after the 2 m circle, where k_c times the dead-banded error is v_walk_min
    # itself, stepped in place for the whole rest, its command flicking between 0 and v_walk_min.
    reach_restart: float = num(0.03, ge=0.0, le=0.2, unit="m", live=True)
    # Hands within this of the reach box's edge along the axis make the body step toward that
    # edge, up to v_max at the edge: there the arms can give no more, so the object (and the
    # partner pulling it) would otherwise drag the standing or lagging body over; 0 turns it off.
    reach_push_band: float = num(0.04, ge=0.0, le=0.2, unit="m", live=True)
    # Quality factor of the notch at the step frequency through which the object's velocity along
    # the axis enters the walk command (`StepNotch`; 0 turns it off): 0.7 delays the partner's own
    # changes by about 0.1 s; a mean over the step period, which removes the ripple too, delays
    # them by 0.25 s, and a body that late to a 0.4 m/s partner's brake overshoots it and topples.
    step_notch_q: float = num(0.7, ge=0.0, le=10.0, unit="-", live=True)
    # hands' box across the axis: about the start (1-DoF), about the planned CoM (planar)
    lateral_reach: float = num(0.08, ge=0.0, le=0.3, unit="m", live=True)
    vertical_reach: float = num(0.08, ge=0.0, le=0.3, unit="m", live=True)  # hands' box in height, about the start
    # The law and intention in the plane (`control.planar`): x, y and yaw, the walker stepping in
    # (vx, vy, ωz); false is the paper's 1-DoF law along the initial heading.
    planar: bool = flag(True)
    # The grasp's yaw stays within this of the planned trunk's [rad]: turning the hands 20° about
    # their midpoint moves each (0.2 m off it) 7 cm along the arm, inside the arms' reach.
    yaw_reach: float = num(0.35, ge=0.0, le=1.0, unit="rad", live=True)
    # The grasp's yaw off the walk's heading by less than this turns the body no faster than the
    # yaw plan: 3°, the yaw answer (M = k_ψ·ψ) to a 7 N·m residual, a 4 N pull at the handle.
    yaw_deadband: float = num(0.05, ge=0.0, le=0.5, unit="rad", live=True)
    # The grasp's yaw within this of the planned heading is held at the heading (`_grasp_yaw`):
    # 1°, twice what the step's sway makes of ψ on a straight leader, 3 cm at the partner's hand.
    grasp_yaw_deadband: float = num(0.0175, ge=0.0, le=0.2, unit="rad", live=True)

    def __post_init__(self) -> None:
        check(self)


def _default_controller() -> ControllerCfg:
    """The paper's gains; the FSM sees v low-passed over 0.1 s (each step shakes the object's
    velocity), and over 0.25 s to confirm a start (a push that comes back is none), a brake in
    TV and a reversal, and for a start in the 3 s after a stop (the body walking its last steps
    shakes it more). A cruise at the paper's pace brakes below 0.65 V on v without the steps'
    shake (a notch at the step frequency, Q 2, before the same low-pass): a partner's 1 s ramp
    to rest from 0.15 m/s then shows 0.405-0.475 s after it leaves the cruise whatever the
    gait's phase (at V/2 on the shaken v, 0.405-0.65 s as the phase went). From 0.15 to 0.3 m/s
    that goes over to V/2 on v, and below V_max/2 at any pace (a brisk partner's stop or turn
    is seen once the object has slowed to half the plan, not only once it has all but stopped,
    the plan dragging it on meanwhile; a quicker brake there made the 0.4 m/s reversal fall); TV
    brakes below half the object's peak. It eases the braking plan's
    rest point onto the object over 0.25 s, and plans at most 0.4 m/s, a person's brisk
    carrying pace: the hands ride on a body that trails the plan by about a step, and it
    catches up only while the plan is slower than its cap (`WalkCfg.v_max`); a faster V only
    winds x_d up against the reach box. A partner who walks back at 0.1 m/s, under v_reverse,
    is seen once the object is 0.05 m back from its furthest point in T0 (`drift_start`): the
    body's own last steps moved it 0.027 m at most (the paper task at 0.1-0.3 m/s, trapezoid and
    minimum jerk), and the paper task at 0.1 m/s waited out T and the 3 s of settling before,
    its spring holding the partner back with 20 N."""
    c = ControllerCfg()
    V_max = 0.4  # [m/s]
    follower = dataclasses.replace(c.follower, v_notch_q=2.0, v_filter_tau=0.1, v_slow_tau=0.25, settle_time=3.0,
                                   brake_fraction=0.65, brisk_pace=0.3, brake_fraction_brisk=0.5, v_brake=0.5 * V_max,
                                   brake_tau=0.25, V_max=V_max, drift_start=0.05)
    return dataclasses.replace(c, follower=follower)


@dataclass(frozen=True)
class CarryCfg:
    """Everything the carrying controller needs, built once at start-up and passed down."""

    controller: ControllerCfg = field(default_factory=_default_controller)
    walk: WalkCfg = field(default_factory=WalkCfg)
    carry: CouplingCfg = field(default_factory=CouplingCfg)
    safety: SafetyCfg = field(default_factory=SafetyCfg)

    def __post_init__(self) -> None:
        check(self)


# Short names that are not unique across sections, mapped to the paper's meaning: T is the
# primitive duration of the follower FSM (Section IV-B).
ALIASES = {"T": "follower.T"}


def apply_updates(cfg: CarryCfg, updates: Mapping[str, object], *, startup: bool = False) -> CarryCfg:
    """A copy of `cfg` with `updates` ({name: value}) applied; `cfg` itself is left untouched.

    Names are dotted (``admittance.k_xy``, ``walk.k_c``, ``carry.reach_margin``) or bare when one
    section has the field (``k_xy``, ``b_z``, ``V_default``, ``k_c``); ``T`` is the follower FSM's
    T. Values may be numbers or their text. All are checked before any is applied; a bad one
    raises ValueError whose message starts with the dotted name and says why. Settings that are
    not live (the walking settings placo reads only at construction) are refused unless `startup`.
    """
    new = apply(cfg, read(cfg, updates, ALIASES), startup=startup)
    _yaw_controller_cfg(new)  # the settings the yaw planner derives must be valid too
    return new


def params(cfg: CarryCfg) -> dict[str, float]:
    """Every numeric setting by the name `apply_updates` takes: bare where unique, else dotted.

    ``T`` (the follower FSM's) is listed bare besides ``follower.T`` and ``primitive.T``.
    """
    return cfg_params(cfg, ALIASES)


class ModelLike(Protocol):
    """What the controller needs of the simulated model (`sim.ModelInfo`, `protocol` SimModel).
    Read-only properties: frozen dataclasses satisfy them."""

    @property
    def joint_names(self) -> Sequence[str]: ...
    @property
    def dt_control(self) -> float: ...  # [s]
    @property
    def beam_mass(self) -> float: ...  # [kg]


FloatVec = Sequence[float] | np.ndarray  # a wire tuple or the simulator's numpy array


class ObsLike(Protocol):
    """The measured state of one tick (`sim.SimulatorState`, `protocol.messages.SimState`)."""

    @property
    def t(self) -> float: ...
    @property
    def tick(self) -> int: ...
    @property
    def base_pos(self) -> FloatVec: ...
    @property
    def base_quat(self) -> FloatVec: ...
    @property
    def q(self) -> FloatVec: ...
    @property
    def dq(self) -> FloatVec: ...
    @property
    def beam_pos(self) -> FloatVec: ...
    @property
    def beam_quat(self) -> FloatVec: ...
    @property
    def beam_vel(self) -> FloatVec: ...
    @property
    def wrench_left(self) -> FloatVec: ...
    @property
    def wrench_right(self) -> FloatVec: ...
    @property
    def fallen(self) -> bool: ...


@dataclass(frozen=True)
class TickDiagnostics:
    """What the core knows of a tick besides its telemetry message."""

    saturated: bool  # hands at the reach box along the axis
    estimating: bool  # still estimating m (hands held)
    m: float  # [kg] robot's share of the object mass (nan while estimating)
    reach: float  # [m] hands minus planned CoM along the axis
    events: tuple[FsmEvent, ...]  # FSM transitions of this tick
    stop: StopState  # the safety latch after this tick, with the causes that engaged in it


@dataclass(frozen=True)
class TickOutput:
    q_target: np.ndarray  # [rad] joint order of the model
    telemetry: ControllerTelemetry  # cycle_ms is 0: the shell, which reads the clock, stamps it
    diagnostics: TickDiagnostics


def command_lag(obs: ObsLike) -> int:
    """How many ticks before `obs` the command then in force answered: 1 on time, more when the
    commands act late (a loaded rig, a controller across a network); 1 when the state does not
    say (`command_tick` -1, or a state without it)."""
    answered = int(getattr(obs, "command_tick", -1))
    return 1 if answered < 0 else max(int(obs.tick) - answered, 1)


def reach_dead_band(err: np.ndarray, deadband: float, restart: float, standing: np.ndarray) -> np.ndarray:
    """The reach error err [m] per heading-frame axis that the walk command corrects: the part beyond
    `deadband`, and on an axis `standing` (its walk command is 0) beyond `deadband + restart`
    (`CarryCfg`'s reach_restart: a hysteresis, so that an error near where k_c times it is
    v_walk_min does not start and stop the walk at every step)."""
    band = deadband + np.where(standing, restart, 0.0)
    return np.sign(err) * np.maximum(np.abs(err) - band, 0.0)


def _robot_state(obs: ObsLike) -> RobotState:
    return RobotState(
        np.asarray(obs.q, dtype=float),
        np.asarray(obs.base_pos, dtype=float),
        np.asarray(obs.base_quat, dtype=float),
    )


def _default_plan(cfg: ControllerCfg) -> CvpSequence:
    return CvpSequence((Primitive(PrimitiveKind.STAY, 0.0, cfg.primitive.T),))


def _plane_controller_cfg(c: ControllerCfg) -> ControllerCfg:
    """The control core's settings as the follower's other planar FSMs (across, yaw) see them:
    one brake test at every pace, `brake_fraction_brisk` (the quicker brake of a slow walk's stop
    is tuned on the transport axis; on the others the steps' sway alone moves the object, and
    a brisk walk at 0.4 m/s, whose fall or not turns on a few ms of their timing, stays as it was),
    and no drift test (`drift_start`: across the heading, a drift of the object is the beam
    pivoting at a turn as much as a partner stepping aside; started on it, the body side-stepped
    the 90° corner of `profiles.corner` with the beam 19° off its heading, against 4.6° without)."""
    f = c.follower
    f = dataclasses.replace(f, brisk_pace=None, brake_fraction=f.brake_fraction_brisk, drift_start=0.0)
    return dataclasses.replace(c, follower=f)


def _yaw_controller_cfg(cfg: CarryCfg) -> ControllerCfg:
    """The control core's settings as the yaw planner sees them: the follower's speeds at the
    partner's hand (`planar.yaw_follower_cfg`); ValueError naming `yaw_arm` when one of them
    leaves its range (a short arm makes the rates large)."""
    c = cfg.controller
    try:
        yaw = yaw_follower_cfg(_plane_controller_cfg(c).follower, c.admittance.yaw_arm)
        return dataclasses.replace(c, follower=yaw)
    except ValueError as exc:
        raise ValueError(f"yaw_arm {c.admittance.yaw_arm:g} m: the follower's speeds at the partner's hand "
                         f"would leave their range ({exc})") from None


class CarryController:
    """Admittance + planner + walker + IK for the robot carrying a beam with a partner."""

    def __init__(
        self,
        cfg: CarryCfg,
        model: ModelLike,
        obs: ObsLike,
        urdf_path: str | Path,
        timer: Callable[[], float] | None = None,
        axis_tol: float = _AXIS_TOL,
    ) -> None:
        """Start at rest from the measured state `obs` (the hands where the IK puts them).

        `timer` (seconds) times the walker's IK solves (`WalkingController.last_solve_ms`);
        `axis_tol` [rad] is how far the heading may be from the world axis it carries along."""
        if abs(cfg.walk.dt - model.dt_control) > 1e-12:
            raise ValueError(f"walk.dt={cfg.walk.dt!r}: must equal the model's dt_control {model.dt_control!r}")
        self.cfg = cfg
        self.joint_names = tuple(model.joint_names)
        self.beam_mass = float(model.beam_mass)
        self.dt = float(model.dt_control)
        self.walker = WalkingController(
            cfg.walk, _robot_state(obs), urdf_path, joint_names=self.joint_names, timer=timer
        )
        R = self.walker.T_world_trunk[:3, :3]
        yaw = math.atan2(R[1, 0], R[0, 0])
        quarter = round(yaw / (math.pi / 2))
        if abs(yaw - quarter * math.pi / 2) > axis_tol:
            raise ValueError(f"robot heading {math.degrees(yaw):.1f} deg: must be along a world axis")
        yaw = quarter * math.pi / 2
        self.axis = np.array([round(math.cos(yaw)), round(math.sin(yaw)), 0.0])
        self._p_hands0 = self.walker.p_world_hands
        # The reach is measured from the planned CoM, not the trunk: the IK leans the trunk back
        # as the arms reach forward (the CoM task holds the CoM), so hands-minus-trunk grows
        # faster than the hands move and a trunk-relative box shrinks as it is used.
        self._reach_nominal = float(self.axis @ (self._p_hands0 - self.walker.p_world_com_target))
        self._set_reach(cfg.walk)
        self.admittance = AdmittanceController(cfg.controller)
        self.admittance.reset(self._p_hands0, self.axis)
        self.planar = cfg.carry.planar
        self._theta = self.walker.yaw_planned  # the planned heading, unwrapped [rad]
        self.yaw = YawLaw(cfg.controller.admittance, PassivePlanner())
        self.yaw.reset(self._theta)
        # Hands minus planned CoM in the heading frame at the start (forward, lateral) [m]
        self._reach_h0 = R_z2(self._theta).T @ (self._p_hands0 - self.walker.p_world_com_target)[:2]
        self._p_walk = self.walker.p_world_com_target[:2].copy()  # planar s_walk [m]
        self._theta_walk = self._theta  # [rad]
        self._v_h = np.zeros(2)  # [m/s] the last planar walk command (forward, lateral), heading frame
        # The object's velocity along the axis that the walk follows, without the steps' ripple
        # [m/s] (see the module docstring, step 4)
        self._step_f0 = 1.0 / self.walker.step_period  # [Hz] the steps' frequency
        self._v_along = StepNotch(self._step_f0, self.dt, cfg.carry.step_notch_q)
        self._wz = 0.0  # [rad/s]
        self._plan = _default_plan(cfg.controller)
        self.safety = SafetyLatch(cfg.safety)
        self._stopped = False  # the StopPlanner is in charge
        self._mode = cfg.carry.mode
        self.set_mode(cfg.carry.mode)
        # Where the walker takes the trunk along the axis: the integral of the walk command since
        # it last stood (the body trails it by about a step and stops within half a step of it).
        self._s_walk = float(self.axis @ self.walker.p_world_trunk)
        self._vx = 0.0  # [m/s] the last walk command
        self._supports_wanted = self._footprints_key()
        self._supports_key: tuple[int, float | None] | None = None
        self._supports: tuple[Support, ...] = ()
        self._update_footprints()
        self._fsm = FsmState.ZERO  # the FSM state of the last tick
        self._tick: int | None = None  # the simulator's tick of the last state stepped

    @classmethod
    def take_over(cls, cfg: CarryCfg, model: ModelLike, obs: ObsLike, urdf_path: str | Path,
                  timer: Callable[[], float] | None = None) -> CarryController:
        """A controller for a robot found in use (a restarted controller, a running simulator):
        from the measured state, whatever it is (off the start, feet apart after a step, a few
        degrees off the axis in yaw), along the world axis nearest its heading. Nothing assumes
        tick 0 or the standing posture: the walker holds the measured stance and plans its next
        walk from the measured feet and CoM."""
        controller = cls(cfg, model, obs, urdf_path, timer=timer, axis_tol=_TAKEOVER_AXIS_TOL)
        controller.walker.settle()
        return controller

    # --------------------------------------------------------------------------- settings

    @property
    def mode(self) -> Mode:
        """The mode asked for: its planner plans unless the safety stop is engaged."""
        return self._mode

    def _set_reach(self, walk: WalkCfg) -> None:
        n = self._reach_nominal
        self.reach = ReachLimits(n, n - walk.reach_backward, n + walk.reach_forward)  # about the CoM

    def set_cfg(self, cfg: CarryCfg) -> None:
        """Use new settings from the next tick on; settings that are not live (see
        `apply_updates`) must be unchanged (ValueError naming the first that differs)."""
        check_live(self.cfg, cfg)
        yaw_controller = _yaw_controller_cfg(cfg)  # refused before anything has changed
        self.cfg = cfg
        self.admittance.set_cfg(cfg.controller)
        self.walker.cfg = self._walk_cfg()
        self._set_reach(cfg.walk)
        self._v_along.set_Q(cfg.carry.step_notch_q)
        self.safety.cfg = cfg.safety
        self.yaw.cfg = cfg.controller.admittance
        if self.admittance.cross is not None:
            self.admittance.cross.set_cfg(_plane_controller_cfg(cfg.controller))
        self.yaw.planner.set_cfg(yaw_controller)

    def _yaw_controller_cfg(self) -> ControllerCfg:
        return _yaw_controller_cfg(self.cfg)

    def _planner_for(self, mode: Mode) -> Planner:
        c = self.cfg.controller
        if mode is Mode.FOLLOWER:
            return FollowerPlanner(c.follower, c.primitive, self._step_f0)
        if mode is Mode.STANDALONE:
            return StandalonePlanner(self._plan, c.primitive)
        if mode is Mode.LEADER:
            return LeaderPlanner(self._plan, c.primitive, c.leader)
        return PassivePlanner()

    def _plane_planners(self, mode: Mode | None) -> tuple[Planner, Planner]:
        """The planners of the axis across the heading and of yaw for `mode` (None: stopped).

        The follower's FSMs run on them as on x; passive, they are dampers; the standalone and
        leader plans run along the heading, and the other planar axes hold their desired
        position (a plan that stays at V = 0)."""
        c = self.cfg.controller
        if mode is None:
            return StopPlanner(), StopPlanner()
        if mode is Mode.FOLLOWER:
            yaw = self._yaw_controller_cfg()
            cross = _plane_controller_cfg(c).follower
            return FollowerPlanner(cross, c.primitive), FollowerPlanner(yaw.follower, c.primitive)
        if mode is Mode.PASSIVE:
            return PassivePlanner(), PassivePlanner()
        return StandalonePlanner(_default_plan(c), c.primitive), StandalonePlanner(_default_plan(c), c.primitive)

    def _set_plane_planners(self, mode: Mode | None) -> None:
        if not self.planar:
            return
        cross, yaw = self._plane_planners(mode)
        self.admittance.set_cross_planner(cross)
        self.yaw.set_planner(yaw)

    def set_mode(self, mode: Mode) -> None:
        """Switch planners at the next tick without a jump in x_d (Section III-C); the standalone
        and leader modes start the last plan (`set_plan`) from its beginning."""
        try:
            mode = Mode(mode)  # a name from outside data may not be a Mode
        except ValueError:
            raise ValueError(f"mode={mode!r}: must be one of {', '.join(values(Mode))}") from None
        self._mode = mode
        if not self._stopped:
            self.admittance.set_planner(self._planner_for(mode))
            self._set_plane_planners(mode)

    def set_plan(self, primitives: Sequence[tuple[PrimitiveKind, float, float]], start: bool = True) -> float:
        """Set the CVP sequence of the standalone and leader modes; returns its duration [s].

        `primitives` are (kind "change"|"stay", V [m/s], T [s]); invalid input raises ValueError
        naming the primitive and field. In the standalone or leader mode with `start`, the plan
        starts now (from the current x_d).
        """
        try:
            seq = CvpSequence(tuple(Primitive(k, float(V), float(T)) for k, V, T in primitives))
        except (TypeError, ValueError) as e:
            raise ValueError(f"primitives: malformed ({e}), expected (kind, V, T) triples") from None
        self._plan = seq.validate(self.cfg.controller.primitive)
        if start and self.mode in (Mode.STANDALONE, Mode.LEADER):
            self.set_mode(self.mode)
        return self._plan.duration

    # ------------------------------------------------------------------------ the safety stop

    def estop(self, engaged: bool, cause: StopCause = StopCause.OPERATOR) -> StopState:
        """Engage the stop for `cause` (the operator's emergency stop by default), or release
        the latch (`SafetyLatch.release`: a protective cause whose condition is still present
        stays); returns the latch."""
        stop = self.safety.engage(cause) if engaged else self.safety.release()
        self._sync_stop(stop)
        return stop

    def _sync_stop(self, stop: StopState) -> None:
        """Hand the hands to the StopPlanner while `stop` is engaged, back to the mode's after."""
        if stop.engaged != self._stopped:
            self._stopped = stop.engaged
            self.admittance.set_planner(StopPlanner() if stop.engaged else self._planner_for(self._mode))
            self._set_plane_planners(None if stop.engaged else self._mode)
            self.walker.cfg = self._walk_cfg()

    def _walk_cfg(self) -> WalkCfg:
        """The walker's settings: while stopped it closes its walk at the first zero command
        (no `stop_delay`), so that it finishes the step it is in and stands."""
        walk = self.cfg.walk
        return dataclasses.replace(walk, stop_delay=0.0) if self._stopped else walk

    # ------------------------------------------------------------------------------ the tick

    def ticks_since_last(self, obs: ObsLike) -> int:
        """How many control ticks `step(obs)` advances the core: `obs.tick` minus the tick of the
        last state stepped, 1 for the first state (which anchors the core's clock to the
        simulator's: the walker's time minus `obs.t` stays what it was then)."""
        return 1 if self._tick is None else int(obs.tick) - self._tick

    def step(self, obs: ObsLike) -> TickOutput:
        """Control from the measured state `obs`: joint targets, telemetry, diagnostics.

        The core keeps the simulator's clock: when states were skipped (a loaded real-time
        rig answers only the newest it finds), it advances by every tick elapsed since the
        last state it stepped (`ticks_since_last`), n: the walker jumps its trajectory time
        by n ticks (one IK solve at the new time), the safety timers and the walk command's
        rate limit and integral run over n·dt, and the admittance and the planner take n
        ticks of dt with the measured forces held over them (the zero-order hold eq. (2)'s
        discretisation already makes within a tick), so their filters, timers, primitives and
        the follower's mean over T see the time that passed. Lockstep (n = 1) is unchanged.
        The substeps stop at `_MAX_LAW_TICKS`; a longer gap's remainder is one step of the
        time left (exact for the admittance, the filters and the timers). A state not newer
        than the last one stepped raises ValueError: the shell skips a republished state and
        starts a new core when the ticks restart."""
        n = self.ticks_since_last(obs)
        if n <= 0:
            raise ValueError(f"sim state tick {obs.tick}: not after the last tick stepped, {self._tick}")
        self._tick = int(obs.tick)
        dt_n = n * self.dt  # [s] the simulated time since the last state stepped
        cfg, wc, a = self.cfg, self.walker, self.axis
        wl, wr = obs.wrench_left, obs.wrench_right
        F_meas = np.array([wl[0] + wr[0], wl[1] + wr[1], wl[2] + wr[2]], dtype=float)
        v_beam = obs.beam_vel
        stop = self.safety.step(SafetyInput(
            fallen=bool(obs.fallen),
            F_partner=partner_force(F_meas, self.admittance.admittance.m, cfg.controller.admittance.g),
            v_beam=math.sqrt(v_beam[0] ** 2 + v_beam[1] ** 2 + v_beam[2] ** 2),
        ), dt_n)
        self._sync_stop(stop)
        s_body = float(a @ wc.p_world_com_target)
        self._theta += wrap_angle(wc.yaw_planned - self._theta)
        box = self._reach_box(s_body)
        # A walker closing its walk (zero command, still stepping) pushes the beam with its own
        # stopping body, which the wrists read as the partner: no FSM start from state 0 then.
        closing = bool(wc.is_walking and self._fsm is FsmState.ZERO and (
            not np.any(self._v_h) and self._wz == 0.0 if self.planar else self._vx == 0.0))
        law = self._law_step(F_meas, n, box, closing)
        yaw_out = None
        if self.planar:
            # A partner who steps sideways from a robot that stands is side-stepped under, not
            # turned to: the yaw FSM starts only while the body walks forward, or once the grasp
            # has turned half its reach (a partner walking round a standing robot).
            still = (abs(self._v_h[0]) < cfg.carry.v_walk_min
                     and abs(self.yaw.psi - self._theta) < 0.5 * cfg.carry.yaw_reach)
            yaw_hold = closing or (still and self.yaw.planner_state() is FsmState.ZERO)
            yaw_out = self._yaw_step(obs, n, yaw_hold, law.estimating, law.m)
        fsm = FsmState.ZERO if law.fsm is None else law.fsm  # "0" outside the follower mode
        v_along = self._v_along.step(law.v_object, n)
        if not wc.is_walking:
            self._s_walk = s_body
            self._p_walk = wc.p_world_com_target[:2].copy()
            self._theta_walk = self._theta
        if self.planar:
            vx, vy, wz = self._planar_walk(law, yaw_out, v_along, self._measured_twist(obs), stop.engaged, dt_n)
        elif law.estimating:
            vx, vy, wz = 0.0, 0.0, 0.0
        else:
            vy, wz = 0.0, 0.0
            c = cfg.carry
            V_walk = self._V_walk(law.fsm, law.V, v_along, self._v_hands(law))
            err = law.x - self._s_walk - (self.reach.nominal - c.walk_lead * V_walk)
            dz = math.copysign(max(abs(err) - c.reach_deadband, 0.0), err)
            vx = walk_velocity(V_walk, self.reach.nominal + dz, 0.0, self.reach, cfg.walk.k_c, cfg.walk.v_max)
            target = self._reach_push(vx, law.x - s_body)
            if abs(target) < c.v_walk_min or stop.engaged:  # stopped: stand, whatever the forces
                target = 0.0
            dv = cfg.walk.a_max * dt_n
            vx = min(max(target, self._vx - dv), self._vx + dv)
            if abs(vx) < c.v_walk_min:  # starts and stops at once from and to v_walk_min
                vx = math.copysign(c.v_walk_min, target) if target else 0.0
        if not self.planar:
            self._s_walk += vx * dt_n
        self._vx = vx
        if self._supports_key != self._supports_wanted:
            self._update_footprints()  # do_pending_work was skipped: same result, computed here
        # The command is in the heading frame: forward = the transport axis (1-DoF), the planned
        # trunk's heading (planar: placo's footsteps turn with it).
        q = wc.step(WalkCommand(vx, vy, wz), law.x_world, _robot_state(obs), ticks=n,
                    hands_yaw=None if yaw_out is None else self._grasp_yaw(yaw_out.x),
                    command_lag=command_lag(obs))
        self._supports_wanted = self._footprints_key()
        self._fsm = fsm
        telemetry = ControllerTelemetry(
            t=float(obs.t),
            tick=int(obs.tick),
            mode=self.mode,
            fsm=fsm,
            x=law.x,
            x_d=law.x_d,
            x_0=law.x_0,
            X=law.X,
            xdot=law.v,
            v_d=law.v_d,
            V=law.V,
            F=law.F,
            F_passive=law.F_passive,
            cycle_ms=0.0,
            walking=wc.is_walking,
            walk_vx=vx,
            hands_pos=(float(law.x_world[0]), float(law.x_world[1]), float(law.x_world[2])),
            supports=self._supports,
            estop=stop.engaged,
            estop_causes=stop.causes,
            **self._plane_telemetry(law, yaw_out, vy, wz),
        )
        diagnostics = TickDiagnostics(
            saturated=law.saturated,
            estimating=law.estimating,
            m=law.m,
            reach=law.x - s_body,
            events=law.events,
            stop=stop,
        )
        return TickOutput(q, telemetry, diagnostics)

    def do_pending_work(self) -> bool:
        """Slow work between ticks: a requested walking replan, and the footprints telemetry
        after a plan or support change; returns whether there was any.

        Optional: what is not done here is done by the next `step`, with the same result."""
        worked = self.walker.do_pending_work()
        if self._supports_key != self._supports_wanted:
            self._update_footprints()
            worked = True
        return worked

    # ------------------------------------------------------------------------------ internals

    def _V_walk(self, fsm: FsmState | None, V: float, v_object: float, v_hands: float | None = None,
                scale: float = 1.0) -> float:
        """The velocity the body walks at on one axis, from its planner's FSM state, V and the
        object's velocity the FSM saw (along the axis without the steps' ripple: `StepNotch`);
        `scale` divides the follower's v_start (yaw: the arm).

        `v_hands` [m/s] is the hands' velocity along a translation axis (`_v_hands`), None on
        yaw: in TV and V the follower's body walks at V (or the object's when it moves the same
        way faster) blended toward the hands' velocity with the plan's pace, weight w from 0 at
        |V| = V_default to 1 at V_max. At the pace of a start the walker keeps up with its plan
        within the reach's dead band, and a body walking at V is the steadier: one that walks
        with the object its own steps shake feeds that shake back, which with the hands held in
        the world (`WalkCfg.hold_hands_gain`) tips the slow body over. Near V_max the walker, a
        step behind its command, would walk on at V through a partner's brake or turn until the
        FSM sees it, some 0.2 m past them, beyond the arms' reach; walking with the hands, as the
        passive follower's body does, it turns and stops with the partner. The body's turn
        keeps the yaw plan's rate: the grasp's yaw rate is mostly the step's sway."""
        if self._mode is Mode.PASSIVE and not self._stopped:
            return v_object  # the damper's V is the object's velocity itself, step by step
        # In T0 the plan brakes to V = 0 whatever the object does next; the body must keep
        # the hands in reach all the same, so it follows the object's velocity (a partner
        # who reverses already moves it the other way, and the walker lags it).
        if fsm is FsmState.T0:
            return v_object
        if fsm is FsmState.ZERO:  # the follower's state 0; other planners walk at their V
            v_start = self.cfg.controller.follower.v_start / scale
            return math.copysign(max(abs(v_object) - v_start, 0.0), v_object)
        # A partner faster than the plan takes the object ahead of it: the body keeps up with
        # the object, or the hands run into their reach and the partner drags it.
        V_plan = v_object if V * v_object > 0.0 and abs(v_object) > abs(V) else V
        if fsm is None or v_hands is None:
            return V_plan
        f = self.cfg.controller.follower
        span = f.V_max - f.V_default
        w = min(max((abs(V) - f.V_default) / span, 0.0), 1.0) if span > 0.0 else 0.0
        return V_plan + w * (v_hands - V_plan)

    @staticmethod
    def _v_hands(out: LawOutput | AxisOutput) -> float:
        """The hands' velocity along an axis [m/s]; at the reach limit, where they ride the
        bound, the velocity the FSM saw instead (that of the free hands)."""
        return out.v_object if out.saturated else out.v

    def _yaw_step(self, obs: ObsLike, n: int, hold: bool, estimating: bool, m: float) -> AxisOutput:
        """The yaw law over n ticks with the measured moment held, the grasp's yaw kept within
        `yaw_reach` of the planned heading."""
        p_left, p_right = self.walker.p_world_wrist_sensors()
        M_meas = yaw_moment(obs.wrench_left, obs.wrench_right, p_left, p_right)
        r = self.cfg.carry.yaw_reach
        reach = (self._theta - r, self._theta + r)
        mass = None if estimating else m
        out = self.yaw.step(M_meas, mass, self.dt, reach, hold)
        events = list(out.events)
        for _ in range(min(n, _MAX_LAW_TICKS) - 1):
            out = self.yaw.step(M_meas, mass, self.dt, reach, hold)
            events += out.events
        if n > _MAX_LAW_TICKS:
            out = self.yaw.step(M_meas, mass, (n - _MAX_LAW_TICKS) * self.dt, reach, hold)
            events += out.events
        return dataclasses.replace(out, events=tuple(events)) if n > 1 else out

    def _grasp_yaw(self, psi: float) -> float:
        """The grasp's yaw commanded to the IK [rad]: ψ; while the yaw FSM is in state 0, ψ less
        `grasp_yaw_deadband` toward the planned heading. Walking straight, the step's sway turns
        the hands against the beam (up to 12 N·m about the vertical in the paper task) and moves
        ψ by up to half a degree: held at the heading within the band, the hands carry on a
        straight leader as the 1-DoF law does. Once a turn is detected the grasp is ψ (the band
        goes at the start, a step of at most the band, 1°, that the IK's velocity limits take)."""
        e = psi - self._theta
        band = self.cfg.carry.grasp_yaw_deadband if self.yaw.planner_state() in (FsmState.ZERO, None) else 0.0
        return self._theta + math.copysign(max(abs(e) - band, 0.0), e)

    def _measured_twist(self, obs: ObsLike) -> float:
        """How far the measured base is turned about the vertical from the IK's [rad]: soles that
        slip in yaw under the beam's moment turn the real body where the plan did not."""
        w, x, y, z = (float(v) for v in obs.base_quat)
        yaw_meas = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        R = self.walker.robot.get_T_world_fbase()[:3, :3]
        return wrap_angle(yaw_meas - math.atan2(R[1, 0], R[0, 0]))

    def _planar_walk(self, law: LawOutput, yaw: AxisOutput | None, v_along: float,
                     twist: float, stopped: bool, dt: float) -> tuple[float, float, float]:
        """The walk command (vx, vy [m/s] in the planned heading frame, ωz [rad/s]) in the plane.

        The 1-DoF law of the module docstring on each heading-frame axis: the body walks at the
        planners' world velocity (`_V_walk` per world axis) turned into the heading frame, plus
        k_c times the dead-banded error of the hands about their nominal place ahead of where
        the walk takes the CoM (`_p_walk`, the command's integral), which leads by walk_lead·V;
        forward capped at v_max with the reach push, sideways at vy_max. It turns at the yaw
        plan's rate plus k_c times the dead-banded yaw of the grasp off the walk's heading
        (`_theta_walk`), capped at wz_max: the body turns by stepping until the beam is in front.
        Each changes by at most a_max per second (yaw: a_max / yaw_arm). `v_along` is the
        object's velocity along the axis without the steps' ripple (`StepNotch`); across it and
        in yaw the walk follows the object as it is: there the body sways with the stride, at
        half the step frequency, where the notch's lag (43° at 1 Hz) turned the lateral walk
        into a weave (the passive follower fell braking out of its backward walk) and the
        body's turn round a corner late (it fell)."""
        cfg, c, w = self.cfg, self.cfg.carry, self.cfg.walk
        if law.estimating or yaw is None:
            self._v_h, self._wz = np.zeros(2), 0.0
            return 0.0, 0.0, 0.0
        arm = cfg.controller.admittance.yaw_arm
        a, n_ax = self.axis[:2], self.admittance.n_axis[:2]
        V_world = self._V_walk(law.fsm, law.V, v_along, self._v_hands(law)) * a
        if law.cross is not None:
            cr = law.cross
            V_world = V_world + self._V_walk(cr.fsm, cr.V, cr.v_object, self._v_hands(cr)) * n_ax
        R = R_z2(self._theta)
        hands = law.x_world[:2]
        err_h = R.T @ (hands - self._p_walk + c.walk_lead * V_world) - self._reach_h0
        dz = reach_dead_band(err_h, c.reach_deadband, c.reach_restart, self._v_h == 0.0)
        target = R.T @ V_world + w.k_c * dz
        target[0] = float(np.clip(target[0], -w.v_max, w.v_max))
        vy_cap = w.vy_cap(float(target[0]))
        target[1] = float(np.clip(target[1], -vy_cap, vy_cap))
        reach_fwd = float((R.T @ (hands - self.walker.p_world_com_target[:2]))[0])
        target[0] = self._reach_push(float(target[0]), reach_fwd)
        # The measured twist counts as a turn the plan has still to make: the plan turns the
        # footsteps to where the real body faces, so that the IK's world stays the real one.
        e_psi = yaw.x - self._theta_walk + twist
        dz_psi = math.copysign(max(abs(e_psi) - c.yaw_deadband, 0.0), e_psi)
        wz_plan = self._V_walk(yaw.fsm, yaw.V, yaw.v_object, scale=arm)
        wz_target = min(max(wz_plan + w.k_c * dz_psi, -w.wz_max), w.wz_max)
        v_min, wz_min = c.v_walk_min, c.v_walk_min / arm
        target[np.abs(target) < v_min] = 0.0
        if abs(wz_target) < wz_min:
            wz_target = 0.0
        if stopped:  # stopped: stand, whatever the forces
            target[:], wz_target = 0.0, 0.0
        dv, dw = w.a_max * dt, w.a_max / arm * dt
        v_h = np.clip(target, self._v_h - dv, self._v_h + dv)
        for i in range(2):  # starts and stops at once from and to v_walk_min
            if abs(v_h[i]) < v_min:
                v_h[i] = math.copysign(v_min, target[i]) if target[i] else 0.0
        wz = min(max(wz_target, self._wz - dw), self._wz + dw)
        if abs(wz) < wz_min:
            wz = math.copysign(wz_min, wz_target) if wz_target else 0.0
        self._p_walk = self._p_walk + R @ v_h * dt
        self._theta_walk += wz * dt
        self._v_h, self._wz = v_h, wz
        return float(v_h[0]), float(v_h[1]), wz

    def _plane_telemetry(self, law: LawOutput, yaw: AxisOutput | None, vy: float, wz: float) -> dict:
        """The telemetry's planar fields (`protocol.messages.ControllerTelemetry`), world (x, y, ψ)."""
        if yaw is None or law.cross is None:
            return {}
        a, n_ax = self.axis, self.admittance.n_axis
        i, j = int(np.argmax(np.abs(a))), int(np.argmax(np.abs(n_ax)))

        def on_axes(along: float, across: float, about: float) -> tuple[float, float, float]:
            v = [0.0, 0.0, about]
            v[i] += a[i] * along
            v[j] += n_ax[j] * across
            return (float(v[0]), float(v[1]), float(v[2]))

        cr = law.cross
        fsms = (law.fsm, cr.fsm, yaw.fsm)
        names = ["x", "y"] if i == 0 else ["y", "x"]
        return dict(
            planar=True,
            plane_x=on_axes(law.x, cr.x, yaw.x),
            plane_x_d=on_axes(law.x_d, cr.x_d, yaw.x_d),
            plane_x_0=on_axes(law.x_0, cr.x_0, yaw.x_0),
            plane_X=on_axes(law.X, cr.X, yaw.X),
            plane_xdot=on_axes(law.v, cr.v, yaw.v),
            plane_v_d=on_axes(law.v_d, cr.v_d, yaw.v_d),
            plane_V=on_axes(law.V, cr.V, yaw.V),
            plane_F=on_axes(law.F, cr.F, yaw.F),
            plane_fsm=tuple(f for f in fsms if f is not None),
            plane_fsm_axes=tuple(nm for nm, f in zip((*names, "yaw"), fsms, strict=True) if f is not None),
            walk_vy=vy,
            walk_wz=wz,
        )

    def _law_step(self, F_meas: np.ndarray, n: int, box: tuple[np.ndarray, np.ndarray], hold: bool) -> LawOutput:
        """The admittance and planner over n ticks with `F_meas` held: the last tick's output,
        with the FSM events of all of them."""
        law: LawOutput = self.admittance.step(F_meas, self.dt, reach=box, hold=hold)
        if n == 1:
            return law
        events = list(law.events)
        for _ in range(min(n, _MAX_LAW_TICKS) - 1):
            law = self.admittance.step(F_meas, self.dt, reach=box, hold=hold)
            events += law.events
        if n > _MAX_LAW_TICKS:
            law = self.admittance.step(F_meas, (n - _MAX_LAW_TICKS) * self.dt, reach=box, hold=hold)
            events += law.events
        return dataclasses.replace(law, events=tuple(events))

    def _reach_push(self, vx: float, reach: float) -> float:
        """The walk command `vx` [m/s] raised toward v_max in the direction of the reach box's
        edge that the hands (at `reach` from the planned CoM [m]) are within `reach_push_band` of.

        Measured from the planned body, not from s_walk: at the edge the command must not depend
        on how well the body kept to the command's integral."""
        c, r, v_max = self.cfg.carry, self.reach, self.cfg.walk.v_max
        band = c.reach_push_band
        if band <= 0.0:
            return vx
        hi, lo = r.max - c.reach_margin, r.min + c.reach_margin
        forward = min(max((reach - (hi - band)) / band, 0.0), 1.0)
        backward = min(max(((lo + band) - reach) / band, 0.0), 1.0)
        if forward > 0.0:
            return max(vx, forward * v_max)
        if backward > 0.0:
            return min(vx, -backward * v_max)
        return vx

    def _reach_box(self, s_body: float) -> tuple[np.ndarray, np.ndarray]:
        """World box for the hands: the reach (less the margin) along the axis about the planned
        CoM, the lateral and vertical reach about the start across it."""
        c, r = self.cfg.carry, self.reach
        p0 = self._p_hands0
        if self.planar:
            # The reach (forward) and the lateral reach about the planned CoM in the heading
            # frame, as the world box around that rectangle (per world axis, as the law clamps)
            lat0 = float(self._reach_h0[1])
            corners = np.array([[f, l] for f in (r.min + c.reach_margin, r.max - c.reach_margin)
                                for l in (lat0 - c.lateral_reach, lat0 + c.lateral_reach)])
            world = self.walker.p_world_com_target[:2] + corners @ R_z2(self._theta).T
            lo = np.array([*world.min(axis=0), p0[2] - c.vertical_reach])
            hi = np.array([*world.max(axis=0), p0[2] + c.vertical_reach])
            return lo, hi
        lo_s, hi_s = s_body + r.min + c.reach_margin, s_body + r.max - c.reach_margin
        lo = np.array([p0[0] - c.lateral_reach, p0[1] - c.lateral_reach, p0[2] - c.vertical_reach])
        hi = np.array([p0[0] + c.lateral_reach, p0[1] + c.lateral_reach, p0[2] + c.vertical_reach])
        i = int(np.argmax(np.abs(self.axis)))
        if self.axis[i] > 0:
            lo[i], hi[i] = lo_s, hi_s
        else:
            lo[i], hi[i] = -hi_s, -lo_s
        return lo, hi

    def _footprints_key(self) -> tuple[int, float | None]:
        """Changes when the plan or the current support does (what the footprints depend on)."""
        return (self.walker.n_plans, self.walker.support_t_start)

    def _update_footprints(self) -> None:
        """Current and planned supports as of the last tick (slow next to a tick, so kept out of
        `step`: the telemetry's supports are those at the end of the previous tick)."""
        fp = self.walker.footprints()
        self._supports = tuple(
            Support(x=f.x, y=f.y, yaw=f.yaw, side=f.side) for group in (fp.current, *fp.planned) for f in group
        )
        self._supports_key = self._supports_wanted
