"""The sole's contact parameters: the torsional friction's closed form, the model they build, and
the sole box against Talos' foot as the URDF's collision mesh draws it."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from cfg import CfgError
from robot.description import load_description
from sim.config import SimCfg, SoleCfg
from sim.scene import rect_mean_radius, sole_torsional_friction

FOOT_MESH = "example-robot-data/robots/talos_data/meshes/v2/ankle_X_collision.stl"
SOLE_DROP = 0.107  # [m] the URDF's sole frame below the ankle (leg_*_sole_fix_joint)
FLAT = 0.003  # [m] a foot point this close to the floor bears load (a rubber sole's give)


def mean_radius_numeric(length: float, width: float, n: int = 600) -> float:
    u = (np.arange(n) + 0.5) / n - 0.5
    x, y = np.meshgrid(u * length, u * width)
    return float(np.hypot(x, y).mean())


@pytest.mark.parametrize(("length", "width"), [(0.20, 0.12), (1.0, 1.0), (0.3, 0.05)])
def test_rect_mean_radius_is_the_mean_distance_from_the_centre(length, width):
    assert rect_mean_radius(length, width) == pytest.approx(mean_radius_numeric(length, width), rel=1e-4)


def test_rect_mean_radius_of_a_square_has_the_textbook_value():
    # a unit square's mean distance from its centre: (sqrt 2 + ln(1 + sqrt 2)) / 6
    assert rect_mean_radius(1.0, 1.0) == pytest.approx((math.sqrt(2) + math.log(1 + math.sqrt(2))) / 6)


def test_each_corner_point_twists_like_a_quarter_of_the_sole():
    sole = SoleCfg(size=(0.20, 0.12, 0.02), friction=0.8)
    r_eff = rect_mean_radius(0.20, 0.12)
    assert sole_torsional_friction(sole) == pytest.approx(0.8 * r_eff / 2)  # a quarter: half the size
    assert 0.02 < sole_torsional_friction(SoleCfg()) < 0.05  # [m] a few cm, not the sole's half-diagonal


def foot_outline() -> tuple[np.ndarray, np.ndarray]:
    """The (x, y) extent [m] in the sole frame of Talos' foot mesh within FLAT of its lowest point."""
    data = (load_description().share_dir / FOOT_MESH).read_bytes()
    n = struct.unpack("<I", data[80:84])[0]
    tri = np.frombuffer(data[84 : 84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    v = tri["v"].reshape(-1, 3).astype(float)
    assert v[:, 2].min() == pytest.approx(-SOLE_DROP, abs=1e-3)  # the sole frame is the foot's bottom
    low = v[v[:, 2] < v[:, 2].min() + FLAT]
    return low[:, :2].min(axis=0), low[:, :2].max(axis=0)


def test_the_sole_box_is_talos_foot_without_exceeding_it():
    lo, hi = foot_outline()
    L, W, _ = SimCfg().sole.size
    box_lo, box_hi = np.array([-L / 2, -W / 2]), np.array([L / 2, W / 2])
    # no wider than the foot (2 mm: the mesh's toe lies 1 mm behind the box's), and at least 90 %
    # of its area: the support polygon the walker plans with is the real one or a little inside it
    assert np.all(box_lo >= lo - 0.002) and np.all(box_hi <= hi + 0.002)
    assert L * W >= 0.9 * float(np.prod(hi - lo))


def test_the_model_holds_yaw_only_when_asked():
    from robot.description import load_description as load
    from sim.posture import standing_posture
    from sim.scene import build_scene

    desc = load()
    for holds, condim, noslip in ((False, 3, 0), (True, 4, 7)):
        cfg = SimCfg(sole=SoleCfg(holds_yaw=holds, noslip_iterations=7, solref=(0.012, 1.7)))
        model, index, _ = build_scene(desc, cfg, standing_posture(desc, cfg.posture))
        g = index.sole_geoms[0]
        floor = model.geom("floor").id
        assert model.geom_condim[g] == condim and model.opt.noslip_iterations == noslip
        if holds:
            assert model.geom_friction[g, 1] == pytest.approx(sole_torsional_friction(cfg.sole))
            # the sole's own contact, not a mix with the floor's: it has the higher priority
            assert model.geom_priority[g] > model.geom_priority[floor]
            assert model.geom_solref[g] == pytest.approx([0.012, 1.7])
        else:  # MuJoCo's own soft contact, as the floor's
            assert model.geom_priority[g] == model.geom_priority[floor]
            assert model.geom_solref[g] == pytest.approx(model.geom_solref[floor])


def test_a_sole_contact_faster_than_two_physics_steps_is_refused():
    fast = SoleCfg(holds_yaw=True, solref=(0.003, 2.0))  # [s] under 2 x 2 ms
    with pytest.raises(CfgError, match="sole.solref"):
        SimCfg(dt_physics=0.002, dt_control=0.004, sole=fast)
    SimCfg(dt_physics=0.001, dt_control=0.004, sole=fast)
    SimCfg(dt_physics=0.002, dt_control=0.004, sole=SoleCfg(holds_yaw=False, solref=(0.003, 2.0)))  # not used
