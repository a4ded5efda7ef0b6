"""Forward kinematics of the URDF for the 3D view: per-joint local rotations and link poses.

Pure numpy, with MuJoCo's quaternion functions. `viser.extras.ViserUrdf.update_cfg` recomputes
and re-sends every joint frame (fixed ones included) each frame; the view only needs the
rotations of the revolute joints, whose local translation never changes, plus the world pose of
a few links (the wrists, for the force arrows).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z), normalised first."""
    q_unit = np.asarray(q, dtype=float) / max(float(np.linalg.norm(q)), 1e-12)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q_unit)
    return R.reshape(3, 3)


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / max(float(np.linalg.norm(axis)), 1e-12)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


@dataclass(frozen=True)
class Joint:
    """One URDF joint: `origin` is T_parent_child at q = 0; `axis` in the child frame."""

    name: str
    kind: str  # "revolute" | "continuous" | "prismatic" | "fixed"
    parent: str
    child: str
    origin: np.ndarray  # (4, 4)
    axis: np.ndarray  # (3,)

    @property
    def moves(self) -> bool:
        return self.kind != "fixed"

    def local(self, q: float) -> np.ndarray:
        """T_parent_child at joint position q [rad or m]."""
        T = self.origin.copy()
        if self.kind in ("revolute", "continuous"):
            T[:3, :3] = self.origin[:3, :3] @ _rodrigues(self.axis, q)
        elif self.kind == "prismatic":
            T[:3, 3] = self.origin[:3, 3] + self.origin[:3, :3] @ (self.axis * q)
        return T


class Kinematics:
    """Joint rotations for the revolute joints (vectorised) and link poses in the root link frame."""

    def __init__(self, joints: Sequence[Joint], joint_order: Sequence[str]) -> None:
        self.joints = tuple(joints)
        self.joint_order = tuple(joint_order)
        index = {n: i for i, n in enumerate(self.joint_order)}
        self._by_child = {j.child: j for j in self.joints}
        revolute = [j for j in self.joints if j.kind in ("revolute", "continuous")]
        self.revolute = tuple(revolute)
        self._rev_index = np.array([index.get(j.name, -1) for j in revolute], dtype=int)
        self._rev_origin_quat = np.zeros((len(revolute), 4))
        for quat, j in zip(self._rev_origin_quat, revolute, strict=True):
            mujoco.mju_mat2Quat(quat, j.origin[:3, :3].flatten())
        axes = np.array([j.axis / max(np.linalg.norm(j.axis), 1e-12) for j in revolute]).reshape(-1, 3)
        self._rev_axis = axes
        self._index = index

    @classmethod
    def from_yourdfpy(cls, urdf) -> Kinematics:
        joints = []
        for j in urdf.joint_map.values():
            origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)
            axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, dtype=float)
            joints.append(Joint(j.name, j.type, j.parent, j.child, origin, axis))
        return cls(joints, tuple(urdf.actuated_joint_names))

    def revolute_quats(self, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """(N, 4) local orientations (w, x, y, z) of `self.revolute` at joint positions `q`
        (given in `joint_order`; a joint missing from `q` stays at 0)."""
        qv = np.zeros(len(self.joint_order) + 1)  # the extra last slot is 0 for joints not in the order
        n = min(len(q), len(self.joint_order))
        qv[:n] = np.asarray(q, dtype=float)[:n]
        half = 0.5 * qv[self._rev_index]
        q_axis = np.concatenate([np.cos(half)[:, None], self._rev_axis * np.sin(half)[:, None]], axis=1)
        out = np.empty_like(q_axis)
        for res, origin, turn in zip(out, self._rev_origin_quat, q_axis, strict=True):
            mujoco.mju_mulQuat(res, origin, turn)
        return out

    def link_pose(self, link: str, q: Sequence[float] | np.ndarray) -> np.ndarray:
        """T_root_link (4, 4) at joint positions `q` (`joint_order`)."""
        chain = []
        name = link
        while name in self._by_child:
            j = self._by_child[name]
            chain.append(j)
            name = j.parent
        T = np.eye(4)
        for j in reversed(chain):
            i = self._index.get(j.name)
            T = T @ j.local(float(q[i]) if i is not None and i < len(q) else 0.0)
        return T


def world_point(base_pos: Sequence[float], base_quat: Sequence[float], T_base_link: np.ndarray) -> np.ndarray:
    """World position of a link origin, given the base pose and T_base_link."""
    return np.asarray(base_pos, dtype=float) + quat_to_matrix(base_quat) @ T_base_link[:3, 3]
