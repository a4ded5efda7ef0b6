"""Walking + whole-body IK core of the controller: placo's walk pattern generator and IK on Talos.

A pure object, no socket, no thread, no clock read (a caller that wants the IK solve's wall time
passes a `timer`): `WalkingController.step(cmd, p_world_hands)` is called once per control tick
(`WalkCfg.dt`) with a walking velocity command and the desired world position of the hands'
midpoint (the admittance output x), and returns joint position targets. Given the measured
state too, the hands hold that world position while the simulated body sways about the IK's
planned one with each step (`_sway`).

Reactive walking on placo 0.10.2: a fresh plan starts a walk from standing; while walking, a
replan from the current command at most every `replan_period` when `can_replan_supports`; after
`stop_delay` of zero command one closing step (`configure(0, 0, 0, 1)`), then the end of the
trajectory is held. The planned body trails the integral of the velocity command by about one
step period, since the foot in the air keeps its landing spot: a caller that feeds the body's
position back into the command puts that lag in its loop.

Replanning never runs inside `step`'s budget when the caller uses `do_pending_work()`: a (re)plan
requested at tick k is computed by `do_pending_work()`, which the service calls after publishing
tick k's targets (the idle part of the period), and applied at tick k + d (`replan_delay_ticks`).
If it has not been computed by then, `step` computes it first, so the outputs are the same
either way: identical inputs give identical targets (lockstep determinism).

The planner runs in this process, between ticks, not in a child process: a tick and a replan
fit together in one control period, and a child would add a round trip to every replan, would
have to ship trajectory samples (`WPGTrajectory` does not pickle) and would hold a second robot
model.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import placo

from control.walk_config import WalkCfg
from protocol.vocabulary import FootSide
from robot.description import kinematics_urdf_text, urdf_joints

__all__ = [
    "Footprint",
    "Footprints",
    "ReachLimits",
    "RobotState",
    "WalkCfg",
    "WalkCommand",
    "WalkingController",
    "clamp_reach",
    "walk_velocity",
]

LEG_PREFIX = "leg_"


@dataclass(frozen=True)
class RobotState:
    """A measured robot state: joint positions and the floating base (`base_link`) pose."""

    q: np.ndarray  # joint positions [rad], in the controller's `joint_names` order
    p_world_base: np.ndarray  # base_link position [m]
    quat_world_base: np.ndarray  # base_link orientation, quaternion (w, x, y, z)


@dataclass(frozen=True)
class WalkCommand:
    """A walking velocity in the robot's heading frame (x forward, the transport axis)."""

    vx: float = 0.0  # [m/s]
    vy: float = 0.0  # [m/s]
    wz: float = 0.0  # [rad/s]


@dataclass(frozen=True)
class ReachLimits:
    """Hand midpoint minus trunk along the forward axis: nominal and admissible range [m]."""

    nominal: float
    min: float
    max: float


@dataclass(frozen=True)
class Footprint:
    """One foot on the floor: world position and yaw."""

    side: FootSide  # LEFT or RIGHT
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]


@dataclass(frozen=True)
class Footprints:
    """The support now and the supports planned after it (for telemetry and the UI)."""

    current: tuple[Footprint, ...]
    planned: tuple[tuple[Footprint, ...], ...] = field(default_factory=tuple)


def walk_velocity(V: float, x_hand: float, x_trunk: float, reach: ReachLimits, k_c: float, v_max: float) -> float:
    """Walking speed along the transport axis that keeps the hands at their nominal reach.

    v_walk = V + k_c (x_hand - x_trunk - reach_nominal), capped to [-v_max, v_max]; V is the
    planner's (FSM) velocity, x_hand and x_trunk positions along the transport axis.
    """
    v = V + k_c * (x_hand - x_trunk - reach.nominal)
    return float(np.clip(v, -v_max, v_max))


def clamp_reach(x_hand: float, x_trunk: float, reach: ReachLimits) -> tuple[float, bool]:
    """Clamp a hand position (along the transport axis) into the arms' reach about the trunk.

    Returns the clamped position and whether it was clamped, so that the caller can stop
    integrating its admittance (anti-windup).
    """
    lo, hi = x_trunk + reach.min, x_trunk + reach.max
    clamped = min(max(x_hand, lo), hi)
    return clamped, clamped != x_hand


def _R_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _T_world_base(state: RobotState) -> np.ndarray:
    """The measured base_link pose as a 4x4 transform."""
    quat = np.asarray(state.quat_world_base, dtype=float)
    R_world_base = np.empty(9)
    mujoco.mju_quat2Mat(R_world_base, quat / np.linalg.norm(quat))
    T = np.eye(4)
    T[:3, :3] = R_world_base.reshape(3, 3)
    T[:3, 3] = state.p_world_base
    return T


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle [rad]) of the rotation matrix R."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R).ravel())
    w = np.empty(3)
    mujoco.mju_quat2Vel(w, quat, 1.0)
    return w


def _rotation(w: np.ndarray) -> np.ndarray:
    """The rotation matrix of the rotation vector w [rad]."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, w / angle, angle)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, quat)
    return R.reshape(3, 3)


def _frame_footprint(side: FootSide, T: np.ndarray) -> Footprint:
    return Footprint(side, float(T[0, 3]), float(T[1, 3]), float(np.arctan2(T[1, 0], T[0, 0])))


def _footprint(footstep) -> Footprint:
    side = FootSide.LEFT if footstep.side == placo.HumanoidRobot_Side.left else FootSide.RIGHT
    return _frame_footprint(side, footstep.frame)


@dataclass
class _Request:
    """A (re)plan asked for at one tick, to be applied at tick `k_apply`."""

    k_apply: int
    kind: str  # "plan" (fresh, from standing) or "replan"
    step: tuple[float, float, float]  # (dx [m], dy [m], dtheta [rad]) per step
    n_steps: int
    T_world_left: np.ndarray | None = None  # fresh plan only: feet and CoM at request time
    T_world_right: np.ndarray | None = None
    p_world_com: np.ndarray | None = None
    result: object = None  # the new WPGTrajectory once computed
    error: str | None = None  # why placo refused to (re)plan, if it did


class WalkingController:
    """Reactive walking and whole-body IK for Talos, one `step` per control tick."""

    def __init__(
        self,
        cfg: WalkCfg,
        state: RobotState,
        urdf_path: str | Path,
        joint_names: Sequence[str] | None = None,
        timer: Callable[[], float] | None = None,
    ) -> None:
        """Build the placo robot, planner and IK, starting from the measured `state`.

        `joint_names` is the order of `state.q` and of the returned targets (default: the
        URDF's revolute joints in file order; MuJoCo's order from the same URDF differs).
        `timer` (seconds, e.g. `time.perf_counter`) times each IK solve into `last_solve_ms`.
        """
        self.cfg = cfg
        self._timer = timer
        self.joint_names = (list(joint_names) if joint_names is not None
                            else [j.name for j in urdf_joints(urdf_path)])
        # without the meshes, which placo would load and the walker never uses
        self.robot = placo.HumanoidRobot(str(Path(urdf_path).parent), placo.Flags.ignore_collisions,
                                         kinematics_urdf_text(urdf_path))
        self._q_index = np.array([self.robot.get_joint_offset(n) for n in self.joint_names])
        self._ankle_index = {side: (self.joint_names.index(f"leg_{side}_5_joint"),
                                    self.joint_names.index(f"leg_{side}_6_joint")) for side in ("left", "right")}
        limits = {j.name: (j.lower, j.upper) for j in urdf_joints(urdf_path)}
        self._ankle_limits = {i: limits[self.joint_names[i]] for pair in self._ankle_index.values() for i in pair}
        self._tilt = np.zeros(3)  # [rad] the measured body's tilt off the IK's (`_stabilized`)
        self._tilt_rate = np.zeros(3)  # [rad/s]
        self._tilt_seen = False
        self._set_state(state)

        self.k = 0  # ticks done
        self.t = 0.0  # time of the last tick [s]
        self._build_ik()
        self._build_walk()

        T_trunk = self.robot.get_T_world_trunk()
        self._yaw0 = float(placo.frame_yaw(T_trunk[:3, :3]))
        R_yaw0_T = _R_z(self._yaw0).T
        T_l = self.robot.get_T_world_frame("left_hand")
        T_r = self.robot.get_T_world_frame("right_hand")
        self._p_hands0 = 0.5 * (T_l[:3, 3] + T_r[:3, 3])
        # Hand offsets from their midpoint and orientations, in the initial heading frame.
        self._hand_offsets = {
            "left": R_yaw0_T @ (T_l[:3, 3] - self._p_hands0),
            "right": R_yaw0_T @ (T_r[:3, 3] - self._p_hands0),
        }
        self._hand_R = {"left": R_yaw0_T @ T_l[:3, :3], "right": R_yaw0_T @ T_r[:3, :3]}
        forward0 = _R_z(self._yaw0)[:, 0]
        nominal = float(forward0 @ (self._p_hands0 - T_trunk[:3, 3]))
        self.reach = ReachLimits(nominal, nominal - cfg.reach_backward, nominal + cfg.reach_forward)
        self._p_world_hands = self._p_hands0.copy()
        # The measured body's displacement [m] and rotation [rad] of the hands, low-passed (`_sway`)
        self._d_world_body = np.zeros(3)
        self._w_world_body = np.zeros(3)
        self._d_world_sway = np.zeros(3)  # [m] their fast parts, which the hand targets hold against
        self._w_world_sway = np.zeros(3)  # [rad]
        self._command_lag = 1  # [ticks] how late the commands act (see `step`)
        self._hold = 0.0  # how much of them: 1 walking, 0 standing, ramps between
        self._cmd_speed = 0.0  # [m/s] the last walk command's speed on the ground

        self._traj: Any = None  # the placo WPGTrajectory being followed, None when standing
        self._stopping = False
        self._t_last_replan = 0.0
        self._t_plan_refused = -math.inf  # when placo last refused a first plan [s]
        self._zero_since: float | None = None
        self._request: _Request | None = None
        self.n_failed_plans = 0  # (re)plans placo refused (the walk went on on the last trajectory)
        self.last_plan_error: str | None = None
        self.last_solve_ms = 0.0  # wall time of the last IK solve [ms], with a `timer` only
        self.n_plans = 0
        # The planned trunk yaw of the last tick [rad] (the trajectory's, or the standing target's)
        self.yaw_planned = float(placo.frame_yaw(np.array(self.tasks.trunk_orientation_task.R_world_frame)))

    # ----------------------------------------------------------------------------------- setup

    def _set_state(self, state: RobotState) -> None:
        q = np.asarray(state.q, dtype=float)
        if q.shape != (len(self.joint_names),):
            raise ValueError(f"RobotState.q: expected {len(self.joint_names)} joints, got shape {q.shape}")
        self.robot.set_T_world_fbase(_T_world_base(state))
        for name, value in zip(self.joint_names, q, strict=True):
            self.robot.set_joint(name, float(value))
        self.robot.update_kinematics()

    def _build_ik(self) -> None:
        cfg, robot = self.cfg, self.robot
        solver = robot.make_solver()
        solver.mask_fbase(False)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        solver.dt = cfg.dt
        tasks = placo.WalkTasks()
        tasks.initialize_tasks(solver, robot)
        tasks.com_task.configure("com", "soft", cfg.com_weight)
        tasks.left_foot_task.configure("left_foot", "soft", cfg.feet_weight, cfg.feet_weight)
        tasks.right_foot_task.configure("right_foot", "soft", cfg.feet_weight, cfg.feet_weight)
        tasks.trunk_orientation_task.configure("trunk_orientation", "soft", cfg.trunk_orientation_weight)
        # Hold exactly the measured stance until a walk starts.
        tasks.com_task.target_world = robot.com_world()
        tasks.left_foot_task.T_world_frame = robot.get_T_world_left()
        tasks.right_foot_task.T_world_frame = robot.get_T_world_right()
        tasks.trunk_orientation_task.R_world_frame = robot.get_T_world_trunk()[:3, :3]

        self._hand_tasks = {}
        for side in ("left", "right"):
            task = solver.add_frame_task(f"{side}_hand", robot.get_T_world_frame(f"{side}_hand"))
            task.configure(f"{side}_hand", "soft", cfg.hand_position_weight, cfg.hand_orientation_weight)
            self._hand_tasks[side] = task
        posture = solver.add_joints_task()
        posture.set_joints({n: robot.get_joint(n) for n in robot.joint_names() if not n.startswith(LEG_PREFIX)})
        posture.configure("posture", "soft", cfg.posture_weight)
        solver.add_regularization_task(cfg.regularization)
        self.solver, self.tasks = solver, tasks

    def _build_walk(self) -> None:
        cfg, robot = self.cfg, self.robot
        p = placo.HumanoidParameters()
        p.single_support_duration = cfg.single_support_duration
        p.single_support_timesteps = cfg.single_support_timesteps
        p.double_support_ratio = cfg.double_support_ratio
        p.startend_double_support_ratio = cfg.startend_double_support_ratio
        p.planned_timesteps = cfg.planned_timesteps
        sole_z = 0.5 * (robot.get_T_world_left()[2, 3] + robot.get_T_world_right()[2, 3])
        self.com_height = cfg.com_height if cfg.com_height is not None else float(robot.com_world()[2] - sole_z)
        p.walk_com_height = self.com_height
        p.walk_foot_height = cfg.foot_height
        p.feet_spacing = cfg.feet_spacing
        p.foot_length = cfg.foot_length
        p.foot_width = cfg.foot_width
        p.zmp_margin = cfg.zmp_margin
        p.walk_max_dx_forward = cfg.max_step_forward
        p.walk_max_dx_backward = cfg.max_step_backward
        p.walk_max_dy = cfg.max_step_lateral
        p.walk_max_dtheta = cfg.max_step_yaw
        R_trunk = robot.get_T_world_trunk()[:3, :3]
        p.walk_trunk_pitch = float(np.arcsin(np.clip(-R_trunk[2, 0], -1.0, 1.0)))  # keep the posture's
        self.params = p
        self.walk = placo.WalkPatternGenerator(robot, p)
        self.planner = placo.FootstepsPlannerRepetitive(p)
        self.step_period = cfg.single_support_duration * (1.0 + cfg.double_support_ratio)  # [s]

    def settle(self) -> None:
        """Stand on the measured feet put flat on the floor where they are, the CoM over their
        midpoint (at its measured height) and the trunk without roll, until a walk starts: the
        stance a controller taking over a robot found in use holds (a foot still in the air, a
        body swaying after a step), and the start of its next walk plan."""
        robot, tasks = self.robot, self.tasks
        T_left = placo.flatten_on_floor(robot.get_T_world_left())
        T_right = placo.flatten_on_floor(robot.get_T_world_right())
        tasks.left_foot_task.T_world_frame = T_left
        tasks.right_foot_task.T_world_frame = T_right
        com = robot.com_world().copy()
        com[:2] = 0.5 * (T_left[:2, 3] + T_right[:2, 3])
        tasks.com_task.target_world = com
        yaw = float(placo.frame_yaw(robot.get_T_world_trunk()[:3, :3]))
        pitch = self.params.walk_trunk_pitch
        R_pitch = np.array([[np.cos(pitch), 0.0, np.sin(pitch)], [0.0, 1.0, 0.0], [-np.sin(pitch), 0.0, np.cos(pitch)]])
        tasks.trunk_orientation_task.R_world_frame = _R_z(yaw) @ R_pitch

    # ------------------------------------------------------------------------------ properties

    @property
    def is_walking(self) -> bool:
        """Whether a walk trajectory is being followed (stepping, or closing the last step)."""
        return self._traj is not None

    @property
    def T_world_trunk(self) -> np.ndarray:
        """The trunk frame of the IK's (commanded) posture."""
        return self.robot.get_T_world_trunk().copy()

    @property
    def p_world_trunk(self) -> np.ndarray:
        """The trunk position of the IK's (commanded) posture [m]."""
        return self.robot.get_T_world_trunk()[:3, 3].copy()

    @property
    def p_world_com(self) -> np.ndarray:
        """The CoM of the IK's (commanded) posture [m]."""
        return self.robot.com_world().copy()

    @property
    def p_world_com_target(self) -> np.ndarray:
        """The planned CoM target of the last tick [m]."""
        return np.array(self.tasks.com_task.target_world)

    @property
    def p_world_hands(self) -> np.ndarray:
        """The hands' midpoint of the IK's posture [m]."""
        T_l = self.robot.get_T_world_frame("left_hand")
        T_r = self.robot.get_T_world_frame("right_hand")
        return 0.5 * (T_l[:3, 3] + T_r[:3, 3])

    def p_world_wrist_sensors(self) -> tuple[np.ndarray, np.ndarray]:
        """The left and right wrist force-torque sensors (the wrenches' torque reference points)
        of the IK's posture [m]."""
        return (self.robot.get_T_world_frame("wrist_left_ft_link")[:3, 3].copy(),
                self.robot.get_T_world_frame("wrist_right_ft_link")[:3, 3].copy())

    @property
    def p_world_hands_target(self) -> np.ndarray:
        """The hands' midpoint target of the last tick [m]."""
        return self._p_world_hands.copy()

    @property
    def support_t_start(self) -> float | None:
        """When the support the robot stands on began [s], None when standing (no trajectory):
        it changes at each support change, as the footprints do."""
        if self._traj is None:
            return None
        return float(self._current_support().t_start)

    def hand_targets(self) -> dict[str, np.ndarray]:
        """The left/right hand frame targets (4x4) of the last tick."""
        return {side: np.array(task.T_world_frame) for side, task in self._hand_tasks.items()}

    def q_targets(self) -> np.ndarray:
        """Joint position targets [rad] in `joint_names` order."""
        return self.robot.state.q[self._q_index].copy()

    def footprints(self) -> Footprints:
        """The current support footprint(s) and the planned ones after it."""
        if self._traj is None:
            return Footprints(
                (
                    _frame_footprint(FootSide.LEFT, np.array(self.tasks.left_foot_task.T_world_frame)),
                    _frame_footprint(FootSide.RIGHT, np.array(self.tasks.right_foot_task.T_world_frame)),
                )
            )
        current = self._current_support()
        planned = tuple(
            tuple(_footprint(fs) for fs in s.footsteps)
            for s in self._traj.get_supports()
            if s.t_start > current.t_start
        )
        return Footprints(tuple(_footprint(fs) for fs in current.footsteps), planned)

    # -------------------------------------------------------------------------------- the tick

    def step(
        self,
        cmd: WalkCommand,
        p_world_hands: np.ndarray | None = None,
        measured: RobotState | None = None,
        ticks: int = 1,
        hands_yaw: float | None = None,
        command_lag: int = 1,
    ) -> np.ndarray:
        """Advance `ticks` ticks: follow `cmd`, put the hands' midpoint at `p_world_hands` (world,
        [m]; None keeps the last target); return joint position targets in `joint_names` order.

        `hands_yaw` [rad] turns the hands' grasp about the vertical through their midpoint to
        that world yaw (the planar law's ψ); None turns it with the planned trunk.

        With the `measured` state (its base pose; its q is not read), the hands hold their world
        target while the measured body sways about the IK's (see `_sway`). `command_lag` is how
        many ticks before the measured state the command then in force answered (the state's
        `command_tick`; 1 on time): a later one means the sway measured is older than the
        targets it corrects.

        More than one tick (states the caller skipped) jumps the trajectory's time by all of
        them, so that the planned gait keeps the simulator's clock: the IK solves once, at the
        new time, with its velocity limits over the time elapsed."""
        if ticks < 1:
            raise ValueError(f"ticks={ticks!r}: must be at least 1")
        self.k += ticks
        self.t = self.k * self.cfg.dt
        dt = ticks * self.cfg.dt  # [s] since the last tick
        if self._request is not None and self._request.k_apply <= self.k:
            self._apply_request()
        self._update_walk_state(cmd)
        self._cmd_speed = math.hypot(cmd.vx, cmd.vy)  # [m/s]
        if p_world_hands is not None:
            self._p_world_hands = np.asarray(p_world_hands, dtype=float).copy()
        self._command_lag = command_lag
        if measured is not None:
            self._d_world_sway, self._w_world_sway = self._sway(measured, dt)

        if self._traj is not None:
            t = min(self.t, self._traj.t_end)
            self.tasks.update_tasks_from_trajectory(self._traj, t)
            yaw = float(placo.frame_yaw(self._traj.get_R_world_trunk(t)))
            if self.t >= self._traj.t_end and self._request is None:
                self._traj = None  # the end double support is over: stand on the last targets
                self._stopping = False
        else:
            yaw = float(placo.frame_yaw(np.array(self.tasks.trunk_orientation_task.R_world_frame)))
        self.yaw_planned = yaw
        R_dyaw = _R_z(yaw if hands_yaw is None else hands_yaw)
        R_hold = _rotation(-self._w_world_sway)
        for side, task in self._hand_tasks.items():
            T = np.eye(4)
            T[:3, :3] = R_hold @ R_dyaw @ self._hand_R[side]
            T[:3, 3] = self._p_world_hands - self._d_world_sway + R_hold @ R_dyaw @ self._hand_offsets[side]
            task.T_world_frame = T

        t1 = self._timer() if self._timer is not None else 0.0
        self.solver.dt = dt
        self.solver.solve(True)
        self.robot.update_kinematics()
        if self._timer is not None:
            self.last_solve_ms = (self._timer() - t1) * 1e3
        return self._stabilized(self.q_targets())

    def _stance_sides(self) -> tuple[str, ...]:
        """The feet on the floor in the plan: both while standing or in double support."""
        if self._traj is None:
            return ("left", "right")
        return tuple("left" if fs.side == placo.HumanoidRobot_Side.left else "right"
                     for fs in self._current_support().footsteps)

    def ankle_tilt_feedback(self) -> tuple[float, float]:
        """The stance ankles' correction [rad] for the measured tilt: (roll about the planned
        heading, pitch about its left), before the clip at `tilt_max`. See `_stabilized`."""
        cfg = self.cfg
        e = cfg.tilt_gain * self._tilt + cfg.tilt_rate_gain * self._tilt_rate  # world rotation vector
        c, s = math.cos(self.yaw_planned), math.sin(self.yaw_planned)
        return c * e[0] + s * e[1], -s * e[0] + c * e[1]

    def _stabilized(self, q: np.ndarray) -> np.ndarray:
        """The IK's joint targets with the stance ankles turned against the measured body's tilt.

        The IK plans a posture and the walk pattern generator a CoM that keeps the ZMP in the
        support; the simulated body tilts off that plan with each step (the soles roll, the servos
        give under the beam and the partner's pull), and nothing else in the walker sees it. The
        ankle strategy of a position-controlled humanoid's stabilizer answers it: each stance
        ankle's pitch and roll targets move by the measured tilt off the IK's (the fast part of the
        rotation `_sway` measures, in the planned heading's frame) times `tilt_gain`, plus its rate
        times `tilt_rate_gain`. A body leaning forward by θ has its ankles' targets turned by
        `tilt_gain` θ the other way, which moves the centre of pressure forward under the sole and
        pushes the body back. The swing foot is left alone (turned, it would land on its edge); the
        correction is clipped at `tilt_max` and at the ankles' joint limits."""
        cfg = self.cfg
        if (cfg.tilt_gain == 0.0 and cfg.tilt_rate_gain == 0.0) or not self._tilt_seen:
            return q
        roll, pitch = (float(np.clip(v, -cfg.tilt_max, cfg.tilt_max)) for v in self.ankle_tilt_feedback())
        for side in self._stance_sides():
            i_pitch, i_roll = self._ankle_index[side]
            # the ankles' axes: pitch about the foot's y, roll about its x (Talos' leg_*_5, leg_*_6)
            q[i_pitch] = np.clip(q[i_pitch] + pitch, *self._ankle_limits[i_pitch])
            q[i_roll] = np.clip(q[i_roll] + roll, *self._ankle_limits[i_roll])
        return q

    def do_pending_work(self) -> bool:
        """Compute a requested (re)plan now (call after publishing a tick's targets); returns
        whether there was one to compute."""
        req = self._request
        if req is None or req.result is not None or req.error is not None:
            return False
        t_apply = req.k_apply * self.cfg.dt
        self.planner.configure(*req.step, req.n_steps)
        try:
            if req.kind == "plan":
                footsteps = self.planner.plan(placo.HumanoidRobot_Side.left, req.T_world_left, req.T_world_right)
                supports = placo.FootstepsPlanner.make_supports(
                    footsteps, t_apply, True, self.params.has_double_support(), True
                )
                req.result = self.walk.plan(supports, req.p_world_com, t_apply)
            else:
                supports = self._replan_supports(t_apply)
                req.result = self.walk.replan(supports, self._traj, t_apply)
        except RuntimeError as exc:
            # placo refuses some replans near support boundaries ("Trying to add a point in a cubic
            # spline before a previous one"): keep walking on the current trajectory and ask again
            # at the next replan period. Deterministic, like the rest of the planning.
            req.error = self.last_plan_error = str(exc)
            self.n_failed_plans += 1
        return True

    # ------------------------------------------------------------------------------ internals

    def _sway(self, measured: RobotState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """How the measured body's sway about the IK's moves the hands: (d [m], w [rad]), world.

        The IK plans its own floating base; the simulated base follows it only roughly (it sways
        differently with each step), and the arms' joint targets carry the hands with it. The
        discrepancy is the rigid motion T_world_base_meas · T_world_base_ik⁻¹ of the IK's posture
        of the last tick (which the measured state answers): a rotation w (rotation vector) and
        the displacement d it gives the hands' midpoint. Their slow parts (a body that ends its
        steps a few centimetres off the plan) are left to the reach and the admittance: the arms
        would spend their reach on them; a low-pass of time constant `body_drift_tau` splits them
        off. The fast parts, `hold_hands_gain` times, are what the hand targets are moved against,
        so that the hands hold their world trajectory while the trunk sways; the displacement at
        most `hold_hands_max`, the sway's size: a body that lurches further off its plan (a fast
        walk braking) keeps the beam with it, and the beam and the partner steady it. Only the
        sway along the planned heading and in height, and the tilts (roll, pitch), are held:
        across the heading the body shifts over each stance foot, and about the vertical it
        twists with each step, and hands held against those turn the grasp against the body's
        own turn (round a corner the body turned late and the beam swung 15° off its heading);
        the planar law (`control.planar`) answers them through the wrists. The hold
        fades in over `hold_fade` as a walk starts and out as soon as the command is zero: a
        standing body does not sway (holding would only make the arms creep as it settles under
        the load), and a body braking to a stop is steadied through its arms by the beam. It
        fades out too while the walk command is faster than `hold_pace_max` (a brisk body lurches
        off its plan by more than its sway), and while the caller skips states (a loaded
        real-time rig) or its commands act late (`command_lag`): the hold answers the sway of the
        state it is given, which is then a tick or more old, and the body held so late fell
        braking out of a walk back where one that rode with the beam stood (in process, the
        passive follower with its commands 30 ms late fell in the paper task; with the hold
        faded it follows)."""
        cfg = self.cfg
        T_ik = self.robot.get_T_world_fbase()
        T_meas = _T_world_base(measured)
        R = T_meas[:3, :3] @ T_ik[:3, :3].T
        p_hands = self.p_world_hands
        d = R @ (p_hands - T_ik[:3, 3]) + T_meas[:3, 3] - p_hands
        w = _rotation_vector(R)
        alpha = dt / (cfg.body_drift_tau + dt)  # over the dt [s] since the last tick
        self._d_world_body += alpha * (d - self._d_world_body)
        self._w_world_body += alpha * (w - self._w_world_body)
        tilt = w - self._w_world_body  # its fast part (the slow one: a body settled a little off its plan)
        self._tilt_rate = (tilt - self._tilt) / dt if self._tilt_seen else np.zeros(3)
        self._tilt, self._tilt_seen = tilt, True
        step = dt / cfg.hold_fade
        # no state skipped since the last one, and the commands act on time
        every_state = dt < 1.5 * cfg.dt and self._command_lag <= 1
        brisk = self._cmd_speed > cfg.hold_pace_max
        holding = self.is_walking and self._zero_since is None and every_state and not brisk
        self._hold = min(self._hold + step, 1.0) if holding else max(self._hold - step, 0.0)
        g = cfg.hold_hands_gain * self._hold
        d_fast = g * (d - self._d_world_body)
        w_fast = g * (w - self._w_world_body)
        # Along the heading and in height only, and no twist about the vertical
        lateral = _R_z(float(np.arctan2(T_ik[1, 0], T_ik[0, 0])))[:, 1]
        d_fast -= float(lateral @ d_fast) * lateral
        w_fast[2] = 0.0
        n = float(np.linalg.norm(d_fast))
        if n > cfg.hold_hands_max:
            d_fast *= cfg.hold_hands_max / n
        return d_fast, w_fast

    def _current_support(self):
        """The trajectory's support at the last tick (its last one once the tick is past its end)."""
        return self._traj.get_support(min(self.t, self._traj.t_end))

    def _apply_request(self) -> None:
        req = self._request
        assert req is not None  # called when a request is due
        if req.result is None:
            self.do_pending_work()  # not computed in the idle time: compute it now, same result
        if req.error is not None:
            self._t_last_replan = req.k_apply * self.cfg.dt
            if req.kind == "plan":
                self._t_plan_refused = self._t_last_replan
            self._request = None
            return
        self._traj = req.result
        self._t_last_replan = req.k_apply * self.cfg.dt
        self._stopping = req.n_steps == 1 and req.step == (0.0, 0.0, 0.0)
        self.n_plans += 1
        self._request = None

    def _can_replan(self, t: float) -> bool:
        """Whether the trajectory can be replanned at `t`: placo's `can_replan_supports` (a
        single support whose next support is not the end), or a walking double support.

        placo refuses double supports, but then a command that arrives during a double support
        (or in the last replan period before it) is only taken at the next single support, whose
        swing foot already flies to the landing spot planned from the old command: the body then
        goes on the old way for two steps instead of one. In a double support no foot is in the
        air, so the next swing can take the new command; see `_replan_supports`.
        """
        traj = self._traj
        if self.walk.can_replan_supports(traj, t):
            return True
        current = traj.get_support(t)
        return bool(current.is_both() and not current.start and not current.end and not traj.get_next_support(t, 1).end)

    def _replan_supports(self, t: float):
        """The supports of a replan at `t` from the planner's configured step.

        A single support goes through placo's `replan_supports` (the swing foot keeps its landing
        spot). A double support is kept, and the foot that lifts next (the trailing one) is
        placed from the new command: the same supports as placo's own double-support branch of
        `replan_supports` (which `can_replan_supports` never lets run). The elapsed part of the
        current support counts from the time its `elapsed_ratio` refers to: the current
        trajectory's start (`t_start`) if it began inside this support, else the support's
        start (a refused replan leaves both as they were; the controller's last replan time,
        which placo's example passes, is later than that after a refused replan).
        """
        traj = self._traj
        current = traj.get_support(t)
        left, right = placo.HumanoidRobot_Side.left, placo.HumanoidRobot_Side.right
        # Elapsed part of the current support, from the time its `elapsed_ratio` refers to: the
        # start of its trajectory part (the current trajectory's start if it was (re)planned
        # inside this support). A double support's own `t_start` is that of the single support
        # before it (placo's make_supports), so it can't be used.
        elapsed_ratio = current.elapsed_ratio + (t - traj.get_part_t_start(t)) / (
            self.walk.support_default_duration(current) * current.time_ratio
        )
        if current.is_both():
            # The foot that lifts next is the one the next (single) support does not stand on.
            flying = placo.HumanoidRobot.other_side(traj.get_next_support(t, 1).side())
            n_drop = 1  # [single(flying), double(flying, support), single(support), ...]
            T_left, T_right = current.footstep_frame(left), current.footstep_frame(right)
        elif elapsed_ratio < self.cfg.swing_retarget_ratio - 1e-9:
            # Early in the swing: the swing foot's landing spot is replanned too. placo rebuilds
            # the swing trajectory from the foot's current position and velocity at every replan
            # (as its own update_supports does when it moves the landing), so the foot target
            # stays continuous.
            support = current.side()
            flying = placo.HumanoidRobot.other_side(support)
            n_drop = 2  # [single(flying), double(flying, support), single(support), ...]
            T_landing = traj.get_next_support(t, 1).footstep_frame(flying)  # dropped: any frame
            T_support = current.footstep_frame(support)
            T_left, T_right = (T_support, T_landing) if support == left else (T_landing, T_support)
        else:
            return self.walk.replan_supports(self.planner, traj, t, traj.t_start)
        footsteps = self.planner.plan(flying, T_left, T_right)
        supports = placo.FootstepsPlanner.make_supports(
            footsteps, current.t_start, False, self.params.has_double_support(), True
        )
        for _ in range(n_drop):  # supports already over: the plan starts on the current one
            del supports[0]
        supports[0].t_start = current.t_start
        supports[0].elapsed_ratio = elapsed_ratio
        supports[0].time_ratio = current.time_ratio
        return supports

    def _step_of(self, cmd: WalkCommand) -> tuple[float, float, float]:
        cfg, T = self.cfg, self.step_period
        vx = float(np.clip(cmd.vx, -cfg.v_max, cfg.v_max))
        vy_cap = cfg.vy_cap(vx)
        vy = float(np.clip(cmd.vy, -vy_cap, vy_cap))
        wz = float(np.clip(cmd.wz, -cfg.wz_max, cfg.wz_max))
        return (vx * T, vy * T, wz * T)

    def _update_walk_state(self, cmd: WalkCommand) -> None:
        cfg = self.cfg
        moving = max(abs(cmd.vx), abs(cmd.vy)) > cfg.v_zero or abs(cmd.wz) > cfg.v_zero
        if moving:
            self._zero_since = None
        elif self._zero_since is None:
            self._zero_since = self.t
        if self._request is not None:
            return
        k_apply = self.k + cfg.replan_delay_ticks
        t_apply = k_apply * cfg.dt
        if self._traj is None:
            # a refused first plan is asked again a replan period later, not on every tick
            refused_lately = t_apply - self._t_plan_refused < cfg.replan_period - 1e-9
            if moving and not refused_lately:
                self._request = _Request(
                    k_apply,
                    "plan",
                    self._step_of(cmd),
                    cfg.planned_steps,
                    placo.flatten_on_floor(self.robot.get_T_world_left()),
                    placo.flatten_on_floor(self.robot.get_T_world_right()),
                    self.robot.com_world().copy(),
                )
            return
        if t_apply - self._t_last_replan < cfg.replan_period - 1e-9:
            return
        if t_apply >= self._traj.t_end or not self._can_replan(t_apply):
            return
        if moving:
            self._request = _Request(k_apply, "replan", self._step_of(cmd), cfg.planned_steps)
        elif not self._stopping:
            if self._zero_since is not None and self.t - self._zero_since >= cfg.stop_delay - 1e-9:
                self._request = _Request(k_apply, "replan", (0.0, 0.0, 0.0), 1)
            else:
                self._request = _Request(k_apply, "replan", (0.0, 0.0, 0.0), cfg.planned_steps)
