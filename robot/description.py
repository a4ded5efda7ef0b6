"""The one robot description of cocarry: PAL Talos from the `example-robot-data` wheel.

The simulator (MuJoCo), the controller (placo) and the web UI (viser) all load the URDF this
module writes, so joint names, frames and meshes agree everywhere. The wheel's
`talos_reduced.urdf` is taken unchanged except for:

- mesh paths: `package://example-robot-data/...` rewritten to absolute paths, so no
  `ROS_PACKAGE_PATH` is needed by any consumer;
- frames placo's `HumanoidRobot` requires by name: `trunk` (on the pelvis, `base_link`),
  `left_foot` / `right_foot` (the sole frames, on the floor plane of each foot);
- grasp frames `left_hand` / `right_hand`: the point between the gripper fingers where each hand
  holds the beam's robot handle, and `left_wrist_ft` / `right_wrist_ft`: the wrist force-torque
  sensors' frames (the URDF's `wrist_*_ft_link`).

Nothing here opens a socket or reads the environment; the generated file is cached by content.
"""

from __future__ import annotations

import hashlib
import re
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROBOT_NAME = "talos"
URDF_RELPATH = "example-robot-data/robots/talos_data/robots/talos_reduced.urdf"

# Grasp point below the gripper base link (the gripper's tool axis is its -z) [m].
GRIPPER_GRASP_OFFSET_Z = -0.11

# Frames added to the URDF: (name, parent link, xyz [m]).
EXTRA_FRAMES: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    ("trunk", "base_link", (0.0, 0.0, 0.0)),
    ("left_foot", "left_sole_link", (0.0, 0.0, 0.0)),
    ("right_foot", "right_sole_link", (0.0, 0.0, 0.0)),
    ("left_hand", "gripper_left_base_link", (0.0, 0.0, GRIPPER_GRASP_OFFSET_Z)),
    ("right_hand", "gripper_right_base_link", (0.0, 0.0, GRIPPER_GRASP_OFFSET_Z)),
    ("left_wrist_ft", "wrist_left_ft_link", (0.0, 0.0, 0.0)),
    ("right_wrist_ft", "wrist_right_ft_link", (0.0, 0.0, 0.0)),
)


@dataclass(frozen=True)
class RobotDescription:
    """Where the shared Talos description lives on disk."""

    urdf_path: Path  # the cocarry URDF (absolute mesh paths, extra frames)
    share_dir: Path  # `<site-packages>/cmeel.prefix/share`, the root of `package://` paths


@dataclass(frozen=True)
class UrdfJoint:
    """One actuated joint of the URDF, with its limits."""

    name: str
    lower: float  # [rad]
    upper: float  # [rad]
    effort: float  # [N·m] the URDF's effort limit
    velocity: float  # [rad/s]


def urdf_joints(urdf_path: str | Path) -> tuple[UrdfJoint, ...]:
    """The actuated (non-fixed) joints in the URDF's order: the joint order of the whole project."""
    root = ET.parse(urdf_path).getroot()
    joints = []
    for joint in root.findall("joint"):  # not <transmission><joint>
        if joint.get("type") in ("fixed", "floating", "planar"):
            continue
        limit = joint.find("limit")
        if limit is None:
            raise ValueError(f"URDF joint {joint.get('name')!r} has no <limit>")
        joints.append(
            UrdfJoint(
                name=joint.get("name", ""),
                lower=float(limit.get("lower", "0")),
                upper=float(limit.get("upper", "0")),
                effort=float(limit.get("effort", "0")),
                velocity=float(limit.get("velocity", "0")),
            )
        )
    return tuple(joints)


def kinematics_urdf_text(urdf_path: str | Path) -> str:
    """The URDF without its `<visual>` and `<collision>` elements: the kinematic tree, the
    inertias and the frames, all that a kinematic model needs. placo's `HumanoidRobot` reads
    every mesh a URDF names into memory, collisions ignored or not (about 100 MB for Talos)."""
    root = ET.parse(urdf_path).getroot()
    for link in root.findall("link"):
        for geometry in [*link.findall("visual"), *link.findall("collision")]:
            link.remove(geometry)
    return ET.tostring(root, encoding="unicode")


def share_dir() -> Path:
    """The cmeel share folder installed by the `example-robot-data` wheel."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share"
        if (candidate / URDF_RELPATH).is_file():
            return candidate
    raise FileNotFoundError(
        f"robot description not found: no '{URDF_RELPATH}' under any sys.path entry's "
        "cmeel.prefix/share; install the pinned `example-robot-data` wheel (`make setup`)"
    )


def _frames_xml() -> str:
    parts = []
    for name, parent, (x, y, z) in EXTRA_FRAMES:
        parts.append(
            f'  <link name="{name}"/>\n'
            f'  <joint name="{name}_frame_joint" type="fixed">\n'
            f'    <parent link="{parent}"/>\n'
            f'    <child link="{name}"/>\n'
            f'    <origin xyz="{x} {y} {z}" rpy="0 0 0"/>\n'
            f"  </joint>\n"
        )
    return "".join(parts)


def cocarry_urdf_text(share: Path) -> str:
    """The Talos URDF with absolute mesh paths and cocarry's extra frames."""
    text = (share / URDF_RELPATH).read_text()
    text = re.sub(
        r'filename="package://([^"]+)"',
        lambda m: f'filename="{share / m.group(1)}"',
        text,
    )
    end = text.rindex("</robot>")
    return text[:end] + _frames_xml() + text[end:]


def load_description(cache_dir: Path | None = None) -> RobotDescription:
    """Write (once, cached by content) and return the shared robot description."""
    share = share_dir()
    text = cocarry_urdf_text(share)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = cache_dir if cache_dir is not None else Path(tempfile.gettempdir()) / "cocarry"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"talos_cocarry_{digest}.urdf"
    if not path.is_file():
        tmp = path.with_suffix(f".tmp{id(text)}")
        tmp.write_text(text)
        tmp.replace(path)  # atomic: several services may start at once
    return RobotDescription(urdf_path=path, share_dir=share)
