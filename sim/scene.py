"""The MuJoCo scene, built with MjSpec at start-up: Talos, the beam, the floor.

The robot comes from `robot.description`'s URDF with its meshes stripped (the physics needs none: every
link keeps its URDF inertial), a free joint on `base_link`, one box per sole as its only contact,
position servos on its 32 joints and a force-torque site at each wrist. The beam is a free body
welded to both hands where they are in the standing posture. The leader is not a body: the
simulator applies their force to the beam's far handle (`sim.leader`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from robot.description import RobotDescription, UrdfJoint, urdf_joints
from sim.config import SimCfg, SoleCfg
from sim.posture import StandingPosture

SIDES = ("left", "right")
_FLOOR_GROUP, _BODY_GROUP = 1, 1  # contype of the floor, conaffinity of what touches it


@dataclass(frozen=True)
class SceneIndex:
    """Ids and addresses into the compiled model, resolved once (no name look-ups per step)."""

    joints: tuple[UrdfJoint, ...]  # URDF order: the order of q, dq and ctrl
    qpos_adr: np.ndarray  # [32] qpos address of each joint
    dof_adr: np.ndarray  # [32] qvel address of each joint
    base_qpos_adr: int  # free joint of base_link: pos (3) then quat (4)
    base_dof_adr: int
    beam_body: int
    beam_qpos_adr: int
    beam_dof_adr: int
    beam_handle_leader: np.ndarray  # [3] leader handle in the beam frame [m]
    beam_handles_robot: tuple[np.ndarray, np.ndarray]  # [3] each, left/right, beam frame [m]
    hand_bodies: tuple[int, int]  # bodies `left_hand`, `right_hand`
    welds: tuple[int, int]  # equality ids, left/right
    ft_sites: tuple[int, int]  # wrist force-torque sites
    ft_bodies: tuple[int, int]  # the bodies carrying them (their subtree is "the hand")
    ft_force_adr: tuple[int, int]  # sensordata addresses of the force sensors
    ft_torque_adr: tuple[int, int]
    ft_pos_adr: tuple[int, int]  # ... of the wrist sites' positions (3), orientations (4, w x y z)
    ft_quat_adr: tuple[int, int]
    hand_com_adr: tuple[int, int]  # ... of the sensors' outboard subtrees' centres of mass (3)
    sole_touch_adr: tuple[int, int]  # ... of the soles' normal loads (1) [N]
    sole_geoms: tuple[int, int]
    effort: np.ndarray  # [32] URDF effort limits [N·m]


def rect_mean_radius(length: float, width: float) -> float:
    """The mean distance [m] from the centre of a length x width [m] rectangle over its area.

    With half-sides a, b and half-diagonal d, the integral of the distance over one quadrant is
    (2abd + a³ ln((b + d) / a) + b³ ln((a + d) / b)) / 6, and the quadrant's area ab.
    """
    a, b = length / 2, width / 2
    d = math.hypot(a, b)
    return (2 * a * b * d + a**3 * math.log((b + d) / a) + b**3 * math.log((a + d) / b)) / (6 * a * b)


def sole_torsional_friction(sole: SoleCfg) -> float:
    """MuJoCo's torsional friction coefficient [m] of a sole's contact points: μ r_q.

    A sole pressed uniformly onto the floor resists a twist about its centre up to μ N r_eff, r_eff
    being the mean distance from the centre over its area (`rect_mean_radius`, 62 mm for 0.20 x
    0.12 m). MuJoCo's box-on-plane contact has up to four points, at the sole's corners; their
    sliding friction already resists a twist when the sole is flat, and no point resists one about
    itself. Each point stands for a quarter of the sole, so each gets the torsional resistance of
    a quarter about its own centre: μ r_q, r_q = r_eff(length/2, width/2) = r_eff / 2. It is what
    holds the yaw of a sole rocking onto one corner or edge at a step's start and end.
    """
    sx, sy, _ = sole.size
    return sole.friction * rect_mean_radius(sx / 2, sy / 2)


def _posed_qpos(model: mujoco.MjModel, index: SceneIndex, posture: StandingPosture) -> np.ndarray:
    qpos = model.qpos0.copy()
    qpos[index.base_qpos_adr : index.base_qpos_adr + 3] = posture.base_pos
    qpos[index.base_qpos_adr + 3 : index.base_qpos_adr + 7] = posture.base_quat
    qpos[index.qpos_adr] = posture.q_in([j.name for j in index.joints])
    return qpos


def _kp_kv(cfg: SimCfg, joint: str) -> tuple[float, float]:
    a = cfg.actuator
    if joint.startswith(("leg_", "torso_")):
        return a.legs_torso_kp, a.legs_torso_kv
    if joint.startswith("arm_"):
        return a.arms_kp, a.arms_kv
    if joint.startswith("head_"):
        return a.head_kp, a.head_kv
    if joint.startswith("gripper_"):
        return a.gripper_kp, a.gripper_kv
    raise ValueError(f"no actuator gains for joint {joint!r}")


def _robot_spec(description: RobotDescription, cfg: SimCfg, joints: tuple[UrdfJoint, ...]) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(description.urdf_path))
    spec.compiler.discardvisual = False  # it would drop the beam's and soles' non-colliding geoms
    for geom in list(spec.geoms):
        spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    for body in spec.bodies:
        # A few URDF links (wrist FT, camera frames) give a mass but no inertia, which MuJoCo
        # refuses once no geom supplies one: give them that of a 2 cm sphere of their mass.
        if body.mass > 0.0 and np.isnan(body.fullinertia[0]) and not np.any(body.inertia > 0.0):
            body.inertia = np.full(3, 0.4 * body.mass * 0.02**2)
    spec.body("base_link").add_freejoint(name="base_free")
    for j in joints:
        joint = spec.joint(j.name)
        joint.armature = cfg.actuator.armature
        joint.damping = np.array([cfg.actuator.joint_damping, 0.0, 0.0])
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.range = np.array([j.lower, j.upper])
        kp, kv = _kp_kv(cfg, j.name)
        act = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)
        # the actuator's own force range, so that `actuator_force` is the clamped torque (a
        # joint's actfrcrange would clamp the joint's total, leaving actuator_force unclamped)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = np.array([-1.0, 1.0]) * cfg.actuator.torque_scale * j.effort
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = np.array([j.lower, j.upper])
    sx, sy, sz = cfg.sole.size
    for side in SIDES:
        geom = spec.body(f"{side}_sole_link").add_geom(
            name=f"{side}_sole",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[sx / 2, sy / 2, sz / 2],
            pos=[0.0, 0.0, sz / 2],  # bottom face on the sole plane: feet at z = 0 stand on the floor
            # holds_yaw: condim 4, sliding and torsional friction (rolling resistance is the box's
            # own: its edges are where the centre of pressure can go); else condim 3, sliding only
            condim=4 if cfg.sole.holds_yaw else 3,
            friction=[cfg.sole.friction, sole_torsional_friction(cfg.sole) if cfg.sole.holds_yaw else 0.005, 0.0001],
            contype=0,
            conaffinity=_BODY_GROUP,
            group=3,
        )
        if cfg.sole.holds_yaw:
            # the sole's own contact parameters, not a mix with the floor's: a contact takes those
            # of its geom of higher priority (its condim and friction too: the sole's are the larger)
            geom.priority = 1
            geom.solref = np.array(cfg.sole.solref)
        ft = spec.body(f"wrist_{side}_ft_link").add_site(name=f"{side}_wrist_ft")
        spec.add_sensor(
            name=f"{side}_wrist_force",
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=ft.name,
        )
        spec.add_sensor(
            name=f"{side}_wrist_torque",
            type=mujoco.mjtSensor.mjSENS_TORQUE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=ft.name,
        )
        # What turns the two readings into the wrench on the beam (world frame, weight of the
        # sensor's outboard subtree added back): the site's pose and the subtree's centre of
        # mass. As sensors, the whole readout is one copy of sensordata.
        spec.add_sensor(name=f"{side}_wrist_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=ft.name)
        spec.add_sensor(name=f"{side}_wrist_quat", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=ft.name)
        spec.add_sensor(name=f"{side}_hand_com", type=mujoco.mjtSensor.mjSENS_SUBTREECOM,
                        objtype=mujoco.mjtObj.mjOBJ_BODY, objname=f"wrist_{side}_ft_link")
        # Sole load: the normal contact forces inside a box just around the sole (a foot
        # force sensor); > 0 is `feet_contact`.
        sole_site = spec.body(f"{side}_sole_link").add_site(
            name=f"{side}_sole", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[sx / 2 + 0.005, sy / 2 + 0.005, sz / 2 + 0.01], pos=[0.0, 0.0, sz / 2], group=4)
        spec.add_sensor(name=f"{side}_sole_touch", type=mujoco.mjtSensor.mjSENS_TOUCH,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname=sole_site.name)
        spec.body(f"{side}_hand").add_site(name=f"{side}_hand")
    return spec


def _add_world(spec: mujoco.MjSpec, cfg: SimCfg) -> None:
    spec.modelname = "cocarry"
    opt = spec.option
    opt.timestep = cfg.dt_physics
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.iterations = cfg.solver_iterations
    opt.noslip_iterations = cfg.sole.noslip_iterations if cfg.sole.holds_yaw else 0
    opt.gravity = np.array([0.0, 0.0, -cfg.gravity])
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],
        friction=[cfg.sole.friction, 0.005, 0.0001],  # a contact takes each coefficient's max
        contype=_FLOOR_GROUP,
        conaffinity=0,
    )


def _add_beam(
    spec: mujoco.MjSpec, cfg: SimCfg, p_left: np.ndarray, p_right: np.ndarray
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], np.ndarray]:
    """The beam, centred `length/2` ahead of the hands' midpoint; returns its pose and handles."""
    b = cfg.beam
    p_mid = 0.5 * (p_left + p_right)
    p_beam = p_mid + np.array([0.5 * b.length, 0.0, 0.0])
    w, h = b.section
    body = spec.worldbody.add_body(name="beam", pos=p_beam, quat=[1.0, 0.0, 0.0, 0.0])
    body.add_freejoint(name="beam_free")
    body.explicitinertial = True
    body.mass = b.mass
    body.ipos = np.zeros(3)
    body.inertia = b.mass / 12.0 * np.array([w**2 + h**2, b.length**2 + h**2, b.length**2 + w**2])
    conaffinity = _BODY_GROUP if b.collide_with_floor else 0
    body.add_geom(
        name="beam_bar",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.5 * b.length, 0.5 * w, 0.5 * h],
        contype=0,
        conaffinity=conaffinity,
        mass=0.0,
    )
    handles = (p_left - p_beam, p_right - p_beam)  # beam frame = world orientation at build
    half_span = 0.5 * float(np.linalg.norm(p_left[:2] - p_right[:2]))
    body.add_geom(
        name="beam_crossbar",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=0.5 * (handles[0] + handles[1]),
        size=[0.5 * w, half_span, 0.5 * h],
        contype=0,
        conaffinity=conaffinity,
        mass=0.0,
    )
    leader = np.array([0.5 * b.length, 0.0, float(0.5 * (handles[0][2] + handles[1][2]))])
    for name, pos in (("handle_left", handles[0]), ("handle_right", handles[1]), ("handle_leader", leader)):
        body.add_site(name=f"beam_{name}", pos=pos)
    return p_beam, handles, leader


def build_scene(
    description: RobotDescription, cfg: SimCfg, posture: StandingPosture
) -> tuple[mujoco.MjModel, SceneIndex, np.ndarray]:
    """Compile the scene; returns the model, its index and the initial qpos (standing, beam held).

    The welds are made where the hands are in `posture`, so the initial state has no constraint
    violation (no jump at t = 0).
    """
    joints = urdf_joints(description.urdf_path)
    spec = _robot_spec(description, cfg, joints)
    _add_world(spec, cfg)
    # Where the hands are in the posture, by MuJoCo's own kinematics (no placo/MuJoCo mismatch).
    probe = spec.copy().compile()  # compiling fuses static bodies in place: keep `spec` intact
    probe_data = mujoco.MjData(probe)
    probe_index = _index(probe, joints, None)
    probe_data.qpos[:] = _posed_qpos(probe, probe_index, posture)
    mujoco.mj_kinematics(probe, probe_data)
    p_hands = [probe_data.site(f"{side}_hand").xpos.copy() for side in SIDES]
    _, handles, leader = _add_beam(spec, cfg, *p_hands)
    for side in SIDES:
        spec.add_equality(
            name=f"{side}_grasp",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1=f"{side}_hand",
            name2="beam",
            solref=list(cfg.weld_solref),
            solimp=[*cfg.weld_solimp, 0.5, 2.0],
        )
    model = spec.compile()
    index = _index(model, joints, (leader, handles))
    qpos = _posed_qpos(model, index, posture)
    _set_welds(model, index, qpos)
    return model, index, qpos


def _set_welds(model: mujoco.MjModel, index: SceneIndex, qpos: np.ndarray) -> None:
    """Weld each hand to the beam at their relative pose in `qpos` (eq_data: anchor, relpose)."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    beam = index.beam_body
    for eq, hand, handle in zip(index.welds, index.hand_bodies, index.beam_handles_robot, strict=True):
        # MuJoCo's weld holds point `anchor` of body2 (the handle, beam frame) at point
        # `relpose[:3]` of body1 (hand frame), and body2's orientation at body1's · relpose quat.
        R_hand = data.xmat[hand].reshape(3, 3)
        p_handle = data.xpos[beam] + data.xmat[beam].reshape(3, 3) @ handle
        rel_pos = R_hand.T @ (p_handle - data.xpos[hand])
        q_hand_inv = np.zeros(4)
        mujoco.mju_negQuat(q_hand_inv, data.xquat[hand])
        rel_quat = np.zeros(4)
        mujoco.mju_mulQuat(rel_quat, q_hand_inv, data.xquat[beam])
        model.eq_data[eq, 0:3] = handle
        model.eq_data[eq, 3:6] = rel_pos
        model.eq_data[eq, 6:10] = rel_quat
        model.eq_data[eq, 10] = 1.0  # torquescale


def _pair(values) -> tuple[int, int]:
    """A (left, right) pair of ints."""
    left, right = values
    return (int(left), int(right))


def _index(
    model: mujoco.MjModel,
    joints: tuple[UrdfJoint, ...],
    beam: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None,
) -> SceneIndex:
    def jid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def sensor_adr(name: str) -> int:
        return int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)])

    def body(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    ids = [jid(j.name) for j in joints]
    for j, i in zip(joints, ids, strict=True):
        if i < 0:
            raise ValueError(f"URDF joint {j.name!r} missing from the MuJoCo model")
    base = jid("base_free")
    beam_free = jid("beam_free")
    ft_sites = _pair(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{s}_wrist_ft") for s in SIDES)
    zero = np.zeros(3)
    return SceneIndex(
        joints=joints,
        qpos_adr=np.array([model.jnt_qposadr[i] for i in ids]),
        dof_adr=np.array([model.jnt_dofadr[i] for i in ids]),
        base_qpos_adr=int(model.jnt_qposadr[base]),
        base_dof_adr=int(model.jnt_dofadr[base]),
        beam_body=body("beam"),
        beam_qpos_adr=int(model.jnt_qposadr[beam_free]) if beam_free >= 0 else -1,
        beam_dof_adr=int(model.jnt_dofadr[beam_free]) if beam_free >= 0 else -1,
        beam_handle_leader=beam[0] if beam else zero,
        beam_handles_robot=beam[1] if beam else (zero, zero),
        hand_bodies=_pair(body(f"{s}_hand") for s in SIDES),
        welds=_pair(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"{s}_grasp") for s in SIDES),
        ft_sites=ft_sites,
        ft_bodies=_pair(int(model.site_bodyid[s]) for s in ft_sites),
        ft_force_adr=_pair(sensor_adr(f"{s}_wrist_force") for s in SIDES),
        ft_torque_adr=_pair(sensor_adr(f"{s}_wrist_torque") for s in SIDES),
        ft_pos_adr=_pair(sensor_adr(f"{s}_wrist_pos") for s in SIDES),
        ft_quat_adr=_pair(sensor_adr(f"{s}_wrist_quat") for s in SIDES),
        hand_com_adr=_pair(sensor_adr(f"{s}_hand_com") for s in SIDES),
        sole_touch_adr=_pair(sensor_adr(f"{s}_sole_touch") for s in SIDES),
        sole_geoms=_pair(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_sole") for s in SIDES),
        effort=np.array([j.effort for j in joints]),
    )
