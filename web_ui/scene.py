"""The 3D scene: Talos with its meshes, the beam, the floor, footprints, force arrows, the leader's
handle gizmo, the leader's hand and forearm, the robot's and the leader's paths and the footprints
the robot has stood on. A thin viser shell: it is handed decoded messages and only sets node
properties.

The gizmo moves the leader's hand in x and y on the floor (its arrows and its xy plane) and in
height (its z arrow): it is not limited to the transport axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import viser
from viser.extras import ViserUrdf

from protocol.messages import ControllerTelemetry, SimModel, SimState
from web_ui.camera import FOV_Y, frame
from web_ui.kinematics import Kinematics, quat_to_matrix, world_point
from web_ui.paths import Paths, sole_corners

if TYPE_CHECKING:
    import yourdfpy

GIZMO_NAME = "/leader/handle"
ROBOT_ROOT = "/robot"
FORCE_SCALE = 0.01  # [m/N] arrow length per newton
MAX_ARROW = 1.5  # [m]
MAX_SUPPORTS = 12
SOLE = (0.20, 0.12, 0.006)  # [m] footprint box drawn on the floor (the sole's length and width)
BEAM_SECTION = 0.04  # [m]
JOINT_DEADBAND = 5e-4  # [rad] smaller joint changes are not sent to the browsers
DEFAULT_HANDLE = (2.15, 0.0, 0.85)  # [m] until sim/model says where the leader's handle is

WRIST_FRAMES = ("left_hand", "right_hand")

# the leader's hand and forearm, an adult's proportions
HAND_RADIUS = 0.045  # [m] a closed fist around the handle
FOREARM_LENGTH = 0.27  # [m] wrist to elbow
FOREARM_RADIUS = 0.033  # [m]
SLEEVE_RADIUS = 0.045  # [m]
ELBOW_RISE = math.radians(25.0)  # [rad] the elbow above the hand, carrying at waist height
PULL_BLEND = 5.0  # [N] a horizontal pull this strong turns the forearm half-way onto its line
SKIN, SLEEVE = (224, 172, 140), (70, 90, 140)
PATH_LIFT = 0.004  # [m] the paths lie just above the floor


def joint_frame(server: viser.ViserServer, urdf: yourdfpy.URDF, child_link: str) -> viser.SceneNodeHandle:
    """The scene node `ViserUrdf(server, urdf, root_node_name=ROBOT_ROOT)` made for the joint whose
    child is `child_link`: viser names it by the link path from the URDF's base link, under
    `<root>/visual`, and hands out no list of its frames."""
    graph = urdf.scene.graph
    path = []
    link = child_link
    while link != graph.base_frame:
        path.append(link)
        link = graph.transforms.parents[link]
    name = "/".join([ROBOT_ROOT, "visual", *reversed(path)])
    handle = server.scene.get_handle_by_name(name)
    if handle is None:
        raise LookupError(f"viser has no scene node {name} for URDF link {child_link}")
    return handle


def arrow_points(origins: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """(N, 2, 3) arrow start/end points for forces [N] drawn at origins [m]."""
    vec = np.asarray(forces, dtype=float) * FORCE_SCALE
    n = np.linalg.norm(vec, axis=1, keepdims=True)
    vec = np.where(n > MAX_ARROW, vec * (MAX_ARROW / np.maximum(n, 1e-9)), vec)
    vec = np.where(n < 1e-4, np.array([0.0, 0.0, 1e-4]), vec)  # a zero-length arrow has no direction
    o = np.asarray(origins, dtype=float)
    return np.stack([o, o + vec], axis=1)


def forearm_axis(pull, outward) -> np.ndarray:
    """Unit vector from the leader's hand to the elbow: on the leader's side of the handle
    (`outward`, from the robot to the hand), turned onto the line of the horizontal pull [N] as the
    pull grows (half-way at PULL_BLEND), the elbow ELBOW_RISE above the hand."""
    out = np.asarray(outward, dtype=float)[:2]
    out = out / n if (n := float(np.linalg.norm(out))) > 1e-9 else np.array([1.0, 0.0])
    f = np.asarray(pull, dtype=float)[:2]
    fn = float(np.linalg.norm(f))
    h = out
    if fn > 1e-9:
        line = f / fn if float(f @ out) >= 0.0 else -f / fn  # a push lies along the forearm too
        w = fn / (fn + PULL_BLEND)
        mixed = (1.0 - w) * out + w * line
        h = mixed / n if (n := float(np.linalg.norm(mixed))) > 1e-9 else out
    return np.array([math.cos(ELBOW_RISE) * h[0], math.cos(ELBOW_RISE) * h[1], math.sin(ELBOW_RISE)])


def z_to(direction) -> np.ndarray:
    """(w, x, y, z) turning the z axis onto `direction` (a cylinder's axis)."""
    q = np.empty(4)
    mujoco.mju_quatZ2Vec(q, np.asarray(direction, dtype=float))
    return q


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(N-1, 2, 3) segments joining consecutive points; one degenerate segment for fewer than 2."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(p) < 2:
        return np.zeros((1, 2, 3), dtype=np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


def beam_axis(model: SimModel, beam_quat) -> int:
    """Which local axis of the beam is its length: the one closest to the direction from the robot
    handles to the leader's handle (0 = x, 1 = y, 2 = z)."""
    mid = 0.5 * (np.asarray(model.robot_handle_left) + np.asarray(model.robot_handle_right))
    d = np.asarray(model.leader_handle_pos) - mid
    if np.linalg.norm(d) < 1e-6:
        return 0
    local = quat_to_matrix(beam_quat).T @ (d / np.linalg.norm(d))
    return int(np.argmax(np.abs(local)))


class Scene:
    """Owns the viser scene nodes; `update(state, telemetry)` moves them."""

    def __init__(self, server: viser.ViserServer, urdf_path: Path) -> None:
        import yourdfpy  # here, not at import: `GIZMO_NAME`'s readers need no URDF loader

        self.server = server
        sc = server.scene
        sc.set_up_direction("+z")
        # No shadow pass: a software-rendered browser (the tests') draws a moving robot far slower with one.
        sc.configure_default_lights(enabled=True, cast_shadow=False)
        sc.add_grid("/floor", width=12.0, height=8.0, cell_size=0.25, section_size=1.0, position=(1.0, 0.0, 0.0),
                    plane_color=(236, 238, 240), plane_opacity=0.6)
        self.base = sc.add_frame("/robot", show_axes=False)
        urdf = yourdfpy.URDF.load(
            str(urdf_path), build_scene_graph=True, load_meshes=True, build_collision_scene_graph=False,
            load_collision_meshes=False,
            filename_handler=partial(yourdfpy.filename_handler_magic, dir=Path(urdf_path).parent),
        )
        self.urdf = ViserUrdf(server, urdf, root_node_name=ROBOT_ROOT)
        self.kin = Kinematics.from_yourdfpy(urdf)
        # only the revolute joints move: their frames are posed here, not through `ViserUrdf.update_cfg`
        self._rev_frames = [joint_frame(server, urdf, j.child) for j in self.kin.revolute]
        self._urdf_names = self.kin.joint_order
        order = {n: i for i, n in enumerate(self._urdf_names)}
        self._rev_q = np.array([order[j.name] for j in self.kin.revolute], dtype=int)
        self._shown_q = np.full(len(self._rev_q), np.inf)  # joint angles the browsers show
        self._q_map: np.ndarray | None = None  # URDF joint i <- sim joint _q_map[i]
        self._beam_len = 1.8
        self._beam_axis = 0
        self._model: SimModel | None = None
        self._axis_pending = False
        self.beam = sc.add_box("/beam", color=(176, 124, 74), dimensions=(1.8, BEAM_SECTION, BEAM_SECTION),
                               position=(1.25, 0.0, 0.85))
        self.target_marker = sc.add_icosphere("/leader/target", radius=0.035, color=(230, 90, 40), opacity=0.8,
                                              position=DEFAULT_HANDLE)
        self.arrows = sc.add_arrows("/forces", points=arrow_points(np.zeros((3, 3)), np.zeros((3, 3))),
                                    colors=np.array([[40, 110, 230], [40, 110, 230], [230, 90, 40]], dtype=np.uint8),
                                    shaft_radius=0.008, head_radius=0.022, head_length=0.05)
        self.supports = [
            sc.add_box(f"/supports/{i}", color=(60, 160, 90), dimensions=SOLE, opacity=0.85 if i < 2 else 0.35,
                       visible=False, cast_shadow=False)
            for i in range(MAX_SUPPORTS)
        ]
        self._supports_key: tuple = ()
        self.hand = sc.add_icosphere("/leader/hand", radius=HAND_RADIUS, color=SKIN, position=DEFAULT_HANDLE,
                                     cast_shadow=False)
        self.forearm = sc.add_cylinder("/leader/forearm", radius=FOREARM_RADIUS, height=FOREARM_LENGTH, color=SKIN,
                                       cast_shadow=False)
        self.sleeve = sc.add_cylinder("/leader/sleeve", radius=SLEEVE_RADIUS, height=0.5 * FOREARM_LENGTH,
                                      color=SLEEVE, cast_shadow=False)
        self.elbow = sc.add_icosphere("/leader/elbow", radius=SLEEVE_RADIUS, color=SLEEVE, cast_shadow=False)
        self.robot_path = sc.add_line_segments("/paths/robot", points=polyline_segments(np.zeros((0, 3))),
                                               colors=(31, 119, 180), thickness=0.02)
        self.leader_path = sc.add_line_segments("/paths/leader", points=polyline_segments(np.zeros((0, 3))),
                                                colors=(224, 100, 30), thickness=0.02)
        self.footprint_trail = sc.add_line_segments("/paths/footprints", points=polyline_segments(np.zeros((0, 3))),
                                                    colors=(60, 160, 90), thickness=0.008)
        self._paths_shown: tuple[int, int, int] | None = None
        self.gizmo = sc.add_transform_controls(GIZMO_NAME, scale=0.35, disable_rotations=True, depth_test=False,
                                               position=DEFAULT_HANDLE)
        self.set_camera(DEFAULT_HANDLE)

    def set_camera(self, leader_handle, robot_base=(0.0, 0.0, 0.0)) -> None:
        """The view a new tab opens with and "Reset View" returns to (each tab is framed again for
        its own canvas once it reports its size: `web_ui.camera`); fitted to a portrait canvas, the
        tallest it is likely to be."""
        pos, look = frame(robot_base, leader_handle, aspect=0.6)
        cam = self.server.initial_camera
        cam.position = _t3(pos)
        cam.look_at = _t3(look)
        cam.fov = FOV_Y

    def set_model(self, model: SimModel) -> None:
        """A (new) simulator: map its joint order to the URDF's, resize the beam, reset the view."""
        index = {n: i for i, n in enumerate(model.joint_names)}
        self._q_map = np.array([index.get(n, -1) for n in self._urdf_names], dtype=int)
        self._beam_len = float(model.beam_length)
        self._model = model
        self._axis_pending = True  # the beam's long axis is found from the first state's beam pose
        self.set_camera(model.leader_handle_pos, model.standing_base_pos)
        self.update_robot(model.standing_base_pos, model.standing_base_quat, model.standing_q)

    def _set_beam_dims(self, axis: int) -> None:
        dims = [BEAM_SECTION] * 3
        dims[axis] = max(self._beam_len, 1e-3)
        self.beam.dimensions = (dims[0], dims[1], dims[2])

    def _urdf_q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        out = np.zeros(len(self._urdf_names))
        if self._q_map is None:  # no model yet: the project's joint order is the URDF's
            m = min(len(out), len(q))
            out[:m] = q[:m]
            return out
        ok = (self._q_map >= 0) & (self._q_map < len(q))
        out[ok] = q[self._q_map[ok]]
        return out

    def update_robot(self, base_pos, base_quat, q) -> np.ndarray:
        """Pose the robot; returns q in URDF order."""
        self.base.position = _t3(base_pos)
        self.base.wxyz = _t4(base_quat)
        qq = self._urdf_q(q)
        # Only joints that moved more than JOINT_DEADBAND: a standing robot's servo jitter would
        # otherwise re-send every frame and make every browser re-render the scene.
        moved = np.abs(qq[self._rev_q] - self._shown_q) > JOINT_DEADBAND
        if moved.any():
            quats = self.kin.revolute_quats(qq)
            for i in np.flatnonzero(moved):
                self._rev_frames[i].wxyz = quats[i]
            self._shown_q[moved] = qq[self._rev_q][moved]
        return qq

    def update(self, state: SimState, tel: ControllerTelemetry | None) -> None:
        if self._axis_pending and self._model is not None:
            self._axis_pending = False
            self._beam_axis = beam_axis(self._model, state.beam_quat)
            self._set_beam_dims(self._beam_axis)
        with self.server.atomic():
            qq = self.update_robot(state.base_pos, state.base_quat, state.q)
            self.beam.position = _t3(state.beam_pos)
            self.beam.wxyz = _t4(state.beam_quat)
            self.target_marker.position = _t3(state.leader_target)
            wrists = [world_point(state.base_pos, state.base_quat, self.kin.link_pose(f, qq)) for f in WRIST_FRAMES]
            origins = np.array([wrists[0], wrists[1], self._leader_grip_point(state)])
            forces = np.array([state.wrench_left[:3], state.wrench_right[:3], state.leader_force[:3]])
            self.arrows.points = arrow_points(origins, forces).astype(np.float32)
            self._update_partner(state, origins[2])
            if tel is not None:
                self._update_supports(tel)

    def _update_partner(self, state: SimState, grip_point: np.ndarray) -> None:
        """The leader's hand on the handle (at its target once it let go), the forearm along its pull."""
        hand = grip_point if state.leader_active or np.linalg.norm(state.leader_force) > 1e-6 \
            else np.asarray(state.leader_target, dtype=float)
        axis = forearm_axis(state.leader_force, hand - np.asarray(state.base_pos, dtype=float))
        self.hand.position = _t3(hand)
        wrist = hand + HAND_RADIUS * 0.6 * axis
        q = _t4(z_to(axis))
        self.forearm.position = _t3(wrist + 0.5 * FOREARM_LENGTH * axis)
        self.forearm.wxyz = q
        self.sleeve.position = _t3(wrist + 0.75 * FOREARM_LENGTH * axis)
        self.sleeve.wxyz = q
        self.elbow.position = _t3(wrist + FOREARM_LENGTH * axis)

    def update_paths(self, paths: Paths) -> None:
        """Redraw the paths and the footprint trail if they changed since last shown."""
        if paths.version == self._paths_shown:
            return
        self._paths_shown = paths.version
        lift = np.array([0.0, 0.0, PATH_LIFT])
        robot = paths.robot.points()  # on the floor
        leader = paths.leader.points()  # at the hand's height: where the person's hand went
        feet = [np.column_stack([sole_corners(f), np.zeros(4)]) for f in paths.feet.footprints()]
        outline = np.concatenate([np.stack([c, np.roll(c, -1, axis=0)], axis=1) for c in feet]) if feet \
            else np.zeros((1, 2, 3))
        with self.server.atomic():
            self.robot_path.points = polyline_segments(robot + lift)
            self.leader_path.points = polyline_segments(leader + lift)
            self.footprint_trail.points = (outline + 2 * lift).astype(np.float32)

    def beam_ends(self, state: SimState) -> tuple[np.ndarray, np.ndarray]:
        """[m] the two ends of the beam's long axis."""
        R = quat_to_matrix(state.beam_quat)
        half = np.zeros(3)
        half[self._beam_axis] = 0.5 * self._beam_len
        c = np.asarray(state.beam_pos)
        return c + R @ half, c - R @ half

    def _leader_grip_point(self, state: SimState) -> np.ndarray:
        """The beam end nearest the leader's hand: where the leader's force acts."""
        ends = self.beam_ends(state)
        target = np.asarray(state.leader_target)
        return min(ends, key=lambda e: float(np.linalg.norm(e - target)))

    def _update_supports(self, tel: ControllerTelemetry) -> None:
        key = tuple((round(s.x, 3), round(s.y, 3), round(s.yaw, 3), s.side) for s in tel.supports[:MAX_SUPPORTS])
        if key == self._supports_key:
            return
        self._supports_key = key
        for i, box in enumerate(self.supports):
            if i < len(key):
                x, y, yaw, _side = key[i]
                box.position = (x, y, SOLE[2] / 2 + 0.001)
                wxyz = np.empty(4)
                mujoco.mju_axisAngle2Quat(wxyz, np.array([0.0, 0.0, 1.0]), yaw)
                box.wxyz = wxyz
                box.visible = True
            else:
                box.visible = False


def _t3(v: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _t4(v: Sequence[float] | np.ndarray) -> tuple[float, float, float, float]:
    return float(v[0]), float(v[1]), float(v[2]), float(v[3])
