"""The follower FSM of Section IV-B on synthetic object-velocity traces, for both signs of motion."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.config import FollowerCfg
from control.fsm import FollowerFsm, FsmState

CFG = FollowerCfg()  # T = 1 s, V_default = 0.2, v_start = 0.05, v_brake = 0.06, brake_fraction = 0.5
DT = 0.01


def ramp(*knots):
    """Piecewise-linear v(t) through (t, v) knots, constant outside."""
    ts, vs = np.array(knots, dtype=float).T
    return lambda t: float(np.interp(t, ts, vs))


def simulate(v_of_t, t_end, sign=1.0, saturated=lambda t: False, cfg=CFG, hold=lambda t: False):
    fsm = FollowerFsm(cfg)
    states, Vs, events = [], [], []
    for i in range(round(t_end / DT)):
        t = (i + 1) * DT
        out = fsm.step(sign * v_of_t(t), DT, saturated(t), hold(t))
        states.append(out.state)
        Vs.append(out.V)
        events.extend(out.events)
    return states, np.array(Vs), events


def first_time(v_of_t, pred, t_end=20.0):
    """First sample time t = k·DT with pred(v(t))."""
    for i in range(round(t_end / DT)):
        t = (i + 1) * DT
        if pred(v_of_t(t)):
            return t
    raise AssertionError("never")


# Start at 0.5 s: up to 0.2 m/s in 1 s, then steady.
START = ((0.0, 0.0), (0.5, 0.0), (1.5, 0.2))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_start_accelerate_then_sample_V(sign):
    v = ramp(*START)
    _, _, events = simulate(v, 5.0, sign)
    t_start = first_time(v, lambda u: u > CFG.v_start)
    assert [(e.src, e.dst, e.cause) for e in events] == [
        (FsmState.ZERO, FsmState.TV, "start"),
        (FsmState.TV, FsmState.V, "sampled"),
    ]
    assert events[0].t == pytest.approx(t_start)
    assert events[0].V == sign * CFG.V_default
    assert events[1].t == pytest.approx(t_start + CFG.T)
    assert events[1].V == pytest.approx(sign * v(t_start + CFG.T))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_V_is_resampled_every_T(sign):
    # Leader speeding up slowly from 0.2 to 0.3 m/s: V follows, one sample per T.
    v = ramp(*START, (4.0, 0.2), (8.0, 0.3))
    fsm = FollowerFsm(CFG)
    samples = []
    for i in range(round(12.0 / DT)):
        t = (i + 1) * DT
        before = fsm.V
        out = fsm.step(sign * v(t), DT)
        if out.state is FsmState.V and not out.events and out.V != before:
            samples.append((t, out.V))
    assert fsm.state is FsmState.V
    t_sampled = first_time(v, lambda u: u > CFG.v_start) + CFG.T
    # V changes only once v does (from 4 s on), and only at whole multiples of T after TV → V.
    assert len(samples) >= 4 and samples[0][0] > 4.0
    for t, V in samples:
        periods = (t - t_sampled) / CFG.T
        assert periods == pytest.approx(round(periods), abs=1e-6)
        assert V == pytest.approx(sign * v(t))
    assert samples[-1][1] == pytest.approx(sign * 0.3)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_slow_down_that_is_not_a_stop_does_not_brake(sign):
    # From 0.2 down to 0.1 m/s in 0.3 s: u never goes below min(v_brake, 0.5 V) = 0.06.
    v = ramp(*START, (4.0, 0.2), (4.3, 0.1))
    states, Vs, events = simulate(v, 10.0, sign)
    assert FsmState.T0 not in states
    assert states[-1] is FsmState.V
    assert Vs[-1] == pytest.approx(sign * 0.1)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_stop_brakes_as_soon_as_detected_then_returns_to_0_after_T(sign):
    v = ramp(*START, (4.0, 0.2), (4.5, 0.0))
    states, Vs, events = simulate(v, 8.0, sign)
    brake, timeout = events[2], events[3]
    t_brake = first_time(lambda t: v(t) if t > 4.0 else 1.0, lambda u: u < min(CFG.v_brake, 0.5 * 0.2))
    assert (brake.dst, brake.cause, brake.V) == (FsmState.T0, "brake", 0.0)
    assert brake.t == pytest.approx(t_brake)
    assert (timeout.src, timeout.dst) == (FsmState.T0, FsmState.ZERO)
    assert timeout.t == pytest.approx(t_brake + CFG.T)
    assert len(events) == 4 and states[-1] is FsmState.ZERO and Vs[-1] == 0.0


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_braking_during_TV_interrupts_the_primitive(sign):
    # A start that the leader aborts: up to 0.12 m/s, then back to rest within T.
    v = ramp((0.0, 0.0), (0.5, 0.0), (0.9, 0.12), (1.2, 0.0))
    _, _, events = simulate(v, 4.0, sign)
    start, brake = events[0], events[1]
    assert (start.dst, brake.src, brake.dst) == (FsmState.TV, FsmState.TV, FsmState.T0)
    # The peak speed in TV was 0.12, so braking is u < min(0.06, 0.5 × 0.12) = 0.06.
    t_brake = first_time(lambda t: v(t) if t > 0.9 else 1.0, lambda u: u < 0.06)
    assert brake.t == pytest.approx(t_brake)
    assert brake.t < start.t + CFG.T


def test_reversal_brakes_then_starts_the_other_way():
    # +0.2 m/s, then reversed to -0.2 m/s in 0.6 s and kept: T0 ends as soon as the object moves
    # back faster than v_reverse (a primitive is interrupted by an event, IV-B), not after T.
    v = ramp(*START, (4.0, 0.2), (4.6, -0.2))
    _, Vs, events = simulate(v, 10.0)
    assert [(e.dst, e.cause) for e in events] == [
        (FsmState.TV, "start"),
        (FsmState.V, "sampled"),
        (FsmState.T0, "brake"),
        (FsmState.ZERO, "reversal"),
        (FsmState.TV, "start"),
        (FsmState.V, "sampled"),
    ]
    assert events[3].t == pytest.approx(first_time(v, lambda u: u < -CFG.v_reverse))
    assert events[4].V == -CFG.V_default
    assert events[4].t == pytest.approx(events[3].t + DT)  # |v| is already above v_start
    assert Vs[-1] == pytest.approx(-0.2)


def test_saturated_hands_neither_brake_nor_sample():
    # In state V at 0.2 m/s the hands hit their reach limit from 4 s to 6 s and read v = 0.
    def v(t):
        return 0.0 if 4.0 <= t < 6.0 else ramp(*START)(t)

    def sat(t):
        return 4.0 <= t < 6.0

    states, Vs, events = simulate(v, 8.0, saturated=sat)
    assert FsmState.T0 not in states
    during = [V for i, V in enumerate(Vs) if 4.0 <= (i + 1) * DT < 6.0]
    assert np.all(np.array(during) == during[0]) and during[0] == pytest.approx(0.2)
    # Without the flag the same trace brakes.
    states, _, _ = simulate(v, 8.0)
    assert FsmState.T0 in states


def test_a_partner_pulling_saturated_hands_starts_the_motion():
    # saturated, v is the unclamped hands' velocity F_h/b: a pull beyond b·v_start is a start
    states, Vs, _ = simulate(lambda t: -0.3, 0.5, saturated=lambda t: True)
    assert states[-1] is FsmState.TV and Vs[-1] == -CFG.V_default


def test_no_start_on_hold_steps():
    states, _, _ = simulate(lambda t: 0.3, 1.5, hold=lambda t: t < 1.0)
    assert states[round(1.0 / DT) - 2] is FsmState.ZERO
    assert states[-1] is FsmState.TV


def test_sampled_V_is_capped_at_V_max():
    cfg = dataclasses.replace(CFG, V_max=0.25)
    _, Vs, _ = simulate(ramp(*START, (2.0, 0.4)), 6.0, cfg=cfg)
    assert Vs.max() == 0.25


@settings(deadline=None, max_examples=40)
@given(u_final=st.floats(0.0, 0.2))
def test_a_quick_drop_brakes_exactly_when_below_the_absolute_threshold(u_final):
    # With V = 0.2 the relative threshold 0.5 × 0.2 = 0.1 exceeds v_brake, so the absolute one rules.
    v = ramp(*START, (4.0, 0.2), (4.2, u_final))
    states, _, _ = simulate(v, 6.0)
    assert (FsmState.T0 in states) == (u_final < CFG.v_brake)


@settings(deadline=None, max_examples=30)
@given(levels=st.lists(st.floats(-0.4, 0.4), min_size=2, max_size=8), hold=st.floats(0.3, 2.0))
def test_negative_motion_mirrors_positive_motion(levels, hold):
    knots = [(i * hold, lv) for i, lv in enumerate(levels)]
    v = ramp(*knots)
    t_end = hold * len(levels) + 2.0
    s_pos, V_pos, e_pos = simulate(v, t_end, 1.0)
    s_neg, V_neg, e_neg = simulate(v, t_end, -1.0)
    assert s_pos == s_neg
    np.testing.assert_array_equal(V_neg, -V_pos)
    assert [(e.t, e.dst) for e in e_pos] == [(e.t, e.dst) for e in e_neg]


def simulate_two_views(v_of_t, v_slow_of_t, t_end, cfg):
    """Like `simulate`, with a separate slower view of v (`FollowerFsm.step`'s v_slow)."""
    fsm = FollowerFsm(cfg)
    events = []
    for i in range(round(t_end / DT)):
        t = (i + 1) * DT
        events.extend(fsm.step(v_of_t(t), DT, v_slow=v_slow_of_t(t)).events)
    return events


SETTLE = dataclasses.replace(CFG, settle_time=2.0)
# +0.2 m/s, a stop to rest at 4.5 s (T0 times out at about 5.4 s), then the body's own shake:
# 0.08 m/s on v, 0.03 m/s on the slower view, from 5.6 s to 6.4 s.
STOP = ramp(*START, (4.0, 0.2), (4.5, 0.0))


def shaken(t):
    return STOP(t) + (0.08 if 5.6 <= t < 6.4 else 0.0)


def shaken_slow(t):
    return STOP(t) + (0.03 if 5.6 <= t < 6.4 else 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_after_a_stop_a_start_is_tested_on_the_slow_view_for_settle_time(sign):
    events = simulate_two_views(lambda t: sign * shaken(t), lambda t: sign * shaken_slow(t), 9.0, SETTLE)
    assert [e.cause for e in events] == ["start", "sampled", "brake", "timeout"]
    # once the body has settled (settle_time after the timeout), v past v_start is a start when
    # the slow view confirms it past v_start too
    late = 1.0 + events[-1].t + SETTLE.settle_time  # [s] the shake starts here, past settling

    def v(t):
        return STOP(t) + (0.08 if late <= t < late + 0.8 else 0.0)

    def v_slow(t):
        return STOP(t) + (0.06 if late <= t < late + 0.8 else 0.0)

    events = simulate_two_views(lambda t: sign * v(t), lambda t: sign * v_slow(t), late + 2.0, SETTLE)
    assert [e.cause for e in events][:5] == ["start", "sampled", "brake", "timeout", "start"]
    assert events[4].t == pytest.approx(late, abs=DT)
    assert events[4].V == sign * CFG.V_default


@pytest.mark.parametrize("pull, started", [(0.08, False), (0.15, True)])
def test_while_settling_a_start_needs_the_slow_view_beyond_v_reverse(pull, started):
    # the same v on both views: the body's 0.08 m/s is no start, a partner's 0.15 m/s is
    def v(t):
        return STOP(t) + (pull if 5.6 <= t < 6.4 else 0.0)

    events = simulate_two_views(v, v, 9.0, SETTLE)
    assert ([e.cause for e in events][4:5] == ["start"]) is started


def test_a_reversal_must_show_on_the_slow_view():
    # A quick back-swing on v (-0.15 m/s for 0.2 s) the slow view sees only as -0.03 m/s: no
    # reversal, T0 runs to its timeout; the same swing on both views is a reversal.
    v = ramp(*START, (4.0, 0.2), (4.3, 0.0))

    def swing(depth):
        return lambda t: v(t) - (depth if 4.4 <= t < 4.6 else 0.0)

    events = simulate_two_views(swing(0.15), swing(0.03), 7.0, CFG)
    assert [e.cause for e in events] == ["start", "sampled", "brake", "timeout"]
    events = simulate_two_views(swing(0.15), swing(0.15), 7.0, CFG)
    assert [e.cause for e in events][:4] == ["start", "sampled", "brake", "reversal"]


def test_the_start_after_a_reversal_comes_a_tick_later_on_v():
    # the slow view lags the reversal, but the start the other way is the same event
    v = ramp(*START, (4.0, 0.2), (4.6, -0.2))
    events = simulate_two_views(v, lambda t: max(v(t), -0.06), 10.0, CFG)
    assert [e.cause for e in events][:5] == ["start", "sampled", "brake", "reversal", "start"]
    assert events[4].t == pytest.approx(events[3].t + DT) and events[4].V == -CFG.V_default


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("slow, started", [(0.04, False), (0.06, True)])
def test_a_start_needs_the_slow_view_past_v_start(sign, slow, started):
    # A push that comes back (III-A's hit) takes v to 0.09 m/s for 0.2 s, which the slow view (the
    # partner's impulse) sees as 0.04 m/s: no start; a walk sustains it, and the slow view's
    # 0.06 m/s confirms the start on the tick it crosses v_start.
    def v(t):
        return 0.09 if 1.0 <= t < 1.2 else 0.0

    def v_slow(t):
        return slow if 1.1 <= t < 1.3 else 0.0

    events = simulate_two_views(lambda t: sign * v(t), lambda t: sign * v_slow(t), 3.0, CFG)
    assert ([e.cause for e in events][:1] == ["start"]) is started
    if started:
        assert events[0].t == pytest.approx(1.1, abs=DT) and events[0].V == sign * CFG.V_default


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_in_TV_a_brake_needs_the_slow_view_too(sign):
    # In TV at 0.12 m/s the first steps dip v to 0.02 m/s for 0.2 s; the slow view stays at
    # 0.1 m/s: no brake. The same dip on both views is a partner who stops: a brake.
    def v(t):
        return 0.02 if 1.3 <= t < 1.5 else 0.12 if t >= 0.5 else 0.0

    def v_slow(t):
        return 0.1 if 1.3 <= t < 1.5 else v(t)

    events = simulate_two_views(lambda t: sign * v(t), lambda t: sign * v_slow(t), 3.0, CFG)
    assert [e.cause for e in events] == ["start", "sampled"]
    events = simulate_two_views(lambda t: sign * v(t), lambda t: sign * v(t), 3.0, CFG)
    assert [e.cause for e in events][:2] == ["start", "brake"]
    assert events[1].t == pytest.approx(1.3, abs=DT)


# -- a quicker brake at a slow pace (`FollowerCfg.brisk_pace`) ---------------------------------

BRISK = dataclasses.replace(CFG, v_brake=1.0, brake_fraction=0.65, brisk_pace=0.3, brake_fraction_brisk=0.5)


@pytest.mark.parametrize(("U", "fraction"), [(0.1, 0.65), (0.15, 0.65), (0.225, 0.575), (0.3, 0.5), (0.6, 0.5)])
def test_the_relative_brake_threshold_goes_from_brake_fraction_to_the_brisk_one_over_half_the_brisk_pace(U, fraction):
    fsm = FollowerFsm(BRISK)
    threshold = fraction * U
    assert fsm._braking(threshold * (1 - 1e-9), U)
    assert not fsm._braking(threshold * (1 + 1e-9), U)
    # in TV (no cruise yet: U is the object's peak since the start) the brisk fraction at any pace
    assert fsm._braking(0.5 * U * (1 - 1e-9), U, cruise=False)
    assert not fsm._braking(0.5 * U * (1 + 1e-9), U, cruise=False)


def test_without_a_brisk_pace_the_threshold_is_brake_fraction_at_every_pace():
    fsm = FollowerFsm(dataclasses.replace(BRISK, brisk_pace=None))
    for U in (0.1, 0.3, 0.6):
        assert fsm._braking(0.65 * U * (1 - 1e-9), U) and not fsm._braking(0.65 * U * (1 + 1e-9), U)


def run_views(v_of_t, v_stop_of_t, t_end, cfg):
    """Like `simulate`, with the view a brake in V is tested on (`FollowerFsm.step`'s v_stop)."""
    fsm = FollowerFsm(cfg)
    states = []
    for i in range(round(t_end / DT)):
        t = (i + 1) * DT
        states.append(fsm.step(v_of_t(t), DT, v_stop=None if v_stop_of_t is None else v_stop_of_t(t)).state)
    return states


def test_in_V_a_slow_walk_brakes_on_the_stop_view_and_a_brisk_one_on_v():
    # v dips below the threshold at 4 s; the stop view does not. At a slow plan (V 0.15) the
    # brake is tested on the stop view: no brake; at a brisk one (V 0.4) on v: a brake.
    dip = ((0.0, 0.0), (0.5, 0.0), (1.5, 0.0), (3.9, 0.0), (4.0, -1.0), (4.2, -1.0), (4.3, 0.0))
    for V, brakes in ((0.15, False), (0.4, True)):
        v = ramp(*[(t, V + (x * 0.8 * V if x else 0.0)) for t, x in dip])
        states = run_views(v, lambda t, V=V: V, 6.0, dataclasses.replace(BRISK, V_default=V, V_max=0.6))
        assert FsmState.V in states
        assert (FsmState.T0 in states) == brakes, V
    # without a stop view, v itself decides at any pace
    v = ramp(*[(t, 0.15 + (x * 0.12 if x else 0.0)) for t, x in dip])
    assert FsmState.T0 in run_views(v, None, 6.0, dataclasses.replace(BRISK, V_default=0.15, V_max=0.6))


# -- V's first primitive, and a partner slower than v_reverse (`FollowerCfg.drift_start`) -------

def test_in_Vs_first_primitive_a_brake_is_tested_as_in_TV():
    # TV's V_default drags the object past a slow partner's pace, and V's first sample (0.13 m/s)
    # still carries it; the object then eases to the partner's 0.08 m/s, under the cruise's
    # 0.65·V but above TV's 0.5·V: no stop there. After the first re-sample it is one.
    def trace(dip_at):
        return ramp((0.0, 0.0), (0.5, 0.0), (0.7, 0.13), (dip_at, 0.13), (dip_at + 0.1, 0.08), (dip_at + 0.4, 0.08),
                    (dip_at + 0.5, 0.13))

    fsm_start = first_time(trace(9.0), lambda u: u > CFG.v_start)
    sampled = fsm_start + CFG.T
    for dip_at, brakes in ((sampled + 0.1, False), (sampled + CFG.T + 0.1, True)):
        states = run_views(trace(dip_at), None, dip_at + 1.0, BRISK)
        assert FsmState.V in states
        assert (FsmState.T0 in states) == brakes, dip_at


def simulate_drift(v_of_t, t_end, cfg, sign=1.0):
    """Like `simulate`, with the object's position x = ∫v dt passed as well (`drift_start`)."""
    fsm = FollowerFsm(cfg)
    x, events = 0.0, []
    for i in range(round(t_end / DT)):
        t = (i + 1) * DT
        v = sign * v_of_t(t)
        x += v * DT
        events.extend(fsm.step(v, DT, x=x).events)
    return events


DRIFT = dataclasses.replace(CFG, drift_start=0.04)
# Forward at 0.2 m/s, a stop at 4.5 s, then back at 0.08 m/s (under v_reverse = 0.1 m/s) from 4.6 s.
SLOW_BACK = ramp(*START, (4.0, 0.2), (4.5, 0.0), (4.6, 0.0), (4.8, -0.08))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_in_T0_the_object_back_by_drift_start_is_a_reversal(sign):
    events = simulate_drift(SLOW_BACK, 8.0, DRIFT, sign)
    assert [e.cause for e in events][:5] == ["start", "sampled", "brake", "reversal", "start"]
    # the furthest point is where v crosses 0 (4.5-4.6 s); from 4.6 s the object goes back
    # 0.008 m by 4.8 s and then 0.08 m/s: 0.04 m back at 4.8 + 0.032/0.08 = 5.2 s
    assert events[3].t == pytest.approx(5.2, abs=2 * DT)
    assert events[4].V == -sign * CFG.V_default
    # without the drift test the walk back is seen only after T0's T and the settling
    events = simulate_drift(SLOW_BACK, 8.0, CFG, sign)
    assert [e.cause for e in events][3] == "timeout"
    assert len(events) == 4 or events[4].t > events[3].t + CFG.settle_time - DT


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_in_T0_a_rebound_short_of_drift_start_is_no_reversal(sign):
    # the stopping body pushes the object back at 0.08 m/s for 0.3 s: 0.024 m, under drift_start
    v = ramp(*START, (4.0, 0.2), (4.5, 0.0), (4.55, -0.08), (4.85, -0.08), (4.9, 0.0))
    events = simulate_drift(v, 7.0, DRIFT, sign)
    assert [e.cause for e in events] == ["start", "sampled", "brake", "timeout"]
