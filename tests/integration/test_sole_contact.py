"""With `SoleCfg.holds_yaw`, the soles hold their yaw on the floor as rubber soles do, and slide
when a real sole would.

A standing robot's soles resist a twist about the vertical through their midpoint up to Coulomb's
M_c = μ N r_eff: N the soles' normal load (the robot's weight and its share of the beam's), r_eff
the mean distance from the midpoint over both soles' area (uniform pressure, feet flat), about
0.10 m for Talos' 0.20 x 0.12 m soles 17 cm apart: M_c ≈ 95 N·m at μ = 1.

The twist is a pure moment about the vertical applied to the base: the same couple anywhere on the
robot, it reaches the floor through the legs. The soles' own yaw is what is measured (the base's adds
the servos' compliance). Below M_c a sole does not slide: 0.1° at the sole's far corner, 17.5 cm from
the midpoint, is 0.3 mm, the order of a rubber sole's shear, while MuJoCo's soft friction alone
creeps by degrees in seconds. Well above M_c the soles slide. MuJoCo's contact points sit at the
soles' corners, further from the midpoint than the soles' mean, so the model holds somewhat more
than M_c (less than 1.5 M_c); twice M_c leaves tens of N·m to turn the robot (a few kg·m² about
the vertical), tens of degrees a second, so 5° within 2 s is a slide, not glue.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config import SimCfg, SoleCfg
from sim.simulator import Simulator

RAMP = 0.5  # [s] the moment rises smoothly over this, then holds
HOLD_BELOW = 4.0  # [s] held below the limit: long enough to show a creep
HOLD_ABOVE = 2.0  # [s] held above it
SLIP_MAX = 0.1  # [deg] a sole's yaw below the limit (0.3 mm at its far corner)
SLIDE_MIN = 5.0  # [deg] a sole's yaw above it


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator(SimCfg(sole=SoleCfg(holds_yaw=True)))


def sole_yaws(sim: Simulator) -> np.ndarray:
    """Each sole's yaw [deg] from its geom's orientation."""
    R = sim.data.geom_xmat[list(sim.index.sole_geoms)].reshape(2, 3, 3)
    return np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


def coulomb_limit(sim: Simulator) -> float:
    """M_c = μ N r_eff [N·m] of the standing robot's two soles about their midpoint."""
    d, idx, sole = sim.data, sim.index, sim.cfg.sole
    N = float(sum(d.sensordata[a] for a in idx.sole_touch_adr))
    centres = d.geom_xpos[list(idx.sole_geoms), :2]
    mid = centres.mean(axis=0)
    L, W, _ = sole.size
    u = (np.arange(200) + 0.5) / 200 - 0.5  # cell centres across one side, in units of its length
    gx, gy = np.meshgrid(u * L, u * W)
    r = [np.hypot(c[0] + gx - mid[0], c[1] + gy - mid[1]) for c in centres]  # soles at yaw 0
    return sole.friction * N * float(np.mean(r))


def twist(sim: Simulator, M: float, hold: float) -> np.ndarray:
    """Sole yaw change [deg] at each tick under a moment M [N·m] about +z on the base."""
    sim.reset()
    base = sim.model.body("base_link").id
    y0 = sole_yaws(sim)
    dt = sim.cfg.dt_control
    out = []
    try:
        for k in range(round((RAMP + hold) / dt)):
            s = min(1.0, k * dt / RAMP)
            sim.data.xfrc_applied[base, 5] = M * s * s * (3 - 2 * s)
            sim.step_control()
            out.append(sole_yaws(sim) - y0)
    finally:
        sim.data.xfrc_applied[base] = 0.0
    return np.array(out)


def test_the_coulomb_limit_of_standing_talos_is_about_a_hundred_newton_metres(sim):
    sim.reset()
    robot_weight = sim.model.body_subtreemass[sim.model.body("base_link").id] * sim.cfg.gravity
    # N is the robot's weight and part of the beam's; r_eff lies between the feet's half spacing
    # and their corners' distance from the midpoint
    M_c = coulomb_limit(sim)
    assert 0.08 * robot_weight < M_c < 0.18 * (robot_weight + sim.cfg.beam.mass * sim.cfg.gravity)


def test_a_twist_below_what_real_soles_hold_does_not_turn_them(sim):
    M_c = coulomb_limit(sim)
    yaw = twist(sim, 0.8 * M_c, HOLD_BELOW)
    assert np.abs(yaw).max() < SLIP_MAX, f"soles turned {np.abs(yaw).max():.3f}° under 0.8 M_c = {0.8 * M_c:.0f} N·m"


def test_a_twist_well_above_what_real_soles_hold_slides_them(sim):
    M_c = coulomb_limit(sim)
    yaw = twist(sim, 2.0 * M_c, HOLD_ABOVE)
    assert np.all(yaw[-1] > SLIDE_MIN), f"soles turned only {yaw[-1]}° under 2 M_c = {2 * M_c:.0f} N·m"
    assert math.isfinite(float(yaw[-1].sum()))
