"""The safety latch (control/safety.py) in closed cases: which cause engages when, what a release
clears, and the stop planner's pure damper.

Times are counted in ticks of dt = 5 ms (the control period): a condition held for n ticks has
held n·dt, and "more than t_limit" is the first tick past 0.2 s / 5 ms = 40 ticks.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cfg import CfgError
from control.carry import CarryCfg, apply_updates, params
from control.planners import PlannerObs
from control.safety import SafetyCfg, SafetyInput, SafetyLatch, StopPlanner, partner_force
from protocol.vocabulary import StopCause

DT = 0.005  # [s]
CALM = SafetyInput(fallen=False, F_partner=20.0, v_beam=0.2)


def held(latch: SafetyLatch, inp: SafetyInput, ticks: int):
    out = [latch.step(inp, DT) for _ in range(ticks)]
    return out[-1], [o.trips for o in out if o.trips]


def test_defaults_are_the_documented_limits():
    cfg = SafetyCfg()
    assert (cfg.F_limit, cfg.t_limit, cfg.v_beam_limit) == (140.0, 0.2, 1.6)


def test_the_operator_stop_engages_at_once_and_a_release_clears_it():
    latch = SafetyLatch(SafetyCfg())
    assert not latch.step(CALM, DT).engaged
    stop = latch.engage()
    assert stop.engaged and stop.causes == (StopCause.OPERATOR,)
    assert latch.step(CALM, DT).causes == (StopCause.OPERATOR,)  # latched: calm ticks keep it
    assert latch.engage().causes == (StopCause.OPERATOR,)  # engaging twice latches one cause
    assert not latch.release().engaged
    assert not latch.step(CALM, DT).engaged


def test_a_force_above_the_limit_trips_only_once_held_longer_than_t_limit():
    latch = SafetyLatch(SafetyCfg())
    pull = SafetyInput(fallen=False, F_partner=150.0, v_beam=0.2)
    n = round(0.2 / DT)
    stop, trips = held(latch, pull, n)  # held exactly t_limit: not more
    assert not stop.engaged and not trips
    stop = latch.step(pull, DT)
    assert stop.engaged and stop.causes == (StopCause.FORCE,)
    assert [t.cause for t in stop.trips] == [StopCause.FORCE]
    assert "150 N" in stop.trips[0].reason and "140 N" in stop.trips[0].reason and "0.2 s" in stop.trips[0].reason
    stop, trips = held(latch, pull, 10)
    assert stop.causes == (StopCause.FORCE,) and not trips  # a latched cause is reported once


def test_a_force_that_dips_under_the_limit_starts_its_time_again():
    latch = SafetyLatch(SafetyCfg())
    pull = SafetyInput(fallen=False, F_partner=150.0, v_beam=0.2)
    n = round(0.2 / DT)
    for _ in range(3):
        held(latch, pull, n - 1)
        latch.step(CALM, DT)
    assert not latch.state.engaged
    assert not held(latch, SafetyInput(False, 140.0, 0.2), 3 * n)[0].engaged  # at the limit is not above it


def test_a_fall_trips_at_once_and_a_release_keeps_it_while_the_robot_is_down():
    latch = SafetyLatch(SafetyCfg())
    down = SafetyInput(fallen=True, F_partner=0.0, v_beam=0.0)
    stop = latch.step(down, DT)
    assert stop.causes == (StopCause.FALLEN,) and stop.trips[0].cause is StopCause.FALLEN
    latch.engage()
    stop = latch.release()
    assert stop.engaged and stop.causes == (StopCause.FALLEN,)  # the operator's goes, the fall stays
    latch.step(CALM, DT)  # back on its feet
    assert not latch.release().engaged


def test_the_beam_speed_trips_like_the_force_and_causes_keep_their_order():
    latch = SafetyLatch(SafetyCfg())
    latch.engage()
    fast = SafetyInput(fallen=False, F_partner=0.0, v_beam=2.0)
    stop, trips = held(latch, fast, round(0.2 / DT) + 1)
    assert stop.causes == (StopCause.OPERATOR, StopCause.BEAM_SPEED)
    assert [t.cause for group in trips for t in group] == [StopCause.BEAM_SPEED]
    assert latch.release().causes == (StopCause.BEAM_SPEED,)  # still too fast


def test_settings_are_checked_and_reach_the_latch_by_name():
    with pytest.raises(CfgError, match="F_limit"):
        SafetyCfg(F_limit=-1.0)
    cfg = apply_updates(CarryCfg(), {"F_limit": "60", "safety.t_limit": 0.5})
    assert (cfg.safety.F_limit, cfg.safety.t_limit) == (60.0, 0.5)
    assert {"F_limit", "t_limit", "v_beam_limit"} <= set(params(cfg))
    with pytest.raises(ValueError, match="v_beam_limit"):
        apply_updates(CarryCfg(), {"v_beam_limit": "fast"})


def test_partner_force_is_what_the_wrists_carry_beyond_the_robots_share_of_the_weight():
    assert partner_force((0.0, 0.0, 5.0 * 9.81), 5.0, 9.81) == pytest.approx(0.0)
    assert partner_force((30.0, -40.0, 5.0 * 9.81), 5.0, 9.81) == pytest.approx(50.0)
    assert partner_force((30.0, 0.0, 0.0), 5.0, 9.81) == pytest.approx(math.hypot(30.0, 49.05))
    assert partner_force((300.0, 0.0, 0.0), None, 9.81) == 0.0  # m still being estimated


def test_the_stop_planner_is_a_pure_damper_from_where_the_hands_are():
    p = StopPlanner()
    p.reset(0.3, 0.2, 1.0)
    out = p.step(PlannerObs(x=1.2, v=0.15, F=-10.0), DT)
    assert out.x_0 == 1.2 and out.x_d == 1.2  # eq. (1) with x_0 = x: F = -b·v
    assert out.V == 0.0 and out.v_d == 0.0 and out.a_d == 0.0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.sampled_from([0.0, 100.0, 141.0, 500.0]), st.sampled_from([0.0, 2.0]),
                          st.sampled_from(["tick", "engage", "release"])), max_size=150))
def test_the_latch_trips_only_on_held_conditions_and_never_releases_a_present_one(steps):
    cfg = SafetyCfg()
    latch, n = SafetyLatch(cfg), round(cfg.t_limit / DT)
    seen: list[SafetyInput] = []
    for fallen, F, v, action in steps:
        if action == "engage":
            assert StopCause.OPERATOR in latch.engage().causes
            continue
        if action == "release":  # what stays: the latched causes whose condition holds at the last tick
            before, last = set(latch.state.causes), seen[-1] if seen else SafetyInput(False, 0.0, 0.0)
            present = {cause for cause, holds in ((StopCause.FALLEN, last.fallen),
                                                  (StopCause.FORCE, last.F_partner > cfg.F_limit),
                                                  (StopCause.BEAM_SPEED, last.v_beam > cfg.v_beam_limit)) if holds}
            assert set(latch.release().causes) == before & present
            continue
        inp = SafetyInput(fallen, F, v)
        seen.append(inp)
        stop = latch.step(inp, DT)
        assert stop.engaged == bool(stop.causes) and len(set(stop.causes)) == len(stop.causes)
        for trip in stop.trips:
            if trip.cause is StopCause.FORCE:
                assert len(seen) > n and all(s.F_partner > cfg.F_limit for s in seen[-n - 1:])
            if trip.cause is StopCause.BEAM_SPEED:
                assert len(seen) > n and all(s.v_beam > cfg.v_beam_limit for s in seen[-n - 1:])
            if trip.cause is StopCause.FALLEN:
                assert fallen
