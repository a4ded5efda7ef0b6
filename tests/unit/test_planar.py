"""The law and intention in the plane (control/planar.py, the cross planner of control/law.py)
against closed forms, as for the 1-DoF core.

Tolerances: the zero-order hold of eq. (2)'s discretisation is exact for a held input, so a
constant moment's closed-form response is met to rounding (1e-9); a ramp's x_0, fed once per tick,
leaves x a half tick behind x_d (V·dt/2); the partner's spring-damper hand of test_planners
(350 N/m, 60 N·s/m) seen through the beam's arm.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.config import AdmittanceCfg, ControllerCfg
from control.law import AdmittanceController
from control.planar import YawLaw, wrap_angle, yaw_follower_cfg, yaw_moment
from control.planners import FollowerPlanner, PassivePlanner, StandalonePlanner
from control.primitives import CvpSequence, Primitive
from protocol.vocabulary import FsmState

CFG = ControllerCfg()
ADM = CFG.admittance
M, G, DT = 2.0, 9.81, 0.005  # the robot's share of the 4 kg beam [kg], [m/s²], the control tick [s]
L = ADM.yaw_arm  # [m]
I_YAW = M * ADM.inertia_factor * L**2  # [kg·m²] the inertia the hands render at the arm


def test_yaw_moment_is_the_couple_of_the_two_hands_plus_their_torques():
    p_left, p_right = (0.35, 0.2, 0.85), (0.35, -0.2, 0.85)
    # Equal forward forces: no moment about the midpoint; opposite ones: a couple 2·0.2·f.
    same = yaw_moment((10, 0, 20, 0, 0, 0), (10, 0, 20, 0, 0, 0), p_left, p_right)
    couple = yaw_moment((-5, 0, 0, 0, 0, 0), (5, 0, 0, 0, 0, 0), p_left, p_right)
    assert same == pytest.approx(0.0, abs=1e-12)
    assert couple == pytest.approx(2 * 0.2 * 5, abs=1e-12)  # the right hand pushes forward: +z (left turn)
    # Sideways forces have no arm along y; the wrist torques about z add as they are.
    side = yaw_moment((0, 7, 0, 1, 2, 0.5), (0, 7, 0, 0, 0, 0.25), p_left, p_right)
    assert side == pytest.approx(0.75, abs=1e-12)


@given(yaw=st.floats(-math.pi, math.pi), f=st.floats(-50, 50), tz=st.floats(-5, 5))
def test_yaw_moment_does_not_depend_on_the_heading(yaw, f, tz):
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p_l, p_r = R @ [0.35, 0.2, 0.85], R @ [0.35, -0.2, 0.85]
    f_l, f_r = R @ [-f, 0, 0], R @ [f, 0, 0]
    M_z = yaw_moment((*f_l, 0, 0, tz), (*f_r, 0, 0, 0), p_l, p_r)
    assert M_z == pytest.approx(2 * 0.2 * f + tz, abs=1e-9)


def test_yaw_thresholds_are_the_followers_speeds_at_the_partners_hand():
    y = yaw_follower_cfg(CFG.follower, L)
    assert y.v_start == pytest.approx(CFG.follower.v_start / L)
    assert y.V_default == pytest.approx(CFG.follower.V_default / L)
    assert (y.T, y.v_filter_tau) == (CFG.follower.T, CFG.follower.v_filter_tau)  # times are kept


def test_default_yaw_gains_feel_at_the_handle_like_x():
    # a lateral force F at the arm L: moment F L, the hand's lateral motion L ψ
    assert ADM.k_yaw / L**2 == pytest.approx(ADM.k_xy, rel=0.01)
    assert ADM.b_yaw / L**2 == pytest.approx(ADM.b_xy, rel=0.01)


def test_passive_yaw_under_a_constant_moment_follows_the_first_order_closed_form():
    # ψ_0 = ψ: I ψ̈ = -b ψ̇ + M_h, so ψ̇(t) = M_h/b (1 - e^{-b t / I}). ψ_0 is the ψ of the tick's
    # start, held over it: within the tick the spring k(ψ_0 - ψ) pulls back by k·ψ̇·dt/2 on
    # average, a damping k·dt/2 added to b (relative error k·dt/(2b), 1.2e-3 at the defaults).
    law = YawLaw(ADM, PassivePlanner())
    law.reset(0.0)
    M_h = 12.0  # [N·m] the partner's moment: M_meas = -M_h
    b, k = ADM.b_yaw, ADM.k_yaw
    rel = k * DT / b
    for i in range(1, 401):
        out = law.step(-M_h, M, DT)
        t = i * DT
        assert out.v == pytest.approx(M_h / b * (1 - math.exp(-b * t / I_YAW)), rel=rel)
    assert out.x == pytest.approx(M_h / b * (t - I_YAW / b * (1 - math.exp(-b * t / I_YAW))), rel=rel)
    assert out.F == pytest.approx(-b * out.v, abs=1e-9)  # eq. (1) with ψ_0 = ψ: a pure damper


def test_held_yaw_is_the_static_compliance_of_eq1():
    # A plan that stays (V = 0) holds ψ_d: under a constant moment the grasp settles at M_h / k.
    law = YawLaw(ADM, StandalonePlanner(CvpSequence((Primitive("stay", 0.0, 1.0),)), CFG.primitive))
    law.reset(0.1)
    for _ in range(round(20.0 / DT)):  # 20 s: many times the slow pole b/k = 2.1 s
        out = law.step(-6.5, M, DT)
    assert out.x - 0.1 == pytest.approx(6.5 / ADM.k_yaw, rel=1e-3)
    assert out.F == pytest.approx(-6.5, rel=1e-3)  # the hands hold the partner's moment


def test_standalone_yaw_ramp_is_tracked_with_x0_from_eq3():
    # eq. (4): with ψ_0 from eq. (3) and no partner, ψ - ψ_d decays; at constant V it is left at the
    # zero-order hold's half tick, V·dt/2.
    V = 0.2  # [rad/s]
    seq = CvpSequence((Primitive("change", V, 1.0), Primitive("stay", V, 20.0)))
    law = YawLaw(ADM, StandalonePlanner(seq, CFG.primitive))
    law.reset(0.0)
    for _ in range(round(15.0 / DT)):
        out = law.step(0.0, M, DT)
    assert out.V == V and out.v == pytest.approx(V, rel=1e-3)
    assert abs(out.x - out.x_d) < V * DT
    assert out.x_0 - out.x_d == pytest.approx(ADM.b_yaw * V / ADM.k_yaw, rel=0.01)  # eq. (3): b V / k


def test_yaw_reach_is_anti_windup_and_saturates():
    law = YawLaw(ADM, PassivePlanner())
    law.reset(0.0)
    for _ in range(round(5.0 / DT)):
        out = law.step(-50.0, M, DT, reach=(-0.3, 0.3))
    assert out.x == pytest.approx(0.3) and out.v == 0.0 and out.saturated


def yaw_partner_run(sign: float, t_end: float = 6.0):
    """A partner whose hand, at the arm L, swings sideways at 0.15 m/s from t = 1 s: the moment
    L·F of a spring-damper hand (350 N/m, 60 N·s/m) on the beam's end."""
    law = YawLaw(ADM, FollowerPlanner(yaw_follower_cfg(CFG.follower, L), CFG.primitive))
    law.reset(0.0)
    p, psi, psi_dot, outs = 0.0, 0.0, 0.0, []
    for i in range(round(t_end / DT)):
        t = i * DT
        v_hand = sign * 0.15 if t > 1.0 else 0.0
        F = 350.0 * (p - L * psi) + 60.0 * (v_hand - L * psi_dot)
        out = law.step(-L * F, M, DT)
        psi, psi_dot = out.x, out.v
        p += v_hand * DT
        outs.append((t, out))
    return outs


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_yaw_fsm_starts_a_turn_with_the_partners_side(sign):
    outs = yaw_partner_run(sign)
    starts = [(t, e) for t, o in outs for e in o.events if e.cause == "start"]
    assert starts and 1.0 < starts[0][0] < 2.0  # seen within a second of the partner's swing
    assert math.copysign(1.0, starts[0][1].V) == sign
    t, last = outs[-1]
    # V sampled from the object: the hand's 0.15 m/s at L is 0.083 rad/s
    assert last.fsm is FsmState.V and last.V == pytest.approx(sign * 0.15 / L, rel=0.1)


def cross_controller(planner):
    c = AdmittanceController(CFG)
    c.reset(np.array([0.5, 0.0, 1.0]), axis=(1.0, 0.0, 0.0), m=M)
    c.set_cross_planner(planner)
    return c


def test_cross_axis_has_the_same_law_as_x():
    # A passive cross axis (x_0 = x): under a constant sideways force the hands move at F/b, less
    # the held x_0's spring within a tick (relative k·dt/(2b), as for yaw).
    c = cross_controller(PassivePlanner())
    F = 8.5
    for _ in range(round(3.0 / DT)):
        out = c.step(np.array([0.0, -F, M * G]), DT)
    assert out.cross is not None and out.cross.v == pytest.approx(F / ADM.b_xy, rel=ADM.k_xy * DT / ADM.b_xy)
    assert abs(out.v) < 1e-9  # x feels nothing


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_cross_fsm_detects_a_sideways_start_and_x_stays_still(sign):
    c = cross_controller(FollowerPlanner(CFG.follower, CFG.primitive))
    p, y, vy, events = 0.0, 0.0, 0.0, []
    for i in range(round(4.0 / DT)):
        v_hand = sign * 0.15 if i * DT > 1.0 else 0.0
        F = 350.0 * (p - y) + 60.0 * (v_hand - vy)  # the partner's hand sideways, on the beam
        out = c.step(np.array([0.0, -F, M * G]), DT)
        assert out.cross is not None
        y, vy = out.cross.x, out.cross.v
        p += v_hand * DT
        events += out.cross.events
        assert out.fsm is FsmState.ZERO
    assert events[0].cause == "start" and math.copysign(1.0, events[0].V) == sign
    assert out.cross.fsm is FsmState.V and out.cross.V == pytest.approx(sign * 0.15, rel=0.1)


def test_without_a_cross_planner_the_cross_position_is_held():
    c = AdmittanceController(CFG)
    c.reset(np.array([0.5, 0.0, 1.0]), axis=(1.0, 0.0, 0.0), m=M)
    for _ in range(round(20.0 / DT)):
        out = c.step(np.array([0.0, -4.0, M * G]), DT)
    assert out.cross is None
    assert out.x_world[1] == pytest.approx(4.0 / ADM.k_xy, rel=1e-3)  # the spring about the held y


def test_switching_the_cross_planner_keeps_its_x_d():
    c = cross_controller(FollowerPlanner(CFG.follower, CFG.primitive))
    for i in range(round(3.0 / DT)):
        out = c.step(np.array([0.0, -10.0 if i * DT > 0.5 else 0.0, M * G]), DT)
    assert out.cross is not None
    x_d = out.cross.x_d
    c.set_cross_planner(PassivePlanner())
    nxt = c.step(np.array([0.0, 0.0, M * G]), DT)
    # one tick of the plan's motion, no jump
    assert nxt.cross is not None
    assert abs(nxt.cross.x_d - x_d) <= 1.05 * max(abs(out.cross.v_d), abs(nxt.cross.v_d)) * DT + 1e-9


def test_wrap_angle():
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-0.1) == pytest.approx(-0.1)


@settings(max_examples=20, deadline=None)
@given(k=st.floats(10.0, 500.0), b=st.floats(10.0, 800.0), arm=st.floats(0.5, 3.0))
def test_yaw_law_is_stable_for_any_gains(k, b, arm):
    law = YawLaw(dataclasses.replace(AdmittanceCfg(), k_yaw=k, b_yaw=b, yaw_arm=arm),
                 StandalonePlanner(CvpSequence((Primitive("stay", 0.0, 1.0),)), CFG.primitive))
    law.reset(0.0)
    for _ in range(2000):
        out = law.step(-1.0, M, DT)
    assert math.isfinite(out.x) and abs(out.x) <= 1.0 / k * 1.5 + 1e-6
