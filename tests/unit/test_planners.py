"""Planners and the controller core: one control law, four planners (Section III-C, IV, Fig. 7).

The partner is simulated as a spring-damper hand on a massless beam, so the force the robot
applies on the beam (what the wrist sensors send) is minus the partner's, and the robot's hands
render the robot's share m of the object (eq. (2)).
"""

import dataclasses
import math

import numpy as np
import pytest

from control.config import ControllerCfg, LeaderCfg, apply_updates
from control.law import AdmittanceController
from control.planners import (
    FollowerPlanner,
    LeaderPlanner,
    PassivePlanner,
    PlannerObs,
    StandalonePlanner,
)
from control.primitives import CvpSequence, Primitive, omega0_from_T

CFG = ControllerCfg()
K, B = CFG.admittance.k_xy, CFG.admittance.b_xy
M, G, DT = 5.0, 9.81, 0.01
X_START = np.array([0.5, 0.0, 1.0])
K_L, B_L = 350.0, 60.0  # partner hand [N/m, N·s/m], the feasibility prototype's leader
SEQ = CvpSequence((Primitive("change", 0.2, 1.0), Primitive("stay", 0.2, 3.0), Primitive("change", 0.0, 1.0)))


def controller(planner, axis=(1.0, 0.0, 0.0), cfg=CFG):
    c = AdmittanceController(cfg, planner)
    c.reset(X_START, axis=axis, m=M)
    return c


def beam(F_partner_axis=0.0, axis=(1.0, 0.0, 0.0)):
    """F_meas_world: robot-on-beam = -(partner-on-beam) along the axis, plus the held weight."""
    return -F_partner_axis * np.asarray(axis) + np.array([0.0, 0.0, M * G])


class Partner:
    """Spring-damper hand tracking p(t) with velocity profile v_p(t) (piecewise linear on ticks)."""

    def __init__(self, v_of_t, p0=X_START[0], k=K_L, b=B_L):
        self.v_of_t, self.p, self.k, self.b, self.t = v_of_t, p0, k, b, 0.0

    def force(self, x, v):
        return self.k * (self.p - x) + self.b * (self.v_of_t(self.t) - v)

    def advance(self):
        v0 = self.v_of_t(self.t)
        self.t += DT
        self.p += (v0 + self.v_of_t(self.t)) / 2 * DT


def trapezoid(t0, V, t_ramp, t_hold):
    knots = [(0.0, 0.0), (t0, 0.0), (t0 + t_ramp, V), (t0 + t_ramp + t_hold, V), (t0 + 2 * t_ramp + t_hold, 0.0)]
    ts, vs = np.array(knots, dtype=float).T
    return lambda t: float(np.interp(t, ts, vs))


def run_with_partner(c, partner, t_end):
    """Telemetry rows of c driven by partner; the partner's force uses the previous tick's state."""
    rows, x, v = [], X_START[0], 0.0
    for _ in range(round(t_end / DT)):
        F_p = partner.force(x, v)
        tel = c.step(beam(F_p), DT)
        partner.advance()
        x, v = tel.x, tel.v
        rows.append((tel, F_p))
    return rows


def test_standalone_tracks_the_sequence_with_eq4():
    # Eq. (3) includes m ẍ_d, so x - x_d obeys eq. (4) from e = 0: x = x_d up to the half-tick
    # lag of the zero-order-held x_0, |x - x_d| ≤ max |v_d| dt.
    planner = StandalonePlanner(SEQ, CFG.primitive)
    c = controller(planner)
    rows = [c.step(beam(), DT) for _ in range(1000)]
    err = np.array([r.x - r.x_d for r in rows])
    v_d = np.array([r.v_d for r in rows])
    assert np.all(np.abs(err) <= np.max(np.abs(v_d)) * DT)
    assert planner.done
    X_end = X_START[0] + 0.2 * 1.0 + 0.2 * 3.0  # ∫ V: V is the target from each primitive's start
    assert rows[-1].X == pytest.approx(X_end, abs=1e-9)
    assert rows[-1].x_d == pytest.approx(X_end, abs=1e-6)  # the lag of eq. (9) is given back
    assert rows[-1].x == pytest.approx(X_end, abs=1e-6)
    # At constant velocity x_0 leads x_d by b V / k (the paper's "about 0.3 m", V-B).
    mid = rows[350]
    assert mid.x_0 - mid.x_d == pytest.approx(B * 0.2 / K, rel=1e-3)
    np.testing.assert_allclose(mid.x_world[1:], X_START[1:], atol=1e-12)


def test_standalone_along_an_oblique_axis_holds_the_cross_axis_position():
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    c = controller(StandalonePlanner(SEQ, CFG.primitive), axis=(2.0, 2.0, 0.0))
    for _ in range(1000):
        tel = c.step(np.array([0.0, 0.0, M * G]), DT)
    np.testing.assert_allclose(tel.x_world - X_START, 0.8 * axis, atol=1e-6)


def test_passive_is_pure_damping():
    # Fig. 7: F = -b ẋ. Under a constant partner pull f the hands reach the damper's speed f/b; the
    # spring of the held x_0 = x_n acts over each tick with k·v·dt/2 on average, hence rtol k dt/b.
    f = 10.0
    c = controller(PassivePlanner())
    for _ in range(500):
        tel = c.step(beam(f), DT)
        assert tel.F == pytest.approx(-B * tel.v, abs=1e-12)
        assert tel.F_passive == pytest.approx(-B * tel.v, abs=1e-12)
        assert tel.x_0 == tel.x
    assert tel.v == pytest.approx(f / B, rel=K * DT / B)


def test_follower_with_a_leader_starts_moves_and_stops():
    leader = Partner(trapezoid(1.0, 0.2, 1.0, 7.0))
    c = controller(FollowerPlanner(CFG.follower, CFG.primitive))
    rows = run_with_partner(c, leader, 16.0)
    causes = [e.cause for tel, _ in rows for e in tel.events]
    assert causes == ["start", "sampled", "brake", "timeout"]
    tel, F_p = rows[round(8.5 / DT)]  # leader at constant 0.2 m/s since 2 s
    assert tel.fsm == "V" and tel.V == pytest.approx(0.2, rel=0.02)
    # Steady state at a common velocity: the robot's damping is compensated by eq. (3), and the
    # force left is the co-contraction of eq. (8) between x_d and the leader's hand, with
    # k1 = k, k2 = K_L: F = k K_L (x_d - p) / (k + K_L), up to the half-tick lag k V dt / 2.
    assert tel.F == pytest.approx(K * K_L * (tel.x_d - leader_p(rows, 8.5)) / (K + K_L), abs=K * 0.2 * DT)
    assert -F_p == pytest.approx(tel.F, abs=K * 0.2 * DT)
    # The leader pays much less than the passive damper's b·V (Fig. 7's gray curve).
    assert abs(F_p) < 0.25 * B * 0.2
    tel_end, _ = rows[-1]
    assert tel_end.fsm == "0" and abs(tel_end.v_d) < 1e-3


def leader_p(rows, t):
    """The leader hand's position at t, recovered from the logged force (p = x + (F + b(v - v_p))/k)."""
    tel, F_p = rows[round(t / DT)]
    prev, _ = rows[round(t / DT) - 1]
    return prev.x + (F_p + B_L * (prev.v - 0.2)) / K_L


def test_passive_follower_pays_b_V():
    leader = Partner(trapezoid(1.0, 0.2, 1.0, 7.0))
    rows = run_with_partner(controller(PassivePlanner()), leader, 9.0)
    _, F_p = rows[-1]
    assert F_p == pytest.approx(B * 0.2, rel=K * DT / B + 1e-3)


LONG_SEQ = CvpSequence((Primitive("change", 0.2, 1.0), Primitive("stay", 0.2, 6.0), Primitive("change", 0.0, 1.0)))
X_LONG = 0.2 * 1.0 + 0.2 * 6.0  # ∫ V of LONG_SEQ [m]


def test_leader_pauses_while_the_partner_pulls_back_hard_and_resumes():
    # The partner pulls the beam backward by 40 N > F_stop from 2 s to 8 s: the robot, holding
    # the beam, pushes it forward by about 40 N, so alpha = 0 and the sequence pauses.
    lead = LeaderPlanner(LONG_SEQ, CFG.primitive, CFG.leader)
    c = controller(lead)
    rows = []
    for i in range(round(20.0 / DT)):
        t = (i + 1) * DT
        tel = c.step(beam(-40.0 if 2.0 <= t < 8.0 else 0.0), DT)
        rows.append((tel, lead.alpha, lead.clock.tau))
    paused = rows[round(4.0 / DT) : round(8.0 / DT) - 1]
    assert all(alpha == 0.0 for _, alpha, _ in paused)
    assert paused[-1][2] == paused[0][2]  # the sequence clock stands still
    assert abs(paused[-1][0].v_d) < 1e-3  # v_d decays to 0 within T of the pause (eq. (9))
    assert max(tel.V for tel, _, _ in rows if 9.5 <= tel.t < 10.0) == 0.2  # resumed
    # ∫ alpha V_seq dt = ∫ V_seq dτ: the primitives trajectory ends where an unhindered one would,
    # up to one tick per primitive boundary.
    assert lead.done
    assert rows[-1][0].X == pytest.approx(X_START[0] + X_LONG, abs=len(LONG_SEQ.primitives) * 0.2 * DT)


def test_leader_against_a_partner_holding_still_keeps_the_force_near_F_stop():
    # A partner holding the beam at its start (a stiff spring): the robot's force grows through
    # the series stiffness k K_L/(k + K_L) as x_d advances, and the leader slows down before
    # F_stop. After the target drops, the critically damped x_d still advances at most V·2/ω0,
    # which bounds the overshoot past F_stop.
    lead = LeaderPlanner(LONG_SEQ, CFG.primitive, CFG.leader)
    rows = run_with_partner(controller(lead), Partner(lambda t: 0.0), 10.0)
    overshoot = K * K_L / (K + K_L) * 0.2 * 2 / omega0_from_T(1.0, 0.99)
    assert max(tel.F for tel, _ in rows) <= CFG.leader.F_stop + overshoot
    assert max(tel.F for tel, _ in rows) > CFG.leader.F_resist
    assert rows[-1][0].V < 0.2 * 0.25 and not lead.done


def test_leader_without_resistance_is_the_standalone_planner():
    a = controller(LeaderPlanner(SEQ, CFG.primitive, CFG.leader))
    b = controller(StandalonePlanner(SEQ, CFG.primitive))
    for _ in range(700):
        ta, tb = a.step(beam(), DT), b.step(beam(), DT)
        assert (ta.x, ta.x_d, ta.x_0, ta.V) == (tb.x, tb.x_d, tb.x_0, tb.V)


def test_leader_scales_its_speed_between_the_thresholds():
    cfg = LeaderCfg(F_resist=10.0, F_stop=30.0)
    lead = LeaderPlanner(CvpSequence((Primitive("stay", -0.2, 10.0),)), CFG.primitive, cfg)
    lead.reset(0.0)
    # Moving toward -x, the robot pushing the beam toward -x by 20 N is resisted: alpha = 0.5.
    out = lead.step(PlannerObs(x=0.0, v=0.0, F=-20.0), DT)
    assert lead.alpha == pytest.approx(0.5) and out.V == pytest.approx(-0.1)
    lead.step(PlannerObs(x=0.0, v=0.0, F=+20.0), DT)  # pulling back is not resisting
    assert lead.alpha == 1.0


def test_switching_planners_never_makes_x_d_jump():
    # Follower with a leader, then passive, standalone, leader and follower again, mid-motion.
    leader = Partner(trapezoid(0.5, 0.2, 1.0, 12.0))
    c = controller(FollowerPlanner(CFG.follower, CFG.primitive))
    switches = {
        300: PassivePlanner(),
        500: StandalonePlanner(SEQ, CFG.primitive),
        700: LeaderPlanner(SEQ, CFG.primitive, CFG.leader),
        900: FollowerPlanner(CFG.follower, CFG.primitive),
    }
    x, v, prev = X_START[0], 0.0, None
    for i in range(1200):
        if i in switches:
            c.set_planner(switches[i])
        tel = c.step(beam(leader.force(x, v)), DT)
        leader.advance()
        if prev is not None:
            # |Δx_d| ≤ the larger |v_d| of the two ticks times dt, plus the curvature of one tick
            # (|a_d| ≤ 2.44 V/T for eq. (9), and the hands' accelerations for the passive x_d).
            bound = max(abs(prev.v_d), abs(tel.v_d)) * DT + 5.0 * DT**2
            assert abs(tel.x_d - prev.x_d) <= bound, (i, tel.planner)
        x, v, prev = tel.x, tel.v, tel
    assert tel.planner == "follower"


def test_mass_is_estimated_at_start_with_the_hands_still():
    cfg = apply_updates(CFG, {"admittance.mass_samples": 20})
    c = AdmittanceController(cfg, StandalonePlanner(SEQ, cfg.primitive))
    c.reset(X_START)
    for i in range(20):
        tel = c.step(np.array([3.0, 0.0, 6.0 * G]), DT)
        assert tel.estimating == (i < 19) and tel.x == X_START[0] and tel.x_d == X_START[0]
    assert tel.m == pytest.approx(6.0)
    tel = c.step(np.array([0.0, 0.0, 6.0 * G]), DT)
    assert tel.V == 0.2 and tel.x_d > X_START[0]  # the plan starts once m is known


def test_reach_limit_is_anti_windup_and_keeps_the_fsm_from_braking():
    # A leader walking away at 0.2 m/s from a robot that does not walk: the hands stop at the
    # 0.19 m reach limit; v reads 0 there, which without the saturation flag would be a stop.
    reach = (X_START - np.array([0.25, 1.0, 1.0]), X_START + np.array([0.19, 1.0, 1.0]))
    leader = Partner(trapezoid(0.5, 0.2, 1.0, 20.0))
    c = controller(FollowerPlanner(CFG.follower, CFG.primitive))
    x, v, saturated_ticks = X_START[0], 0.0, 0
    for _ in range(800):
        tel = c.step(beam(leader.force(x, v)), DT, reach=reach)
        leader.advance()
        x, v = tel.x, tel.v
        saturated_ticks += tel.saturated
        assert tel.x <= reach[1][0]
        assert not any(e.cause == "brake" for e in tel.events)
    assert saturated_ticks > 300
    assert tel.saturated and tel.v == 0.0 and tel.fsm == "V"


def test_set_cfg_changes_gains_without_a_reset():
    c = controller(StandalonePlanner(CvpSequence((Primitive("stay", 0.0, 1.0),)), CFG.primitive))
    new = apply_updates(CFG, {"admittance.k_xy": 80.0})
    c.set_cfg(new)
    for _ in range(4000):
        tel = c.step(beam(8.0), DT)
    assert tel.x - X_START[0] == pytest.approx(8.0 / 80.0, abs=1e-6)


@pytest.mark.parametrize("brake_tau", [0.0, 0.25])
def test_brake_tau_brings_the_braking_plan_to_rest_on_the_object(brake_tau):
    # The brake is seen once the object has slowed; eq. (9) from v_d = V then runs on by
    # 2V/ω0 ≈ 0.3·V·T past a leader who already stands. Easing the rest point onto x (brake_tau)
    # leaves a small part of that, and x_d moves no faster than the plan did.
    V, T = 0.2, CFG.follower.T
    cfg = dataclasses.replace(CFG, follower=dataclasses.replace(CFG.follower, brake_tau=brake_tau))
    c = controller(FollowerPlanner(cfg.follower, cfg.primitive), cfg=cfg)
    rows = run_with_partner(c, Partner(trapezoid(1.0, V, 1.0, 7.0)), 16.0)
    assert [e.cause for tel, _ in rows for e in tel.events] == ["start", "sampled", "brake", "timeout"]
    run_on = 2 * V / omega0_from_T(T, cfg.primitive.settle_fraction)  # [m]
    end, _ = rows[-1]
    if brake_tau > 0.0:
        assert abs(end.x_d - end.x) < 0.25 * run_on
    else:
        assert abs(end.x_d - end.x) > 0.5 * run_on
    steps = np.abs(np.diff([tel.x_d for tel, _ in rows]))
    assert steps.max() <= 1.05 * V * DT


def follower_in_V(step_f0, ripple, cfg):
    """A FollowerPlanner fed v = 0.15 m/s for 3 s (start, TV, V), then 0.15 + ripple(t) for 3 s;
    the FSM states it went through after the ripple began."""
    p = FollowerPlanner(cfg.follower, cfg.primitive, step_f0)
    p.reset(0.0)
    x, states, dt = 0.0, [], 0.005
    for i in range(round(6.0 / dt)):
        t = (i + 1) * dt
        v = 0.15 + (ripple(t) if t > 3.0 else 0.0)
        x += v * dt
        out = p.step(PlannerObs(x=x, v=v, F=0.0), dt)
        if t > 3.0:
            states.append(out.fsm_state.value)
    return states


def test_the_notch_at_the_step_frequency_keeps_a_steps_shake_from_braking_a_slow_walk():
    # A shake of ±0.12 m/s at the step frequency (2 Hz) low-passed over 0.1 s still dips v below
    # 0.65 x 0.15 m/s: without the notch the FSM takes it for a stop, with it it stays in V.
    f = dataclasses.replace(CFG.follower, V_default=0.15, V_max=0.4, v_filter_tau=0.1, v_brake=0.2,
                            brake_fraction=0.65, brisk_pace=0.3, v_notch_q=2.0)
    cfg = dataclasses.replace(CFG, follower=f)
    shake = lambda t: 0.12 * math.sin(2.0 * math.pi * 2.0 * t)  # noqa: E731
    assert "T0" in follower_in_V(None, shake, cfg)
    assert set(follower_in_V(2.0, shake, cfg)) == {"V"}
    # Q 0 is no notch
    off = dataclasses.replace(cfg, follower=dataclasses.replace(f, v_notch_q=0.0))
    assert "T0" in follower_in_V(2.0, shake, off)
