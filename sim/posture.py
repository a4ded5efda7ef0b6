"""The initial standing posture: Talos with its hands at the beam's robot handles.

Solved once with placo's KinematicsSolver (feet flat 0.17 m apart, CoM over the feet midpoint,
trunk upright, hands at the handle positions) and cached on disk, because loading placo's model
costs about a second. The controller starts from the same posture, so it is public.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot.description import RobotDescription, kinematics_urdf_text, urdf_joints
from sim.config import PostureCfg

_CACHE_VERSION = 1
# Arm/torso/head posture the solver is pulled towards (elbows bent, as when holding a load); the
# hand tasks dominate, this only picks a natural solution among the redundant ones.
_NOMINAL_JOINTS = {
    "torso_1_joint": 0.0,
    "torso_2_joint": 0.0,
    "head_1_joint": 0.0,
    "head_2_joint": 0.0,
    "gripper_left_joint": 0.0,
    "gripper_right_joint": 0.0,
    "arm_left_1_joint": 0.0,
    "arm_left_2_joint": 0.3,
    "arm_left_3_joint": 0.0,
    "arm_left_4_joint": -1.2,
    "arm_left_5_joint": 0.0,
    "arm_left_6_joint": 0.0,
    "arm_left_7_joint": 0.0,
    "arm_right_1_joint": 0.0,
    "arm_right_2_joint": -0.3,
    "arm_right_3_joint": 0.0,
    "arm_right_4_joint": -1.2,
    "arm_right_5_joint": 0.0,
    "arm_right_6_joint": 0.0,
    "arm_right_7_joint": 0.0,
}


@dataclass(frozen=True)
class StandingPosture:
    """A whole-body configuration: base pose in the world and joint angles by name."""

    joint_names: tuple[str, ...]  # the order of `q`: the URDF's (`robot.description.urdf_joints`)
    q: tuple[float, ...]  # [rad]
    base_pos: tuple[float, float, float]  # [m] base_link origin, world
    base_quat: tuple[float, float, float, float]  # (w, x, y, z) base_link orientation, world
    com: tuple[float, float, float]  # [m] the robot's CoM, world
    left_hand: tuple[float, float, float]  # [m] left grasp point (frame `left_hand`), world
    right_hand: tuple[float, float, float]  # [m]

    def q_in(self, joint_names: tuple[str, ...] | list[str]) -> np.ndarray:
        """The joint angles in another order [rad]."""
        by_name = dict(zip(self.joint_names, self.q, strict=True))
        return np.array([by_name[n] for n in joint_names], dtype=float)


def hand_targets(cfg: PostureCfg) -> tuple[np.ndarray, np.ndarray]:
    """Where the posture puts the left and right grasp points (world, feet midpoint at origin) [m]."""
    left = np.array([cfg.hand_forward, cfg.hand_half_spacing, cfg.hand_height])
    right = np.array([cfg.hand_forward, -cfg.hand_half_spacing, cfg.hand_height])
    return left, right


def solve_standing_posture(description: RobotDescription, cfg: PostureCfg,
                           feet_x: tuple[float, float] = (0.0, 0.0),
                           feet_z: tuple[float, float] = (0.0, 0.0)) -> StandingPosture:
    """Run placo's KinematicsSolver for the standing posture (no cache).

    `feet_x` [m] puts the left and the right sole that far forward (a stride: one foot ahead of the
    other), the CoM and the hands forward by their mean, and `feet_z` [m] lifts them (flat):
    `sim.safe_hold`'s capture step."""
    import placo  # deferred: loading placo costs time that the cached path avoids

    robot = placo.HumanoidRobot(str(description.urdf_path.parent), placo.Flags.ignore_collisions,
                                kinematics_urdf_text(description.urdf_path))  # no meshes: not solved for
    solver = placo.KinematicsSolver(robot)
    solver.mask_fbase(False)
    solver.enable_joint_limits(True)
    half = 0.5 * cfg.feet_spacing
    for side, y in (("left", half), ("right", -half)):
        T_world_foot = np.eye(4)
        T_world_foot[0, 3] = feet_x[0] if side == "left" else feet_x[1]
        T_world_foot[1, 3] = y
        T_world_foot[2, 3] = feet_z[0] if side == "left" else feet_z[1]
        task = solver.add_frame_task(f"{side}_foot", T_world_foot)
        task.configure(f"{side}_foot", "hard", 1.0, 1.0)
    x_mid = 0.5 * (feet_x[0] + feet_x[1])
    com = solver.add_com_task(np.array([x_mid, 0.0, cfg.com_height]))
    com.configure("com", "soft", 10.0)
    trunk = solver.add_orientation_task("trunk", np.eye(3))
    trunk.configure("trunk", "soft", 10.0)
    p_left, p_right = hand_targets(cfg)
    for side, p in (("left", p_left), ("right", p_right)):
        task = solver.add_position_task(f"{side}_hand", p + np.array([x_mid, 0.0, 0.0]))
        task.configure(f"{side}_hand", "soft", 1.0)
    joints = solver.add_joints_task()
    joints.set_joints(_NOMINAL_JOINTS)
    joints.configure("nominal", "soft", 1e-3)
    for _ in range(cfg.ik_iterations):
        robot.update_kinematics()
        solver.solve(True)
    robot.update_kinematics()

    names = tuple(j.name for j in urdf_joints(description.urdf_path))  # the project's joint order
    q_fb = np.asarray(robot.state.q, dtype=float)  # [x y z qx qy qz qw, joints]
    return StandingPosture(
        joint_names=names,
        q=tuple(float(robot.get_joint(n)) for n in names),
        base_pos=_xyz(q_fb[:3]),
        base_quat=(float(q_fb[6]), float(q_fb[3]), float(q_fb[4]), float(q_fb[5])),
        com=_xyz(robot.com_world()),
        left_hand=_xyz(robot.get_T_world_frame("left_hand")[:3, 3]),
        right_hand=_xyz(robot.get_T_world_frame("right_hand")[:3, 3]),
    )


def _cache_path(description: RobotDescription, cfg: PostureCfg, cache_dir: Path | None,
                feet_x: tuple[float, float] = (0.0, 0.0), feet_z: tuple[float, float] = (0.0, 0.0)) -> Path:
    fields: dict[str, object] = {
        "v": _CACHE_VERSION,
        "urdf": hashlib.sha256(description.urdf_path.read_bytes()).hexdigest(),
        "cfg": dataclasses.asdict(cfg) | {"cache": None},
        "nominal": _NOMINAL_JOINTS,
    }
    if feet_x != (0.0, 0.0) or feet_z != (0.0, 0.0):  # the standing posture keeps the key it had
        fields["feet"] = [*feet_x, *feet_z]
    key = json.dumps(fields, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    folder = cache_dir if cache_dir is not None else Path(tempfile.gettempdir()) / "cocarry"
    return folder / f"standing_posture_{digest}.json"


def standing_posture(description: RobotDescription, cfg: PostureCfg, cache_dir: Path | None = None,
                     feet_x: tuple[float, float] = (0.0, 0.0),
                     feet_z: tuple[float, float] = (0.0, 0.0)) -> StandingPosture:
    """The standing posture for `cfg` (with the soles `feet_x` forward and `feet_z` up:
    `solve_standing_posture`), from the disk cache when `cfg.cache` and present."""
    feet_x = (float(feet_x[0]), float(feet_x[1]))
    feet_z = (float(feet_z[0]), float(feet_z[1]))
    if not cfg.cache:
        return solve_standing_posture(description, cfg, feet_x, feet_z)
    path = _cache_path(description, cfg, cache_dir, feet_x, feet_z)
    if path.is_file():
        try:
            raw = json.loads(path.read_text())
            return StandingPosture(**{k: tuple(v) for k, v in raw.items()})
        except (ValueError, TypeError):
            pass  # a corrupt or stale cache file is recomputed and replaced
    posture = solve_standing_posture(description, cfg, feet_x, feet_z)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{id(posture)}")
    tmp.write_text(json.dumps(dataclasses.asdict(posture)))
    tmp.replace(path)  # atomic: several processes may start at once
    return posture


def _xyz(v) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return (x, y, z)
