"""The walker under torque-limited Talos, in one process: both followers stay up under every
scripted leader, including one at a brisk carrying pace.

The passive follower (x_0 = x) walks with the same walker and whole-body control as the proactive
one; only the planner differs, so a fall would be the walker's. Bounds from the physics: the
trunk tilt that keeps the CoM (0.85 m high) over the sole (0.10 m half length) is
atan(0.10/0.85) = 6.7°; the leader's peak force stays a brief one-arm effort (80 N, about 8 kg),
well inside the simulated arm's 150 N. A person carries a beam at 0.3-0.5 m/s; 0.4 m/s peak is
the pace the walker is asked to keep up with. At that pace the paper's task (forward, then
straight back) makes the walker, about a step behind its command, turn under a partner who
already pulls the other way; the passive damper (Fig. 7) is the cost the proactive follower may
not exceed there, in RMS nor in peak (issue 12).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import Simulator
from tests.integration.test_closed_loop_inprocess import closed_loop, motion_force
from tools.profiles import ProfileOpts, build_profile, minjerk, paper

MODES = ("follower", "passive")
TILT_MAX = math.degrees(math.atan(0.10 / 0.85))  # [deg]
F_PEAK = 80.0  # [N]

FAST_DIST, FAST_V = 1.5, 0.4  # [m], [m/s] peak of the minimum-jerk move
FAST = minjerk(ProfileOpts(distance=FAST_DIST, speed=FAST_V, hold_start=2.0, hold_mid=3.0, hold_end=3.0))
FAST_ONSETS = (2.0, 2.0 + FAST.move_time + 3.0)  # [s] forward, then back


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


@pytest.mark.parametrize("name", ["paper", "trapezoid", "minjerk", "hit"])
@pytest.mark.parametrize("mode", MODES)
def test_both_followers_complete_each_scripted_leader_upright(sim, mode, name):
    profile = build_profile(name, ProfileOpts())
    r = closed_loop(sim, mode, profile)
    assert not r["fallen"], f"{mode} fell at {r['t'][-1]:.2f} s under {name}"
    assert r["t"][-1] == pytest.approx(profile.duration, abs=0.01)
    assert r["tilt"].max() < TILT_MAX
    assert r["F"].max() < F_PEAK


# Whether a walk stays up can hang on the phase of the gait at the partner's changes, which the
# leader's start time moves: with the hands held in the world the passive follower once fell
# braking out of its backward walk at a start of 3.05 s and at none of its neighbours. The paper
# task from four more starts about its default 3 s, a tenth of a step period (0.05 s) apart.
PAPER_STARTS = (2.9, 2.95, 3.05, 3.1)  # [s]


@pytest.mark.parametrize("hold_start", PAPER_STARTS)
@pytest.mark.parametrize("mode", MODES)
def test_both_followers_complete_the_paper_task_whenever_the_leader_starts(sim, mode, hold_start):
    profile = paper(ProfileOpts(hold_start=hold_start))
    r = closed_loop(sim, mode, profile)
    assert not r["fallen"], f"{mode} fell at {r['t'][-1]:.2f} s, leader starting at {hold_start} s"
    assert r["tilt"].max() < TILT_MAX
    assert r["F"].max() < F_PEAK


@pytest.fixture(scope="module")
def fast(sim):
    return {mode: closed_loop(sim, mode, FAST) for mode in MODES}


def _moving(r: dict) -> np.ndarray:
    t = r["t"]
    return np.any([(t >= on) & (t < on + FAST.move_time) for on in FAST_ONSETS], axis=0)


@pytest.mark.parametrize("mode", MODES)
def test_a_leader_at_0_4_m_s_peak_is_followed_without_a_fall(fast, mode):
    r = fast[mode]
    assert not r["fallen"], f"{mode} fell at {r['t'][-1]:.2f} s"
    assert r["t"][-1] == pytest.approx(FAST.duration, abs=0.01)
    print(f"\n{mode} at {FAST_V} m/s peak: leader |F_xy| peak {r['F'].max():.1f} N")
    assert r["F"].max() < F_PEAK
    # the body went with the beam, forward and back, within the arms' reach (0.19 / 0.25 m)
    walk = r["cfg"].walk
    reach = walk.reach_forward + walk.reach_backward
    x_fwd = r["base"][np.searchsorted(r["t"], FAST_ONSETS[1])] - r["base"][0]
    assert FAST_DIST - reach < x_fwd < FAST_DIST + walk.reach_backward
    assert abs(r["base"][-1] - r["base"][0]) < reach


def test_at_0_4_m_s_the_proactive_follower_costs_the_leader_no_more_than_the_passive(fast):
    rms = {m: float(np.sqrt(np.mean(fast[m]["F"][_moving(fast[m])] ** 2))) for m in MODES}
    print(f"\nleader |F_xy| RMS while moving at {FAST_V} m/s peak: {rms}")
    assert rms["follower"] <= rms["passive"]


# The paper's reversal (Section II-A) at the brisk pace: 1.5 m forward and straight back at 0.4 m/s
# cruise.
PAPER_FAST = paper(ProfileOpts(speed=FAST_V))


@pytest.fixture(scope="module")
def paper_fast_follower(sim):
    return closed_loop(sim, "follower", PAPER_FAST)


@pytest.fixture(scope="module")
def paper_fast_passive(sim):
    return closed_loop(sim, "passive", PAPER_FAST)


@pytest.mark.parametrize("distance", [1.45, 1.5, 1.55, 1.6])
def test_the_papers_reversal_at_0_35_m_s_is_followed_upright(sim, distance):
    # Where the follower fell with the hands held against the sway at every pace: after the last
    # stop the body walked on 0.5 m while the plan rested and the FSM took the beam's rebound for
    # a reversal. The hold fades out above `WalkCfg.hold_pace_max` (1.45-1.55 m then stood), and
    # the hands render three times the robot's share of the beam (`inertia_factor`; 1.6 m then
    # stood: at 1 the rebound rang in the force loop). Which brisk run falls still turns on a few
    # ms of the gait's timing (issue 12): at factor 2 or 4, 4 and 7 of 45 brisk runs fell.
    r = closed_loop(sim, "follower", paper(ProfileOpts(speed=0.35, distance=distance)))
    assert not r["fallen"], f"fell at {r['t'][-1]:.2f} s"
    assert r["tilt"].max() < TILT_MAX


@pytest.mark.parametrize("mode", MODES)
def test_the_papers_reversal_at_0_4_m_s_is_followed_upright(request, mode):
    r = request.getfixturevalue(f"paper_fast_{mode}")
    assert not r["fallen"], f"{mode} fell at {r['t'][-1]:.2f} s"
    assert r["t"][-1] == pytest.approx(PAPER_FAST.duration, abs=0.01)
    assert r["tilt"].max() < TILT_MAX
    assert motion_force(r).peak <= F_PEAK


def test_in_the_papers_reversal_at_0_4_m_s_the_proactive_follower_costs_no_more_than_the_passive(
        paper_fast_follower, paper_fast_passive):
    f, p = motion_force(paper_fast_follower), motion_force(paper_fast_passive)
    print(f"\npaper at {FAST_V} m/s cruise, leader |F_xy| over the motion: proactive RMS {f.rms:.1f} N, "
          f"peak {f.peak:.1f} N; passive RMS {p.rms:.1f} N, peak {p.peak:.1f} N")
    assert f.rms <= p.rms
    assert f.peak <= p.peak
