"""Admittance of Section III against eqs. (1)-(8), with closed-form solutions where they exist."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from control.admittance import (
    Admittance,
    discretize,
    equilibrium_trajectory,
    impedance_force,
)
from control.config import AdmittanceCfg

G = 9.81


def free_decay(t, e0, de0, m, k, b):
    """Closed-form solution e(t) of m ë + b ė + k e = 0 (eq. (4)), not critically damped."""
    disc = complex(b * b - 4 * m * k)
    l1 = (-b + np.sqrt(disc)) / (2 * m)
    l2 = (-b - np.sqrt(disc)) / (2 * m)
    c1 = (de0 - l2 * e0) / (l1 - l2)
    c2 = e0 - c1
    return (c1 * np.exp(l1 * t) + c2 * np.exp(l2 * t)).real


def held_beam(m):
    """F_meas (robot on beam) of hands holding a still beam share of mass m: (0, 0, m g)."""
    return np.array([0.0, 0.0, m * G])


def run_free(adm, x_0, m, dt, n):
    xs = []
    for _ in range(n):
        x, _ = adm.step(held_beam(m), x_0, dt)
        xs.append(x)
    return np.array(xs)


@settings(max_examples=30, deadline=None)
@given(
    m=st.floats(0.5, 50.0),
    k=st.floats(5.0, 500.0),
    b=st.floats(5.0, 400.0),
    dt=st.floats(1e-4, 0.01),
    e0=st.floats(-0.3, 0.3),
    de0=st.floats(-0.5, 0.5),
)
def test_standalone_error_follows_the_analytic_decay_of_eq4(m, k, b, dt, e0, de0):
    # Eq. (4) with x_d constant: x_0 = x_d by eq. (3), and x - x_d decays as m ë + b ė + k e = 0.
    cfg = AdmittanceCfg(k_xy=k, b_xy=b, k_z=k, b_z=b)
    m_r = m * cfg.inertia_factor
    assume(abs(b * b - 4 * m_r * k) > 1e-2 * b * b)  # the closed form above excludes critical damping
    adm = Admittance(cfg)
    x_d = np.array([0.4, -0.1, 1.0])
    adm.reset(x_d + e0, [de0, de0, de0], m=m)
    n = 1000
    m_r = m * cfg.inertia_factor  # the inertia the hands render (`AdmittanceCfg.inertia_factor`)
    assert adm.m == m and adm.m_rendered == pytest.approx(m_r)
    xs = run_free(adm, equilibrium_trajectory(x_d, 0.0, 0.0, m_r, cfg.k_xy, cfg.b_xy), m, dt, n)
    t = dt * np.arange(1, n + 1)
    expected = free_decay(t, e0, de0, m_r, k, b)
    # Exact discretisation: only rounding. Relative to the error's own scale it stays ~1e-9; in
    # absolute terms x itself (|x| <= 1 m) is rounded at each step (eps ~2e-16), and a heavily
    # overdamped slow pole barely decays in n = 1000 steps, so up to n·eps·|x| ~ 2e-13 m adds up
    # (the 1e-11 m floor leaves a margin over that).
    scale = abs(e0) + abs(de0) * m_r / b + 1e-3
    for axis in range(3):
        np.testing.assert_allclose(xs[:, axis] - x_d[axis], expected, rtol=0, atol=1e-9 * scale + 1e-11)


def test_critically_damped_decay():
    m, k = 5.0, 40.0  # the share m; the hands render inertia_factor times it
    cfg = AdmittanceCfg(k_xy=k, b_xy=1.0)
    m_r = m * cfg.inertia_factor
    b = 2 * math.sqrt(m_r * k)
    w = b / (2 * m_r)
    adm = Admittance(dataclasses.replace(cfg, b_xy=b))
    adm.reset([0.1, 0.0, 0.0], m=m)
    dt, n = 0.01, 400
    xs = run_free(adm, np.zeros(3), m, dt, n)
    t = dt * np.arange(1, n + 1)
    np.testing.assert_allclose(xs[:, 0], 0.1 * (1 + w * t) * np.exp(-w * t), atol=1e-12)


def test_ramp_tracking_of_eq4_with_x0_from_eq3():
    # x_d = V t; x_0 from eq. (3) is linear in t. Fed at each step's midpoint, x_0 differs from the
    # true input by k·V·(t - t_mid), zero on average: the state error it leaves is of order
    # h²·k·V/m (the midpoint rule's h²/12 times the input rate k·V/m), far below the decay.
    m, dt, V = 5.0, 0.005, 0.2
    cfg = AdmittanceCfg()
    k, b = cfg.k_xy, cfg.b_xy
    m_r = m * cfg.inertia_factor  # the inertia the hands render in eqs. (2)-(3)
    adm = Admittance(cfg)
    e0 = 0.05
    adm.reset([e0, 0.0, 0.0], m=m)
    n = int(30.0 / dt)  # 14 time constants b/k of the slow pole
    err = []
    for i in range(n):
        t_mid = (i + 0.5) * dt
        x_0 = equilibrium_trajectory(np.array([V * t_mid, 0.0, 0.0]), np.array([V, 0, 0]), 0.0, m_r, k, b)
        x, _ = adm.step(held_beam(m), x_0, dt)
        err.append(x[0] - V * (i + 1) * dt)
    t = dt * np.arange(1, n + 1)
    # At t = 0, e = e0 and ė = 0 - V (the hands are at rest while x_d moves at V).
    expected = free_decay(t, e0, -V, m_r, k, b)
    np.testing.assert_allclose(err, expected, atol=dt**2 * k * V / m_r)
    assert abs(err[-1]) < 2 * dt**2 * k * V / m_r  # converged: x tracks x_d


def test_x0_of_eq3_keeps_a_gap_b_V_over_k_at_constant_velocity():
    cfg = AdmittanceCfg()
    x_0 = equilibrium_trajectory(1.0, 0.15, 0.0, 5.0, cfg.k_xy, cfg.b_xy)
    assert x_0 - 1.0 == pytest.approx(cfg.b_xy * 0.15 / cfg.k_xy)  # 0.32 m, the paper's "about 0.3 m"
    assert equilibrium_trajectory(0.0, 0.0, 2.0, 5.0, 40.0, 85.0) == pytest.approx(5.0 * 2.0 / 40.0)


def test_force_sign_convention_and_static_compliance():
    # A partner pulling the beam toward +x by f and pressing it down by f_z: the robot's hands
    # push the beam with F_meas = (-f, 0, m g + f_z) at equilibrium, and yield toward the
    # partner's force by f/k on each axis.
    m, f, f_z = 5.0, 8.0, 10.0
    cfg = AdmittanceCfg()
    adm = Admittance(cfg)
    x_start = np.array([0.5, 0.0, 1.0])
    adm.reset(x_start, m=m)
    for _ in range(6000):
        x, xdot = adm.step([-f, 0.0, m * G + f_z], x_start, 0.01)
    np.testing.assert_allclose(x - x_start, [f / cfg.k_xy, 0.0, -f_z / cfg.k_z], atol=1e-9)
    # Eq. (1) then says the robot applies on the beam exactly what it measures.
    np.testing.assert_allclose(adm.force(x_start)[:2], [-f, 0.0], atol=1e-8)


def test_mass_is_estimated_while_holding_still_then_z_holds():
    m_true, n = 7.3, 40
    cfg = AdmittanceCfg(mass_samples=n)
    adm = Admittance(cfg)
    x_start = np.array([0.4, 0.1, 1.0])
    adm.reset(x_start)
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 1.0, n)
    noise -= noise.mean()  # zero-mean sensor noise: the average is exact
    for i in range(n):
        assert adm.estimating
        x, xdot = adm.step([20.0, -5.0, m_true * G + noise[i]], x_start, 0.01)
        np.testing.assert_array_equal(x, x_start)  # held still despite horizontal forces
        np.testing.assert_array_equal(xdot, 0.0)
    assert not adm.estimating
    assert adm.m == pytest.approx(m_true, rel=1e-12)
    xs = run_free(adm, x_start, m_true, 0.01, 500)
    np.testing.assert_allclose(xs, np.tile(x_start, (500, 1)), atol=1e-12)


def test_mass_estimate_floor_and_fixed_default():
    adm = Admittance(AdmittanceCfg(mass_samples=3, m_min=0.5))
    adm.reset(np.zeros(3))
    for _ in range(3):
        adm.step(np.zeros(3), np.zeros(3), 0.01)
    assert adm.m == 0.5
    adm = Admittance(AdmittanceCfg(mass_samples=0, m_default=3.0))
    adm.reset(np.zeros(3))
    assert not adm.estimating and adm.m == 3.0


@settings(deadline=None)
@given(m=st.floats(0.5, 100.0), dt=st.floats(1e-4, 0.01))
def test_discretisation_is_stable_for_paper_gains_up_to_10ms(m, dt):
    for k, b in ((40.0, 85.0), (250.0, 200.0)):
        Phi, _ = discretize(m, k, b, dt)
        assert max(abs(np.linalg.eigvals(Phi))) < 1.0


def test_clamp_is_anti_windup():
    # A partner pulling with 40 N toward +x, hands limited to 0.2 m: without anti-windup the
    # velocity would keep the 40/85 m/s the damper allows; clamped, it stays zero at the limit
    # and the hands come back as soon as the pull stops.
    m = 5.0
    adm = Admittance(AdmittanceCfg())
    adm.reset(np.zeros(3), m=m)
    lo, hi = np.array([-0.3, -1.0, -1.0]), np.array([0.2, 1.0, 1.0])
    saturated = []
    for _ in range(500):
        adm.step([-40.0, 0.0, m * G], np.zeros(3), 0.01)
        saturated.append(adm.clamp(lo, hi)[0])
    assert adm.x[0] == 0.2 and adm.xdot[0] == 0.0
    assert saturated[-1] and not saturated[0]
    adm.step([0.0, 0.0, m * G], np.zeros(3), 0.01)
    assert adm.xdot[0] < 0.0 and not adm.clamp(lo, hi)[0]


def test_clamp_keeps_inward_velocity():
    adm = Admittance(AdmittanceCfg())
    adm.reset([0.5, 0.0, 0.0], [-0.1, 0.3, 0.0], m=5.0)
    mask = adm.clamp([-1.0, -1.0, -1.0], [0.2, 1.0, 1.0])
    np.testing.assert_array_equal(mask, [True, False, False])
    np.testing.assert_array_equal(adm.x, [0.2, 0.0, 0.0])
    np.testing.assert_array_equal(adm.xdot, [-0.1, 0.3, 0.0])


def rk4(f, s, t, h):
    k1 = f(t, s)
    k2 = f(t + h / 2, s + h / 2 * k1)
    k3 = f(t + h / 2, s + h / 2 * k2)
    k4 = f(t + h, s + h * k3)
    return s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def two_partners(m, gains, x_d_of_t, h=5e-3, t_end=30.0, s0=None):
    """Eq. (5): m ẍ = Σ F_i, each partner's F_i of eq. (1) with x_0,i of eq. (3) for m/2."""

    def forces(t, s):
        return [
            impedance_force(s[0], s[1], equilibrium_trajectory(*x_d_of_t(i, t), m / 2, k, b), k, b)
            for i, (k, b) in enumerate(gains)
        ]

    def f(t, s):
        return np.array([s[1], sum(forces(t, s)) / m])

    s = np.array(s0 if s0 is not None else [0.0, 0.0])
    t = 0.0
    for _ in range(int(round(t_end / h))):
        s = rk4(f, s, t, h)
        t += h
    return t, s, forces(t, s)


@pytest.mark.parametrize("V", [0.0, 0.2, -0.15])
def test_offset_desired_trajectories_give_the_cocontraction_force_of_eq8(V):
    # With ẋ_d,1 = ẋ_d,2 and x_d,1 - x_d,2 = d, the steady state of eq. (5) has ẍ = 0, ẋ = ẋ_d,
    # so k1 (x_d,1 - x) + k2 (x_d,2 - x) = 0: x = (k1 x_d,1 + k2 x_d,2)/(k1 + k2) (eq. (8)) and
    # F1 = -F2 = k1 k2 d / (k1 + k2), whatever the common velocity.
    m, d = 10.0, 0.1
    gains = [(40.0, 85.0), (100.0, 60.0)]
    (k1, _), (k2, _) = gains

    def x_d(i, t):
        return (V * t + (d if i == 0 else 0.0), V, 0.0)

    t, s, (F1, F2) = two_partners(m, gains, x_d)
    assert s[0] == pytest.approx((k1 * x_d(0, t)[0] + k2 * x_d(1, t)[0]) / (k1 + k2), abs=1e-9)
    assert s[1] == pytest.approx(V, abs=1e-9)
    assert F1 == pytest.approx(k1 * k2 * d / (k1 + k2), abs=1e-7)
    assert F2 == pytest.approx(-F1, abs=1e-7)


def test_equal_desired_trajectories_share_the_inertia_equally_eq7():
    # Eq. (7): x_d,1 = x_d,2 = x_d gives x = x_d and F1 = F2 = m ẍ_d / 2, whatever the gains.
    m, A, w = 10.0, 0.3, 1.5
    gains = [(40.0, 85.0), (250.0, 30.0)]

    def x_d(i, t):
        return (A * math.sin(w * t), A * w * math.cos(w * t), -A * w * w * math.sin(w * t))

    t, s, (F1, F2) = two_partners(m, gains, x_d, t_end=2.0, s0=[0.0, A * w])
    assert s[0] == pytest.approx(x_d(0, t)[0], abs=1e-9)
    assert F1 == pytest.approx(m * x_d(0, t)[2] / 2, abs=1e-6)
    assert F2 == pytest.approx(F1, abs=1e-6)
