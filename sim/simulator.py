"""The simulator's pure core: Talos carrying a beam with a simulated person, stepped on demand.

No clock, thread, socket or environment variable: the caller decides when a control tick
happens (`step_control()`), what the joint targets are (`apply_command()`) and where the leader's
hand goes (`set_leader_target()`); `state()` returns copies. Same calls, same bits.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from robot.description import ROBOT_NAME, RobotDescription, load_description
from sim.config import SimCfg
from sim.leader import LeaderArm
from sim.posture import StandingPosture, standing_posture
from sim.safe_hold import SIDES, CaptureSteps, capture_stride
from sim.scene import build_scene
from sim.stats import RunningQuantile

# The torque ratio's histogram: 10 000 bins over [0, torque_scale] resolve it to 1e-4 of the
# clamp, finer than the three digits a report prints.
TORQUE_RATIO_BINS = 10_000


@dataclass(frozen=True)
class SimulatorState:
    """The world after control tick `tick` (world frame, SI units; arrays are copies)."""

    t: float  # [s] simulation time
    tick: int  # control ticks since reset
    base_pos: np.ndarray  # [3] [m] base_link origin
    base_quat: np.ndarray  # [4] (w, x, y, z)
    q: np.ndarray  # [32] [rad] joint order of `ModelInfo.joint_names`
    dq: np.ndarray  # [32] [rad/s]
    beam_pos: np.ndarray  # [3] [m] beam centre (its centre of mass)
    beam_quat: np.ndarray  # [4] (w, x, y, z); identity = the beam along +x
    beam_vel: np.ndarray  # [6] [m/s, rad/s] linear (of the centre) then angular
    wrench_left: np.ndarray  # [6] [N, N·m] force, then torque about the wrist sensor, BY the left hand ON the beam
    wrench_right: np.ndarray  # [6] [N, N·m] same for the right hand
    ft_pos_left: np.ndarray  # [3] [m] the left wrist sensor (the wrench's torque reference point)
    ft_pos_right: np.ndarray  # [3] [m]
    leader_force: np.ndarray  # [3] [N] applied by the leader on the beam's far handle
    leader_target: np.ndarray  # [3] [m] the leader hand's smoothed position (where its spring pulls to)
    leader_active: bool  # the last set_leader_target() gave a target
    leader_grip: bool  # the leader holds the beam
    leader_handle_pos: np.ndarray  # [3] [m] the beam's far handle
    feet_contact: tuple[bool, bool]  # (left, right) sole touches the floor
    fallen: bool
    peak_torque_ratio: float  # max over joints and ticks since reset of |actuator force| / URDF effort
    p99_torque_ratio: float  # 99th percentile over ticks since reset of the tick's max over joints of that ratio
    # the tick of the state that the joint targets in force answer (`apply_command`'s `answers`);
    # -1 for targets that answer none (the standing posture, a safe hold, a caller that did not say)
    command_tick: int = -1


@dataclass(slots=True)
class RawState:
    """What `Simulator.snapshot()` copies out of MjData (and the leader) between two steps.

    Arrays are fresh copies owned by the snapshot; `Simulator.state_of()` turns it into a
    `SimulatorState`. Gathered layouts: `qpos` = base (7), joints (n), beam (7); `qvel` =
    joints (n), beam (6).
    """

    t: float  # [s]
    tick: int
    qpos: np.ndarray
    qvel: np.ndarray
    sensordata: np.ndarray  # all sensors (wrist force, torque, pose, subtree CoM; sole loads)
    leader_force: list[float]  # [N]
    leader_p_hand: list[float]  # [m]
    leader_active: bool
    leader_grip: bool
    peak_tau: np.ndarray  # [N·m] per joint since reset
    p99_ratio: float  # 99th percentile over ticks of the max torque ratio over joints
    noise: np.ndarray | None  # (2, 6) standard normal draws for the sensor noise, if configured
    command_tick: int = -1  # the tick the targets in force answer (-1: none)


@dataclass(frozen=True)
class ModelInfo:
    """What a client needs to interpret states and to command the robot (fixed for a model)."""

    robot: str
    joint_names: tuple[str, ...]
    joint_lower: tuple[float, ...]  # [rad]
    joint_upper: tuple[float, ...]  # [rad]
    effort_limits: tuple[float, ...]  # [N·m] the URDF's
    dt_physics: float  # [s]
    dt_control: float  # [s]
    n_substeps: int
    gravity: float  # [m/s²]
    beam_mass: float  # [kg]
    beam_length: float  # [m]
    leader_handle_pos: tuple[float, float, float]  # [m] where the leader's hand starts (the far handle)
    leader_weight_share: float  # [-] fraction of the beam's weight the leader carries
    robot_handle_left: tuple[float, float, float]  # [m] nominal left robot handle (posture's left hand)
    robot_handle_right: tuple[float, float, float]  # [m]
    hand_left: tuple[float, float, float]  # [m] left grasp point in the initial (settled) state
    hand_right: tuple[float, float, float]  # [m]
    standing_q: tuple[float, ...]  # [rad] the standing posture's joint targets, joint order above
    standing_base_pos: tuple[float, float, float]  # [m]
    standing_base_quat: tuple[float, float, float, float]  # (w, x, y, z)


def _vec(value: object, n: int, field: str) -> np.ndarray:
    a = np.array(value, dtype=float)  # a copy: the caller may reuse their buffer
    if a.shape != (n,):
        raise ValueError(f"{field}: expected {n} values, got shape {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        raise ValueError(f"{field}: non-finite value at index {int(np.flatnonzero(bad)[0])}")
    return a


class Simulator:
    """Talos + beam + leader in MuJoCo; one `step_control()` is one control tick."""

    def __init__(
        self,
        cfg: SimCfg | None = None,
        description: RobotDescription | None = None,
        cache_dir: Path | None = None,
    ) -> None:
        self.cfg = cfg = cfg if cfg is not None else SimCfg()
        self.description = description if description is not None else load_description(cache_dir)
        self.posture: StandingPosture = standing_posture(self.description, cfg.posture, cache_dir)
        self._cache_dir = cache_dir
        self.model, self.index, qpos_init = build_scene(self.description, cfg, self.posture)
        self.data = mujoco.MjData(self.model)
        idx = self.index
        self.joint_names = tuple(j.name for j in idx.joints)
        self._lower = np.array([j.lower for j in idx.joints])
        self._upper = np.array([j.upper for j in idx.joints])
        self._lo_tol = self._lower - cfg.joint_limit_tolerance  # [rad] commands beyond are refused
        self._hi_tol = self._upper + cfg.joint_limit_tolerance
        self._inv_effort = 1.0 / idx.effort
        self._n_substeps = cfg.n_substeps
        self._q_standing = self.posture.q_in(self.joint_names)

        # Views into MjData and scratch buffers, made once: the tick allocates almost nothing.
        d = self.data
        ba, bv = idx.beam_qpos_adr, idx.beam_dof_adr
        self._beam_q = d.qpos[ba : ba + 7]  # position, then quaternion (w, x, y, z)
        self._beam_v = d.qvel[bv : bv + 6]  # linear (world), then angular (beam frame)
        self._beam_xfrc = d.xfrc_applied[idx.beam_body]
        self._r_leader = [float(v) for v in idx.beam_handle_leader]
        self._act_force = d.actuator_force
        self._tau_abs = np.zeros(len(idx.joints))
        self._peak_tau = np.zeros(len(idx.joints))  # [N·m] max |actuator force| per joint since reset
        self._ratio = np.zeros(len(idx.joints))  # this tick's |actuator force| / URDF effort
        self._p99_ratio = RunningQuantile(0.99, cfg.actuator.torque_scale, TORQUE_RATIO_BINS)
        self._ft_mass = [float(self.model.body_subtreemass[b]) for b in idx.ft_bodies]
        noise = cfg.noise
        self._bias = np.concatenate([noise.force_bias, noise.torque_bias])
        self._noise_std = np.repeat([noise.force_std, noise.torque_std], 3)
        self._noisy = bool(self._bias.any() or self._noise_std.any())
        self._cos_fallen_tilt = float(np.cos(cfg.fallen_tilt))
        # Gather indices for state(): a few takes from MjData instead of many small slices.
        ba, bda = idx.base_qpos_adr, idx.beam_qpos_adr
        self._qpos_take = np.r_[ba : ba + 7, idx.qpos_adr, bda : bda + 7]  # base, joints, beam
        self._qvel_take = np.r_[idx.dof_adr, idx.beam_dof_adr : idx.beam_dof_adr + 6]  # joints, beam
        n = len(idx.joints)
        self._n_joints = n
        self._ft_weight = [m * cfg.gravity for m in self._ft_mass]  # [N] weight of each sensor's subtree
        # sensordata addresses, per side: force, torque, site position, site quaternion, subtree
        # centre of mass, sole load (state_of() reads them out of one copy of sensordata)
        self._sensor_adr = [
            (idx.ft_force_adr[i], idx.ft_torque_adr[i], idx.ft_pos_adr[i], idx.ft_quat_adr[i],
             idx.hand_com_adr[i], idx.sole_touch_adr[i]) for i in (0, 1)
        ]

        d.qpos[:] = qpos_init
        d.ctrl[:] = self._q_standing
        mujoco.mj_forward(self.model, d)
        self._leader_handle0 = self._leader_handle()[0]  # the far handle as built [m]
        self.leader = LeaderArm(cfg.leader, cfg.beam.mass * cfg.gravity, self._leader_handle0)
        self._nominal_hands = tuple(d.site_xpos[self.model.site(f"{s}_hand").id].copy() for s in ("left", "right"))

        # Settle once under the standing targets (servo sag, sole and weld compliance), so that
        # the recorded initial state is a static equilibrium and nothing moves at t = 0. First
        # half: the leader's hand follows the handle (spring slack: the leader carries exactly its
        # feed-forward share while the beam finds its height); second half: the hand stays where
        # the handle came to, and the spring damps the slow beam-on-arms mode out.
        n_settle = round(cfg.settle_time / cfg.dt_control)
        for _ in range(n_settle // 2):
            self.leader.place(self._leader_handle()[0])
            self._advance()
        self.leader.place(self._leader_handle()[0])
        for _ in range(n_settle - n_settle // 2):
            self._advance()
        d.time = 0.0
        self._initial = np.zeros(mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(self.model, d, self._initial, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._fallen_height = cfg.fallen_height_ratio * float(qpos_init[idx.base_qpos_adr + 2])
        self.reset()
        self._info = self._model_info()

    # ----------------------------------------------------------------------------- commands

    def reset(self) -> None:
        """Back to the exact initial state (bit-identical trajectories afterwards)."""
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, self._initial, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self._q_target = self._q_standing.copy()
        self._command_tick = -1
        self.data.ctrl[:] = self._q_target
        self.leader.reset()
        self.leader.compute_force(*self._leader_handle()[:2])  # what the first tick applies
        self._peak_tau[:] = 0.0
        self._p99_ratio.reset()
        self._rng = np.random.default_rng(self.cfg.noise.seed)
        self.tick = 0

    def apply_command(self, q_target: object, answers: int | None = None) -> None:
        """Joint position targets [rad], joint order; refused (ValueError) unless all are sane.

        `answers` is the tick of the state the targets were computed from (`robot/command`'s
        tick), published back as the state's `command_tick`: a controller sees from it how late
        its commands act (on time, the state after tick k is answered before tick k + 1). None:
        targets that answer no state (a safe hold's).

        Refused: wrong length, a non-finite value, a target more than `joint_limit_tolerance`
        beyond its joint's limits. Targets within the tolerance are clipped onto the limit. A
        refused command changes nothing: the last good targets stay.
        """
        q = np.array(q_target, dtype=float)  # a copy: the caller may reuse their buffer
        if q.shape != self._lower.shape or not np.isfinite(q.sum()):
            q = _vec(q_target, len(self.joint_names), "q_target")  # raises, naming the problem
        if ((q < self._lo_tol) | (q > self._hi_tol)).any():
            tol = self.cfg.joint_limit_tolerance
            i = int(np.flatnonzero((q < self._lo_tol) | (q > self._hi_tol))[0])
            raise ValueError(
                f"q_target[{i}] ({self.joint_names[i]}): {q[i]:.6g} rad is beyond the joint limits "
                f"[{self._lower[i]:.6g}, {self._upper[i]:.6g}] (tolerance {tol:g} rad)"
            )
        np.clip(q, self._lower, self._upper, out=q)
        self._q_target = q
        self._command_tick = -1 if answers is None else int(answers)
        self.data.ctrl[:] = q

    def hold(self) -> None:
        """Keep the servos on the last accepted targets (the standing posture before any command)."""
        self.data.ctrl[:] = self._q_target

    @property
    def q_target(self) -> np.ndarray:
        """The joint targets in force [rad] (a copy)."""
        return self._q_target.copy()

    def set_leader_target(self, pos: object | None, grip: bool = True) -> None:
        """Where the leader's hand goes ([3] world [m]), or None: it stops where it is.

        `grip` False lets go of the beam (zero force); True takes (or keeps) hold of it.
        """
        target = None if pos is None else _vec(pos, 3, "leader target pos").tolist()
        p_handle, v_handle, _ = self._leader_handle()
        self.leader.set_target(target, bool(grip), p_handle, v_handle)

    # ------------------------------------------------------------------------------ stepping

    def step_control(self) -> None:
        """Advance one control tick: `n_substeps` physics steps with the leader's force held."""
        self._advance()
        self.tick += 1

    def _advance(self) -> None:
        m, d = self.model, self.data
        self.leader.step(self.cfg.dt_control)
        p_handle, v_handle, r = self._leader_handle()
        f = self.leader.compute_force(p_handle, v_handle)
        # xfrc_applied acts at the body's CoM (the beam centre): add the moment of F at the handle.
        self._beam_xfrc[:] = [*f, *_cross(r, f)]
        mujoco.mj_step(m, d, self._n_substeps)
        # Sampled once a tick (the last substep's servo forces): servo forces are smooth over 5 ms,
        # and one C call for all substeps keeps the tick within a few % of bare mj_step.
        np.abs(self._act_force, out=self._tau_abs)
        np.maximum(self._peak_tau, self._tau_abs, out=self._peak_tau)
        np.multiply(self._tau_abs, self._inv_effort, out=self._ratio)
        self._p99_ratio.add(float(self._ratio.max()))

    def _leader_handle(self) -> tuple[list[float], list[float], list[float]]:
        """The far handle's position, velocity and offset from the beam centre, world [m, m/s]."""
        return _handle_of(self._beam_q.tolist(), self._beam_v.tolist(), self._r_leader)

    # ------------------------------------------------------------------------------ reading

    def snapshot(self) -> RawState:
        """Copies of everything `state()` reads from MjData and the leader, taken between two
        steps: four C copies. `state_of(raw)` makes the state from them later, on any
        thread (the service encodes and publishes while the next step runs: mj_step releases
        the GIL)."""
        d, leader = self.data, self.leader
        return RawState(
            d.time, self.tick, d.qpos.take(self._qpos_take), d.qvel.take(self._qvel_take),
            d.sensordata.copy(), leader.force, leader.p_hand, leader.active, leader.grip,
            self._peak_tau.copy(), self._p99_ratio.value, self._rng.standard_normal((2, 6)) if self._noisy else None,
            self._command_tick,
        )

    def state(self) -> SimulatorState:
        """The current state (copies). Positions and velocities are those after the last substep;
        sensor, contact and actuator readings come from that substep's dynamics (<= dt_physics old).
        """
        return self.state_of(self.snapshot())

    def state_of(self, raw: RawState) -> SimulatorState:
        """The state of a `snapshot()` (pure: reads only `raw` and this model's constants)."""
        wrench, ft_pos, w_beam, feet, fallen, peak = self.readings(raw)
        qpos, qvel, n = raw.qpos, raw.qvel, self._n_joints
        beam_vel = qvel[n : n + 6].copy()  # the snapshot keeps the beam-frame angular velocity
        beam_vel[3:6] = w_beam
        wrenches = np.array(wrench).reshape(2, 6)
        p_handle = _handle_of(qpos[n + 7 : n + 14].tolist(), qvel[n : n + 6].tolist(), self._r_leader)[0]
        return _frozen(SimulatorState, {
            "t": raw.t,
            "tick": raw.tick,
            "base_pos": qpos[0:3],
            "base_quat": qpos[3:7],
            "q": qpos[7 : 7 + n],
            "dq": qvel[0:n],
            "beam_pos": qpos[n + 7 : n + 10],
            "beam_quat": qpos[n + 10 : n + 14],
            "beam_vel": beam_vel,
            "wrench_left": wrenches[0],
            "wrench_right": wrenches[1],
            "ft_pos_left": np.array(ft_pos[0]),
            "ft_pos_right": np.array(ft_pos[1]),
            "leader_force": np.array(raw.leader_force),
            "leader_target": np.array(raw.leader_p_hand),
            "leader_active": raw.leader_active,
            "leader_grip": raw.leader_grip,
            "leader_handle_pos": np.array(p_handle),
            "feet_contact": feet,
            "fallen": fallen,
            "peak_torque_ratio": peak,
            "p99_torque_ratio": min(raw.p99_ratio, peak),  # the bin edge may pass the peak it is under
            "command_tick": raw.command_tick,
        })

    def readings(
        self, raw: RawState
    ) -> tuple[list[float], list[list[float]], tuple[float, float, float], tuple[bool, bool], bool, float]:
        """What `state_of` derives from a snapshot, as plain floats and bools: (the two
        wrenches, 12 floats, left then right, noise included; the wrist sites' positions; the
        beam's angular velocity, world; feet_contact; fallen; peak torque ratio).

        Wrist wrenches: MuJoCo's force/torque sensors give what the arm exerts on the sensor's
        outboard subtree (sensor, gripper, grasp frame), in the site frame; the only other load on
        that subtree is its weight, so adding the weight back (a tared, gravity-compensated
        sensor) leaves exactly the wrench the hand passes on to the beam in statics. When the hand
        accelerates, the subtree's inertia (m ~ 1 kg) adds m·a to the reading, as on a real wrist
        sensor. Plain float arithmetic: on arrays this small numpy's per-call overhead is most of the cost.
        """
        sd = raw.sensordata.tolist()
        w: list[float] = []
        ft_pos: list[list[float]] = []
        touch: list[float] = []
        for side in (0, 1):
            fa, ta, pa, qa, ca, sa = self._sensor_adr[side]
            fx, fy, fz = sd[fa : fa + 3]
            tx, ty, tz = sd[ta : ta + 3]
            px, py, pz = sd[pa : pa + 3]
            cx, cy, _ = sd[ca : ca + 3]
            ft_pos.append([px, py, pz])
            touch.append(sd[sa])
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, sd[qa : qa + 4])  # site frame -> world
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = R.tolist()
            mg = self._ft_weight[side]
            # (c - p) x (0, 0, -m g) = (-m g (c_y - p_y), m g (c_x - p_x), 0)
            w += (
                r0 * fx + r1 * fy + r2 * fz,
                r3 * fx + r4 * fy + r5 * fz,
                r6 * fx + r7 * fy + r8 * fz - mg,
                r0 * tx + r1 * ty + r2 * tz - mg * (cy - py),
                r3 * tx + r4 * ty + r5 * tz + mg * (cx - px),
                r6 * tx + r7 * ty + r8 * tz,
            )
        if raw.noise is not None:
            w = (np.array(w) + (self._bias + self._noise_std * raw.noise).ravel()).tolist()
        n = self._n_joints
        w_world_beam = np.empty(3)  # the beam's angular velocity, beam frame -> world
        mujoco.mju_rotVecQuat(w_world_beam, raw.qvel[n + 3 : n + 6], raw.qpos[n + 10 : n + 14])
        wbx, wby, wbz = w_world_beam.tolist()
        w_beam = (wbx, wby, wbz)
        z, _, x, y = raw.qpos[2:6].tolist()
        cos_tilt = 1.0 - 2.0 * (x * x + y * y)  # world z . base z (unit quaternion)
        fallen = z < self._fallen_height or cos_tilt < self._cos_fallen_tilt
        peak = float((raw.peak_tau * self._inv_effort).max())
        return w, ft_pos, w_beam, (touch[0] > 0.0, touch[1] > 0.0), fallen, peak

    def standing_posture(self) -> StandingPosture:
        """The initial posture (joint order of `joint_names`, base pose): the controller's start."""
        return self.posture

    def capture_steps(self, stride_max: float, lift: float, n_strides: int = 5) -> CaptureSteps:
        """The safe hold's capture-step postures (`sim.safe_hold`) for strides from -stride_max to
        stride_max [m] (`n_strides`, odd: 0 is the standing posture) and a swing foot lifted
        `lift` [m] on its way, joint order of `joint_names`: solved like the standing posture
        (placo, the first time; then from its disk cache)."""
        if not stride_max > 0.0 or n_strides < 2:
            raise ValueError(f"stride_max {stride_max!r} m must be positive and n_strides {n_strides!r} at least 2")
        strides = np.linspace(-stride_max, stride_max, n_strides)
        land: dict[str, np.ndarray] = {}
        lifted: dict[str, np.ndarray] = {}
        for i, swing in enumerate(SIDES):
            rows_land: list[np.ndarray] = []
            rows_lift: list[np.ndarray] = []
            for d in strides:
                feet_x = (float(d), 0.0) if i == 0 else (0.0, float(d))
                feet_z = (lift, 0.0) if i == 0 else (0.0, lift)
                for rows, z in ((rows_land, (0.0, 0.0)), (rows_lift, feet_z)):
                    posture = standing_posture(self.description, self.cfg.posture, self._cache_dir, feet_x, z)
                    rows.append(posture.q_in(self.joint_names))
            land[swing], lifted[swing] = np.array(rows_land), np.array(rows_lift)
        return CaptureSteps(strides, land, lifted)

    def capture_stride(self) -> float | None:
        """In single support, the capture step's stride [m] for the body's motion now
        (`sim.safe_hold.capture_stride`: the feet's midpoint on the capture point, along the base's
        heading); None on two feet or none."""
        contact = self.state().feet_contact
        if sum(contact) != 1:
            return None
        d, root = self.data, self.model.body("base_link").id  # the robot's root: its subtree is the robot
        mujoco.mj_subtreeVel(self.model, d)
        stance = self.index.sole_geoms[0 if contact[0] else 1]
        w, x, y, z = (float(v) for v in d.qpos[self.index.base_qpos_adr + 3 : self.index.base_qpos_adr + 7])
        heading = float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
        return capture_stride(d.subtree_com[root][:2], d.subtree_linvel[root][:2], d.geom_xpos[stance][:2], heading,
                              self.cfg.posture.com_height, self.cfg.gravity)

    def model_info(self) -> ModelInfo:
        """The fixed description of this model."""
        return self._info

    def _model_info(self) -> ModelInfo:
        cfg, posture, d = self.cfg, self.posture, self.data

        def t3(v: np.ndarray | list[float]) -> tuple[float, float, float]:
            return (float(v[0]), float(v[1]), float(v[2]))

        hands = [d.site_xpos[self.model.site(f"{s}_hand").id] for s in ("left", "right")]
        return ModelInfo(
            robot=ROBOT_NAME,
            joint_names=self.joint_names,
            joint_lower=tuple(float(v) for v in self._lower),
            joint_upper=tuple(float(v) for v in self._upper),
            effort_limits=tuple(float(v) for v in self.index.effort),
            dt_physics=cfg.dt_physics,
            dt_control=cfg.dt_control,
            n_substeps=self._n_substeps,
            gravity=cfg.gravity,
            beam_mass=cfg.beam.mass,
            beam_length=cfg.beam.length,
            leader_handle_pos=t3(self.leader.p_hand),
            leader_weight_share=cfg.leader.weight_share,
            robot_handle_left=t3(self._nominal_hands[0]),
            robot_handle_right=t3(self._nominal_hands[1]),
            hand_left=t3(hands[0]),
            hand_right=t3(hands[1]),
            standing_q=tuple(float(v) for v in self._q_standing),
            standing_base_pos=t3(np.asarray(posture.base_pos)),
            standing_base_quat=tuple(float(v) for v in posture.base_quat),  # type: ignore[arg-type]
        )


def _handle_of(
    beam_q: list[float], beam_v: list[float], r_local: list[float]
) -> tuple[list[float], list[float], list[float]]:
    """The far handle's position, velocity and offset from the beam centre, world [m, m/s].

    From the beam's free joint (qpos: position, quaternion; qvel: linear velocity world,
    angular in the beam frame) and the handle's offset in the beam frame. Written out in
    floats: this runs every tick, numpy is slower on 3-vectors.
    """
    px, py, pz = beam_q[:3]
    vx, vy, vz, wx, wy, wz = beam_v
    # the rotation matrix of the beam, then r = R r_local and v = v_c + R (w_local x r_local)
    R_beam = np.empty(9)
    mujoco.mju_quat2Mat(R_beam, beam_q[3:7])
    R = R_beam.tolist()
    a, b, c = r_local
    r = [R[0] * a + R[1] * b + R[2] * c, R[3] * a + R[4] * b + R[5] * c, R[6] * a + R[7] * b + R[8] * c]
    ux, uy, uz = wy * c - wz * b, wz * a - wx * c, wx * b - wy * a
    v = [
        vx + R[0] * ux + R[1] * uy + R[2] * uz,
        vy + R[3] * ux + R[4] * uy + R[5] * uz,
        vz + R[6] * ux + R[7] * uy + R[8] * uz,
    ]
    return [px + r[0], py + r[1], pz + r[2]], v, r


def _frozen(cls: type, fields: dict) -> Any:
    """An instance of the frozen dataclass `cls` with exactly `fields` (no __post_init__ runs).

    A frozen dataclass's __init__ sets each field through object.__setattr__, one call per
    field; the state has 22 fields and is built on every tick.
    """
    obj: Any = object.__new__(cls)
    object.__setattr__(obj, "__dict__", fields)
    return obj


def _cross(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
