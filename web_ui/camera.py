"""Where each browser tab's camera looks: framing the robot and the beam, and following them as
they walk. Pure numpy: no viser.

Framing. The camera looks from ahead of the robot on its right and above (`VIEW_DIR`), at the
middle of the pair (robot base and leader's hand). What must be in view is a vertical cylinder
around that middle, wide enough for the robot, the beam and the leader's hand whichever way the
pair has turned, from the floor to above the robot's head (`frame_points`). The distance that
puts every point of it inside the frustum is closed form (`fit_distance`): for a point at offset
r from the look-at point, with the camera at distance d along the view direction, the depth is
d + r·f and the point is in view when |r·right| <= tan(fov_x/2) (d + r·f) and
|r·up| <= tan(fov_y/2) (d + r·f). The horizontal half-angle comes from the canvas's aspect ratio
(fov is vertical in three.js), which is why a tall window needs a farther camera: a view fitted to
the height alone cut the robot off at the left of a 1400x1600 window.

Following. The middle of the pair is low-pass filtered (`Follow`, time constant `tau`: the base
sways from foot to foot at each step, which the view should not) and each tab's camera and
look-at point are moved by the filtered displacement, in steps of at least `min_step`: whatever
orbit and zoom the person chose stay as they are, only carried along. A jump (reset, a restarted
simulator) moves the view at once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Vec = Sequence[float] | np.ndarray

# look-at -> camera: ahead of the robot on its right, 30 degrees up. Seen from there the handle's
# x, y and z arrows point 55 degrees apart on screen, none shorter than 0.7 of its length, so each
# can be grabbed (seen from the side, y pointed nearly where z does, and a drag in y took z)
VIEW_DIR = np.array([1.0, -1.4, 1.0]) / np.linalg.norm([1.0, -1.4, 1.0])
UP = np.array([0.0, 0.0, 1.0])
FOV_Y = math.radians(50.0)  # [rad] vertical field of view
ROBOT_RADIUS = 0.45  # [m] the robot's footprint with its arms, around its base
ROBOT_HEIGHT = 1.85  # [m] Talos is 1.75 m tall
LOOK_HEIGHT = 0.8  # [m] the height the camera looks at: the beam's
MARGIN = 0.06  # fraction of the half-width kept free at the canvas's edges


def middle(robot_base: Vec, leader_hand: Vec) -> np.ndarray:
    """The look-at point: midway between the robot's base and the leader's hand, at beam height."""
    m = 0.5 * (np.asarray(robot_base, dtype=float)[:3] + np.asarray(leader_hand, dtype=float)[:3])
    m[2] = LOOK_HEIGHT
    return m


def frame_points(robot_base: Vec, leader_hand: Vec, n: int = 16) -> np.ndarray:
    """(2n, 3) points on a vertical cylinder around the pair's middle that holds the robot, the
    beam and the leader's hand in any heading: radius half their distance plus the robot's."""
    a = np.asarray(robot_base, dtype=float)[:2]
    b = np.asarray(leader_hand, dtype=float)[:2]
    c = 0.5 * (a + b)
    radius = 0.5 * float(np.linalg.norm(b - a)) + ROBOT_RADIUS
    phi = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    ring = c + radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    low = np.column_stack([ring, np.zeros(n)])
    high = np.column_stack([ring, np.full(n, ROBOT_HEIGHT)])
    return np.vstack([low, high])


def camera_basis(view_dir: Vec, up: Vec = UP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) of a camera whose position lies along `view_dir` from its look-at point."""
    f = -np.asarray(view_dir, dtype=float)
    f /= np.linalg.norm(f)
    right = np.cross(f, np.asarray(up, dtype=float))
    if np.linalg.norm(right) < 1e-9:  # looking straight down or up: any horizontal right will do
        right = np.cross(f, np.array([0.0, 1.0, 0.0]))
    right /= np.linalg.norm(right)
    return f, right, np.cross(right, f)


def fit_distance(points: np.ndarray, look_at: Vec, view_dir: Vec, fov_y: float,
                 aspect: float, margin: float = MARGIN, near: float = 0.2) -> float:
    """[m] the least distance from `look_at` along `view_dir` at which every point is inside the
    frustum of vertical field of view `fov_y` [rad] and width/height `aspect`, `margin` of each
    half-extent kept free (the module docstring derives it)."""
    if not (fov_y > 0.0 and aspect > 0.0):
        raise ValueError(f"fov_y {fov_y} and aspect {aspect} must be > 0")
    f, right, up = camera_basis(view_dir)
    r = np.asarray(points, dtype=float) - np.asarray(look_at, dtype=float)
    ty = math.tan(0.5 * fov_y) * (1.0 - margin)
    tx = math.tan(0.5 * fov_y) * aspect * (1.0 - margin)
    depth_offset = r @ f
    need = np.maximum(np.abs(r @ right) / tx, np.abs(r @ up) / ty) - depth_offset
    return float(max(need.max(), near - depth_offset.min()))


def frame(robot_base: Vec, leader_hand: Vec, aspect: float, fov_y: float = FOV_Y,
          view_dir: Vec = VIEW_DIR) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) of a camera looking along `view_dir` that frames the pair."""
    look = middle(robot_base, leader_hand)
    d = fit_distance(frame_points(robot_base, leader_hand), look, view_dir, fov_y, aspect)
    return look + d * np.asarray(view_dir, dtype=float) / np.linalg.norm(view_dir), look


def refit(position: Vec, look_at: Vec, robot_base: Vec,
          leader_hand: Vec, aspect: float, fov_y: float) -> tuple[np.ndarray, np.ndarray]:
    """A tab's camera after its canvas changed shape: the person's orbit direction kept, the pair
    framed again from the pair's middle."""
    d = np.asarray(position, dtype=float) - np.asarray(look_at, dtype=float)
    view_dir = d if np.linalg.norm(d) > 1e-6 else VIEW_DIR
    return frame(robot_base, leader_hand, aspect, fov_y, view_dir)


def project(points: np.ndarray, position: Vec, look_at: Vec, fov_y: float,
            aspect: float) -> np.ndarray:
    """(N, 3) normalised device coordinates (x, y in [-1, 1] inside the view; depth [m]) of world
    points seen by a pinhole camera at `position` looking at `look_at`, z up."""
    pos = np.asarray(position, dtype=float)
    f, right, up = camera_basis(pos - np.asarray(look_at, dtype=float))
    r = np.asarray(points, dtype=float) - pos
    depth = r @ f
    t = math.tan(0.5 * fov_y)
    return np.column_stack([(r @ right) / (depth * t * aspect), (r @ up) / (depth * t), depth])


class Follow:
    """The low-pass filtered middle of the pair, and the displacement to move the cameras by."""

    def __init__(self, tau: float = 0.6, min_step: float = 0.01, jump: float = 1.0) -> None:
        self.tau = tau  # [s] filter time constant
        self.min_step = min_step  # [m] smaller displacements wait (each move is a message to every tab)
        self.jump = jump  # [m] a target this far from the filtered point is a reset: moved at once
        self.point: np.ndarray | None = None  # filtered middle [m]
        self.shown: np.ndarray | None = None  # where the cameras were last moved for [m]
        self._t = -math.inf

    def reset(self, point: Vec, t: float) -> None:
        self.point = np.asarray(point, dtype=float)[:3].copy()
        self.shown = self.point.copy()
        self._t = t

    def update(self, target: Vec, t: float) -> np.ndarray | None:
        """Filter `target` (the pair's middle at time `t` [s]); the displacement [m] to move the
        cameras by now, or None."""
        p = np.asarray(target, dtype=float)[:3]
        if self.point is None or self.shown is None:
            self.reset(p, t)
            return None
        if np.linalg.norm(p - self.point) > self.jump:
            self.point = p.copy()
        else:
            a = 1.0 - math.exp(-max(t - self._t, 0.0) / self.tau)
            self.point = self.point + a * (p - self.point)
        self._t = t
        delta = self.point - self.shown
        delta[2] = 0.0  # the view follows on the floor; the height is the person's to choose
        if np.linalg.norm(delta) < self.min_step:
            return None
        self.shown = self.shown + delta
        return delta
