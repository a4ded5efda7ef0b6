"""The leader's arm model (sim.leader) against its closed-form behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config import LeaderArmCfg
from sim.leader import LeaderArm

DT = 0.005  # [s] the control tick
WEIGHT = 40.0  # [N] a 4 kg beam


def make(**kw) -> LeaderArm:
    return LeaderArm(LeaderArmCfg(**kw), WEIGHT, [2.0, 0.0, 0.8])


def test_still_leader_carries_its_share_of_the_weight():
    arm = make()
    f = arm.compute_force([2.0, 0.0, 0.8], [0.0, 0.0, 0.0])
    assert f == pytest.approx([0.0, 0.0, 0.5 * WEIGHT])


def test_spring_damper_force_law():
    arm = make(stiffness=(300.0, 200.0, 100.0), damping=(30.0, 20.0, 10.0), max_force=1e9)
    f = arm.compute_force([1.9, 0.1, 0.8], [0.1, 0.0, -0.2])
    # K (p_hand - p_handle) + D (v_hand - v_handle) + share·W·z
    assert f == pytest.approx([300 * 0.1 - 30 * 0.1, 200 * -0.1, 10 * 0.2 + 0.5 * WEIGHT])


def test_force_is_bounded_in_norm_keeping_its_direction():
    arm = make(max_force=50.0)
    f = np.array(arm.compute_force([1.0, 0.0, 0.8], [0.0, 0.0, 0.0]))  # 1 m stretch: 350 N unclipped
    assert np.linalg.norm(f) == pytest.approx(50.0)
    unclipped = np.array([350.0, 0.0, 0.5 * WEIGHT])
    assert f / 50.0 == pytest.approx(unclipped / np.linalg.norm(unclipped))


def test_letting_go_applies_no_force():
    arm = make()
    arm.set_target([2.5, 0.0, 0.8], False, [2.0, 0.0, 0.8], [0.0, 0.0, 0.0])
    assert arm.compute_force([2.0, 0.0, 0.8], [0.3, 0.0, 0.0]) == [0.0, 0.0, 0.0]


def test_filter_is_critically_damped_step_response():
    """A step of the target: p(t) = p0 + s (1 - (1 + t/tau) e^(-t/tau)), no overshoot."""
    tau = 0.1
    arm = make(filter_tau=tau)
    arm.set_target([2.1, 0.0, 0.8], True, [2.0, 0.0, 0.8], [0.0, 0.0, 0.0])
    xs = []
    for _ in range(200):  # 1 s = 10 tau
        arm.step(DT)
        xs.append(arm.p_hand[0])
    t = DT * np.arange(1, 201)
    exact = 2.0 + 0.1 * (1.0 - (1.0 + t / tau) * np.exp(-t / tau))
    # semi-implicit Euler with w·dt = 0.05: error O(w·dt) of the 0.1 m step
    assert np.max(np.abs(np.array(xs) - exact)) < 0.05 * 0.1
    assert max(xs) <= 2.1 + 1e-9  # no overshoot
    assert xs[-1] == pytest.approx(2.1, abs=1e-4)


def test_20hz_target_steps_are_smoothed():
    """Browser-like 50 ms steps of a 0.2 m/s motion: the hand moves without the steps' jumps."""
    arm = make()
    vs = []
    for k in range(200):
        if k % 10 == 0:  # a new target every 50 ms
            arm.set_target([2.0 + 0.2 * k * DT, 0.0, 0.8], True, arm.p_hand, arm.v_hand)
        arm.step(DT)
        vs.append(arm.v_hand[0])
    late = np.array(vs[100:])
    # A raw 20 Hz staircase has 0.01 m jumps (infinite speed); smoothed, the speed stays near 0.2 m/s.
    assert late.max() < 0.2 * 1.6
    assert late.min() > 0.2 * 0.4


def test_no_target_stops_the_hand_where_it_is():
    tau = 0.1
    arm = make(filter_tau=tau)
    for _ in range(20):  # 0.1 s towards a target 1 m ahead: moving fast
        arm.set_target([3.0, 0.0, 0.8], True, arm.p_hand, arm.v_hand)
        arm.step(DT)
    p_stop, v_stop = arm.p_hand[0], arm.v_hand[0]
    assert v_stop > 1.0
    arm.set_target(None, True, arm.p_hand, arm.v_hand)
    assert not arm.active
    excursion = 0.0
    for _ in range(400):
        arm.set_target(None, True, arm.p_hand, arm.v_hand)  # repeated staleness does not creep
        arm.step(DT)
        excursion = max(excursion, arm.p_hand[0] - p_stop)
    # Braking from v with the critically damped filter: x(t) = v t e^(-t/tau), at most v·tau/e,
    # then back to where the hand was when the target went away.
    assert excursion < v_stop * tau / math.e * 1.05
    assert abs(arm.v_hand[0]) < 1e-3
    assert arm.p_hand[0] == pytest.approx(p_stop, abs=1e-3)


def test_regrip_takes_the_handle_where_it_is():
    arm = make()
    arm.set_target([2.0, 0.0, 0.8], False, [2.0, 0.0, 0.8], [0.0, 0.0, 0.0])
    arm.step(DT)
    handle, v_handle = [2.2, 0.05, 0.6], [0.1, 0.0, -0.1]
    arm.set_target(None, True, handle, v_handle)
    assert arm.compute_force(handle, v_handle) == pytest.approx([0.0, 0.0, 0.5 * WEIGHT])
