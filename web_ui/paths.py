"""Where the robot and the leader have been: bounded trails of the robot's base, the leader's hand
and the robot's footprints, and the top view that draws them. Pure: no viser.

Each trail is a ring buffer that takes a point only once it is `min_step` from the last one (so a
standing robot adds nothing, and the capacity is a length of path); the oldest points go first.
The footprints are the controller's current support (`controller/telemetry` `supports[0]`: the
current support group comes first, the planned ones after it), taken when it is a new one.
The top view is an SVG drawn in the world frame seen from above: x to the right, y up.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from protocol.messages import ControllerTelemetry, SimState
from web_ui.kinematics import quat_to_matrix

SOLE_LENGTH, SOLE_WIDTH = 0.20, 0.12  # [m] the sole, as the scene draws it
ROBOT_COLOR, LEADER_COLOR, FOOT_COLOR, BEAM_COLOR = "#1f77b4", "#e0641e", "#3ca05a", "#b07c4a"


class Trail:
    """A bounded path: points at least `min_step` apart, the newest `capacity` of them."""

    def __init__(self, capacity: int = 2000, min_step: float = 0.02) -> None:
        self.min_step = min_step  # [m]
        self._p: deque[tuple[float, float, float]] = deque(maxlen=capacity)
        self.version = 0  # counts changes, for a view to redraw only when needed

    def add(self, p: Sequence[float]) -> bool:
        """Take `p` [m] if it is `min_step` from the last point; whether it was taken."""
        q = (float(p[0]), float(p[1]), float(p[2]))
        if not all(math.isfinite(v) for v in q):
            return False
        if self._p and math.dist(q, self._p[-1]) < self.min_step:
            return False
        self._p.append(q)
        self.version += 1
        return True

    def clear(self) -> None:
        self._p.clear()
        self.version += 1

    def points(self) -> np.ndarray:
        """(N, 3) oldest first."""
        return np.array(self._p, dtype=float).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self._p)


@dataclass(frozen=True)
class Footprint:
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    side: str


class FootprintTrail:
    """The footprints the robot has stood on, newest `capacity` of them."""

    def __init__(self, capacity: int = 60, same: float = 0.02, same_yaw: float = math.radians(3.0)) -> None:
        self.same = same  # [m] a support this close to the last one of its side is that one
        self.same_yaw = same_yaw  # [rad]
        self._f: deque[Footprint] = deque(maxlen=capacity)
        self.version = 0

    def add(self, f: Footprint) -> bool:
        last = next((g for g in reversed(self._f) if g.side == f.side), None)
        if last is not None and math.hypot(f.x - last.x, f.y - last.y) < self.same \
                and abs(_wrap(f.yaw - last.yaw)) < self.same_yaw:
            return False
        self._f.append(f)
        self.version += 1
        return True

    def clear(self) -> None:
        self._f.clear()
        self.version += 1

    def footprints(self) -> tuple[Footprint, ...]:
        return tuple(self._f)

    def __len__(self) -> int:
        return len(self._f)


def yaw_of(quat: Sequence[float]) -> float:
    """[rad] heading of a body (w, x, y, z): the angle of its x axis on the floor."""
    R = quat_to_matrix(quat)
    return math.atan2(R[1, 0], R[0, 0])


class Paths:
    """The robot's and the leader's paths and the robot's footprints since the last reset."""

    def __init__(self, capacity: int = 2000, min_step: float = 0.02, footprints: int = 60) -> None:
        self.robot = Trail(capacity, min_step)
        self.leader = Trail(capacity, min_step)
        self.feet = FootprintTrail(footprints)

    def add_state(self, st: SimState) -> None:
        self.robot.add((st.base_pos[0], st.base_pos[1], 0.0))
        self.leader.add(st.leader_target)

    def add_telemetry(self, tel: ControllerTelemetry) -> None:
        if tel.supports:
            s = tel.supports[0]
            self.feet.add(Footprint(s.x, s.y, s.yaw, str(s.side)))

    def clear(self) -> None:
        self.robot.clear()
        self.leader.clear()
        self.feet.clear()

    @property
    def version(self) -> tuple[int, int, int]:
        return (self.robot.version, self.leader.version, self.feet.version)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def decimate(points: np.ndarray, max_points: int) -> np.ndarray:
    """At most `max_points` of `points`, evenly strided, the last one kept."""
    if len(points) <= max_points:
        return points
    idx = np.linspace(0, len(points) - 1, max_points).round().astype(int)
    return points[idx]


def sole_corners(f: Footprint) -> np.ndarray:
    """(4, 2) corners of a footprint's sole on the floor [m]."""
    c, s = math.cos(f.yaw), math.sin(f.yaw)
    half = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [0.5 * SOLE_LENGTH, 0.5 * SOLE_WIDTH]
    return np.array([f.x, f.y]) + half @ np.array([[c, s], [-s, c]])


@dataclass(frozen=True)
class TopView:
    """What the top view draws now, besides the trails: the robot's pose, the beam, the hand, the
    current and planned supports."""

    base_xy: tuple[float, float]  # [m]
    heading: float  # [rad]
    beam_ends: tuple[tuple[float, float], tuple[float, float]]  # [m]
    leader_xy: tuple[float, float]  # [m]
    supports: tuple[Footprint, ...] = ()


def view_box(groups: Sequence[np.ndarray], pad: float = 0.5, min_size: float = 3.0) -> tuple[float, float, float]:
    """(x_min, y_min, size) [m] of a square that holds every (N, 2) point group with `pad` around."""
    pts = np.vstack([g.reshape(-1, 2) for g in groups if len(g)]) if any(len(g) for g in groups) else np.zeros((1, 2))
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    size = max(float((hi - lo).max()), min_size)
    mid = 0.5 * (lo + hi)
    return float(mid[0] - size / 2), float(mid[1] - size / 2), size


def top_view_svg(paths: Paths, now: TopView | None, px: int = 320, max_points: int = 400) -> str:
    """The top view as an SVG of `px` pixels square (scaled to the panel's width): a 1 m grid,
    the robot's path (blue) and the leader's (orange), the footprints stood on (green outlines),
    the current and planned supports (filled), the beam, the robot with its heading, the hand."""
    robot = decimate(paths.robot.points()[:, :2], max_points)
    leader = decimate(paths.leader.points()[:, :2], max_points)
    feet = paths.feet.footprints()
    extra = [np.array(now.beam_ends), np.array([now.base_xy, now.leader_xy])] if now is not None else []
    x0, y0, size = view_box([robot, leader, *(sole_corners(f) for f in feet), *extra])
    k = px / size  # [px/m]

    def pix(p) -> tuple[float, float]:
        return (p[0] - x0) * k, (y0 + size - p[1]) * k

    def xy(p) -> str:
        u, v = pix(p)
        return f"{u:.1f},{v:.1f}"

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {px} {px}" width="100%" '
           f'style="background:#f6f7f8;border:1px solid #ddd" font-family="sans-serif" font-size="11">']
    for gx in range(math.ceil(x0), math.floor(x0 + size) + 1):
        out.append(f'<line x1="{(gx - x0) * k:.1f}" y1="0" x2="{(gx - x0) * k:.1f}" y2="{px}" stroke="#e2e4e7"/>')
    for gy in range(math.ceil(y0), math.floor(y0 + size) + 1):
        y = (y0 + size - gy) * k
        out.append(f'<line x1="0" y1="{y:.1f}" x2="{px}" y2="{y:.1f}" stroke="#e2e4e7"/>')
    for f in feet:
        out.append(f'<polygon points="{" ".join(xy(c) for c in sole_corners(f))}" fill="none" '
                   f'stroke="{FOOT_COLOR}" stroke-opacity="0.6"/>')
    for trail, color in ((leader, LEADER_COLOR), (robot, ROBOT_COLOR)):
        if len(trail) >= 2:
            out.append(f'<polyline points="{" ".join(xy(p) for p in trail)}" fill="none" stroke="{color}" '
                       f'stroke-width="2" stroke-linejoin="round"/>')
    if now is not None:
        for i, f in enumerate(now.supports):
            out.append(f'<polygon points="{" ".join(xy(c) for c in sole_corners(f))}" fill="{FOOT_COLOR}" '
                       f'fill-opacity="{0.7 if i < 2 else 0.25}"/>')
        (ax, ay), (bx_, by_) = (pix(e) for e in now.beam_ends)
        out.append(f'<line x1="{ax:.1f}" y1="{ay:.1f}" x2="{bx_:.1f}" y2="{by_:.1f}" stroke="{BEAM_COLOR}" '
                   'stroke-width="4" stroke-linecap="round"/>')
        c, s = math.cos(now.heading), math.sin(now.heading)
        bx, by = now.base_xy
        tip = (bx + 0.35 * c, by + 0.35 * s)
        left = (bx - 0.15 * c - 0.2 * s, by - 0.15 * s + 0.2 * c)
        right = (bx - 0.15 * c + 0.2 * s, by - 0.15 * s - 0.2 * c)
        out.append(f'<polygon points="{xy(tip)} {xy(left)} {xy(right)}" fill="{ROBOT_COLOR}" stroke="#123"/>')
        lx, ly = pix(now.leader_xy)
        out.append(f'<circle cx="{lx:.1f}" cy="{ly:.1f}" r="6" fill="{LEADER_COLOR}" stroke="#632"/>')
    scale_px = k * 1.0
    out.append(f'<line x1="8" y1="{px - 10}" x2="{8 + scale_px:.1f}" y2="{px - 10}" stroke="#333" stroke-width="2"/>'
               f'<text x="{10 + scale_px:.1f}" y="{px - 6}" fill="#333">1 m</text>')
    out.append(f'<text x="8" y="14" fill="{ROBOT_COLOR}">robot</text>'
               f'<text x="50" y="14" fill="{LEADER_COLOR}">leader</text>'
               f'<text x="100" y="14" fill="{FOOT_COLOR}">footprints</text>'
               f'<text x="{px - 44}" y="14" fill="#666">x → y ↑</text>')
    out.append("</svg>")
    return "".join(out)
