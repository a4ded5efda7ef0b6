"""The acceptance of the carrying controller in one process: Simulator + CarryController.

A scripted leader moves its hand 1 m forward along a minimum-jerk path (peak 0.2 m/s, the paper's
V_default), holds, comes back, holds; the same is run with the passive controller (x_0 = x).
Bounds come from the physics: the trunk tilt that keeps the CoM (0.85 m high) over the sole
(0.10 m half length) is atan(0.10/0.85) = 6.7°; the robot's hands move at most `vertical_reach`
in height on a 1.8 m beam, so the beam pitches by at most asin(0.08/1.8) = 2.5° from its start;
the passive damper's force at the leader's peak speed, b·V = 17 N, is what the paper's proactive
law should beat (Fig. 7).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.carry import CarryCfg, CarryController
from sim import Simulator
from tools import metrics
from tools.metrics import fit_trapezoid
from tools.profiles import ProfileOpts, hit, minjerk, paper

V_PEAK, DIST = 0.2, 1.0  # [m/s], [m]
PROFILE = minjerk(ProfileOpts(distance=DIST, speed=V_PEAK, hold_start=1.5, hold_mid=5.0, hold_end=6.0))
T_MOVE = PROFILE.move_time  # [s] 1.875 D / V for a minimum-jerk move
ONSETS = (1.5, 1.5 + T_MOVE + 5.0)  # [s] forward, then back
T_END = PROFILE.duration  # [s]


def pitch_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))


def tilt_deg(q) -> float:
    _, x, y, _ = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))


def closed_loop(sim: Simulator, mode: str, profile=PROFILE, cfg: CarryCfg | None = None) -> dict:
    sim.reset()
    info = sim.model_info()
    state = sim.state()
    cc = CarryController(cfg or CarryCfg(), info, state, sim.description.urdf_path)
    cc.set_mode(mode)
    p0 = np.array(info.leader_handle_pos)
    t, F, tilt, pitch, base, events, sat, gap, v_beam = [], [], [], [], [], [], [], [], []
    lead, fsm, V = [], [], []
    for _ in range(round(profile.duration / info.dt_control)):
        sim.set_leader_target(p0 + np.array(profile.offset(state.t)))
        out = cc.step(state)
        sim.apply_command(out.q_target)
        cc.do_pending_work()
        sim.step_control()
        state = sim.state()
        events += [(out.telemetry.t, e) for e in out.diagnostics.events]
        sat.append(out.diagnostics.saturated)
        gap.append(out.telemetry.x_d - out.telemetry.x)
        t.append(state.t)
        F.append(np.linalg.norm(state.leader_force[:2]))
        tilt.append(tilt_deg(state.base_quat))
        pitch.append(pitch_deg(state.beam_quat))
        base.append(state.base_pos[0])
        lead.append(state.leader_target[0])
        fsm.append(out.telemetry.fsm.value)
        V.append(out.telemetry.V)
        v_beam.append(state.beam_vel[0])
        if state.fallen:
            break
    return dict(
        t=np.array(t),
        F=np.array(F),
        tilt=np.array(tilt),
        pitch=np.array(pitch),
        base=np.array(base),
        v_beam=np.array(v_beam),
        events=events,
        saturated=np.array(sat),
        x_d_minus_x=np.array(gap),
        leader_x=np.array(lead),  # the leader's (smoothed) hand along x [m]
        fsm=fsm,
        V=np.array(V),
        fallen=state.fallen,
        cfg=cc.cfg,
    )


@pytest.fixture(scope="module")
def runs():
    sim = Simulator()
    return {mode: closed_loop(sim, mode) for mode in ("follower", "passive")}


def moving(r: dict) -> np.ndarray:
    t = r["t"]
    return np.any([(t >= on) & (t < on + T_MOVE) for on in ONSETS], axis=0)


def test_follower_carries_forward_and_back_without_falling(runs):
    r = runs["follower"]
    assert not r["fallen"]
    assert r["t"][-1] == pytest.approx(T_END, abs=0.01)
    assert r["tilt"].max() < math.degrees(math.atan(0.10 / 0.85))
    vertical = r["cfg"].carry.vertical_reach
    assert np.abs(r["pitch"] - r["pitch"][0]).max() < math.degrees(math.asin(vertical / 1.8))
    # the body went forward and came back with the beam, within the arms' reach (0.19 / 0.25 m)
    reach = r["cfg"].walk
    t_back = ONSETS[1]
    x_fwd = r["base"][np.searchsorted(r["t"], t_back)] - r["base"][0]
    assert DIST - reach.reach_forward - reach.reach_backward < x_fwd < DIST + reach.reach_backward
    assert abs(r["base"][-1] - r["base"][0]) < reach.reach_forward + reach.reach_backward


def test_follower_fsm_runs_0_tv_v_t0_0_once_per_motion_with_its_sign(runs):
    r = runs["follower"]
    T = r["cfg"].controller.follower.T
    steps = [(e.src.value, e.dst.value) for _, e in r["events"]]
    cycle = [("0", "TV"), ("TV", "V"), ("V", "T0"), ("T0", "0")]
    assert steps == cycle * 2, steps
    for i, (onset, sign) in enumerate(zip(ONSETS, (1.0, -1.0), strict=True)):
        (t_start, start), _, (t_brake, _), _ = r["events"][4 * i : 4 * i + 4]
        assert math.copysign(1.0, start.V) == sign
        # the start is seen before the leader is half way, the stop after its peak speed and within
        # two FSM periods of its end
        assert onset < t_start < onset + T_MOVE / 2
        assert onset + T_MOVE / 2 < t_brake < onset + T_MOVE + 2 * T


def test_follower_leader_force_stays_below_the_passive_damper(runs):
    follower, passive = runs["follower"], runs["passive"]
    b, V = follower["cfg"].controller.admittance.b_xy, V_PEAK
    F = follower["F"][moving(follower)]
    rms, peak = float(np.sqrt(np.mean(F**2))), float(F.max())
    print(f"\nleader |F_xy| while moving: follower RMS {rms:.1f} N, peak {peak:.1f} N")
    assert rms < b * V
    assert peak < 2 * b * V
    # the passive controller (Fig. 7), over the same span of its own run (it may fall earlier)
    n = len(passive["t"])
    Fp = passive["F"][moving(passive)]
    rms_p = float(np.sqrt(np.mean(Fp**2)))
    rms_same = float(np.sqrt(np.mean(follower["F"][:n][moving(passive)] ** 2)))
    print(
        f"passive RMS {rms_p:.1f} N (fell: {passive['fallen']} at {passive['t'][-1]:.1f} s); "
        f"follower over the same span {rms_same:.1f} N"
    )
    assert rms_same < rms_p


# The paper's task (Section II-A, Fig. 2): forward then straight back, no stop between, the four
# CVPs zero/forward/backward/zero; the leader reverses while the robot walks forward, so the walker
# (about one step behind) has to turn around under a partner who is already pulling back.
PAPER = paper(ProfileOpts())


@pytest.fixture(scope="module")
def reversal():
    return closed_loop(Simulator(), "follower", PAPER)


def test_follower_follows_a_direct_reversal_without_falling(reversal):
    r = reversal
    assert not r["fallen"], f"fell at {r['t'][-1]:.2f} s"
    assert r["tilt"].max() < math.degrees(math.atan(0.10 / 0.85))
    steps = [(e.src.value, e.dst.value, math.copysign(1.0, e.V) if e.dst.value == "TV" else 0.0)
             for _, e in r["events"]]
    assert steps == [("0", "TV", 1.0), ("TV", "V", 0.0), ("V", "T0", 0.0), ("T0", "0", 0.0),
                     ("0", "TV", -1.0), ("TV", "V", 0.0), ("V", "T0", 0.0), ("T0", "0", 0.0)], steps


def test_direct_reversal_leader_force_stays_a_one_arm_effort(reversal):
    r = reversal
    b = r["cfg"].controller.admittance.b_xy
    V = 0.15  # [m/s] the profile's cruise speed
    # through the turn the robot is up to a step (~1 s) behind a leader who reverses at 0.15 m/s:
    # a passive damper would need b·V to keep up at cruise; allow twice that in RMS over the run
    rms = float(np.sqrt(np.mean(r["F"] ** 2)))
    print(f"\ndirect reversal: leader |F_xy| RMS {rms:.1f} N, peak {r['F'].max():.1f} N")
    assert rms < 2 * b * V
    # the peak: a brief one-arm push or pull (~8 kg), well clear of the simulated arm's 150 N bound
    assert r["F"].max() < 80.0


def test_direct_reversal_rides_the_reach_limit_without_chatter(reversal):
    # A saturated axis is one state: at most one entry and one exit over the whole task.
    switches = int(np.abs(np.diff(reversal["saturated"].astype(int))).sum())
    assert switches <= 2, switches


def test_direct_reversal_ends_with_x_d_on_x(reversal):
    # The leader stands still at the end: a residual k·|x_d - x| of 2 N (0.05 m at k = 40 N/m) is
    # the co-contraction a still partner may feel, no more.
    r = reversal
    end = r["t"] >= r["t"][-1] - 1.0
    assert np.abs(r["x_d_minus_x"][end]).max() <= 0.05


def test_direct_reversal_ends_the_brake_before_T(reversal):
    # The paper's task reverses without a stop: T0 ends on the reversal (the object already moves
    # back), so the start the other way comes before the T the paper's T0 always lasts.
    r = reversal
    T = r["cfg"].controller.follower.T
    brake = next(tt for tt, e in r["events"] if e.dst.value == "T0")
    back = next(tt for tt, e in r["events"] if e.dst.value == "TV" and e.V < 0)
    print(f"\nmove-back start {back - brake:.3f} s after the brake")
    assert brake < back < brake + T


def test_direct_reversal_detects_start_move_back_and_stop_within_half_a_second(reversal):
    # The report's definitions (tools.metrics): the leader's onsets from its hand's velocity, the
    # FSM's detections from its state trace. Half a second is a human follower's reaction to a
    # partner's change of pace through the object (the paper detects all three on HRP-2).
    r = reversal
    onsets = metrics.leader_onsets(r["t"], metrics.velocity(r["t"], r["leader_x"]))
    found = metrics.fsm_detections(metrics.fsm_switches(r["t"], r["fsm"], r["V"]))
    delays = metrics.delays(onsets, found)
    print(f"\ndetection delays [s]: {delays}")
    for name, d in delays.items():
        assert d is not None, name
        assert 0.0 <= d <= 0.5, (name, d)


# Paper distances at which the gait's phase at the leader's stop made the stop late (0.585, 0.65,
# 0.61 s) while the FSM tested the brake on the shaken v; the notch's view sees it 0.43-0.445 s on.
STOP_PHASES = (1.40, 1.475, 1.55)  # [m]


@pytest.mark.parametrize("distance", STOP_PHASES)
def test_the_stop_is_seen_within_half_a_second_whatever_the_gaits_phase(distance):
    r = closed_loop(Simulator(), "follower", paper(ProfileOpts(distance=distance)))
    assert not r["fallen"]
    onsets = metrics.leader_onsets(r["t"], metrics.velocity(r["t"], r["leader_x"]))
    found = metrics.fsm_detections(metrics.fsm_switches(r["t"], r["fsm"], r["V"]))
    delays = metrics.delays(onsets, found)
    print(f"\n{distance} m: detection delays [s]: {delays}")
    for name, d in delays.items():
        assert d is not None and 0.0 <= d <= 0.5, (name, d)


def test_direct_reversal_peak_force_stays_a_followers(reversal):
    # Issue 12's bound for a follower in the paper's task: 30 N, a push or pull a person makes
    # with one relaxed arm; a leader who drags the robot through a late turn pays far more.
    assert reversal["F"].max() <= 30.0


def test_the_beam_moves_in_four_cvps(reversal):
    # Section II-D: the dyads' object velocity fits four CVPs with r = 0.997; issue 12 asks r >=
    # 0.98 of the default configuration. The leader's own velocity fits them with r = 0.9999 (its
    # minimum-jerk blends), so r measures the beam's shake about the fit: the profile's velocity
    # has a standard deviation of 0.124 m/s, and r >= 0.98 leaves sqrt(1 - 0.98²)·0.124 = 0.025
    # m/s RMS about it. At the step frequency (2 Hz) that is 2 mm RMS of the beam's centre, while
    # the trunk sways 1-3 cm with the steps: hands that rode with it shook the beam at about 0.05
    # m/s (r ~ 0.92). The hands must hold their world trajectory (walk.hold_hands_gain), and the
    # walk must follow the object without the shake (carry.step_notch_q).
    r = reversal
    fit = fit_trapezoid(r["t"], r["v_beam"])
    print(f"\n4-CVP fit of the beam's velocity: r = {fit.r:.4f}, rmse {fit.rmse:.4f} m/s")
    assert not r["fallen"]
    assert fit.V1 > 0 > fit.V2  # forward, then back
    assert fit.r >= 0.98


def motion_force(r: dict) -> metrics.ForceStats:
    """The leader's |F_xy| [N] over its motion (RMS, peak), as the experiment's report takes it:
    from the leader's start until 1 s after it last moved (the robot settling)."""
    t = r["t"]
    v = metrics.velocity(t, r["leader_x"])
    moving = np.flatnonzero(np.abs(v) > metrics.V_ONSET)
    start = metrics.leader_onsets(t, v).start
    return metrics.force_stats(t, r["F"], np.zeros_like(t), start, float(t[moving[-1]]) + 1.0)


def test_a_hit_costs_the_leader_no_more_than_the_passive_follower():
    # Section III-A's third person who punctually hits the object (`hit`: a 5 cm push and back in
    # 0.3 s): no walk is meant, and a follower that takes it for a start plans V_default, steps and
    # makes the leader hold it back. It may not cost more than the passive damper (Fig. 7).
    sim, profile = Simulator(), hit(ProfileOpts())
    follower, passive = closed_loop(sim, "follower", profile), closed_loop(sim, "passive", profile)
    rms = {"follower": motion_force(follower).rms, "passive": motion_force(passive).rms}
    print(f"\nhit: leader |F_xy| RMS in motion {rms}; FSM {[e.cause for _, e in follower['events']]}")
    assert rms["follower"] <= rms["passive"]


# At 0.1 m/s the first sample of V (0.13 m/s) still carries TV's V_default, and the object easing
# back to the leader's pace dipped under the cruise's brake 0.35 s into V: one extra T0 -> 0 -> TV
# cycle, until V's first primitive braked as TV does (`fsm`).
@pytest.mark.parametrize("profile", [paper(ProfileOpts(speed=0.1)),
                                     paper(ProfileOpts(speed=0.2)), minjerk(ProfileOpts())],
                         ids=["paper@0.1", "paper@0.2", "minjerk"])
def test_the_fsm_runs_one_cycle_per_leader_motion(profile):
    # One start and one brake per leader motion: a dip of v while stepping, or the plan's own
    # V_default dragging the object ahead of a slow start, is no stop of the leader.
    r = closed_loop(Simulator(), "follower", profile)
    steps = [(e.src.value, e.dst.value) for _, e in r["events"]]
    assert steps == [("0", "TV"), ("TV", "V"), ("V", "T0"), ("T0", "0")] * 2, steps


def test_a_leader_who_walks_back_slower_than_v_reverse_is_followed_back():
    # The paper's task at 0.1 m/s: the walk back never moves the object past v_reverse, so only
    # its drift (`FollowerCfg.drift_start`) ends T0 as a reversal; before, the follower waited out
    # T and the 3 s of settling while its spring k(x_0 - x) held the leader back (peak 20 N against
    # the passive damper's 12 N).
    profile = paper(ProfileOpts(speed=0.1))
    sim = Simulator()
    follower, passive = closed_loop(sim, "follower", profile), closed_loop(sim, "passive", profile)
    causes = [e.cause for _, e in follower["events"]]
    assert causes[:5] == ["start", "sampled", "brake", "reversal", "start"], causes
    peak = {"follower": follower["F"].max(), "passive": passive["F"].max()}
    print(f"\npaper@0.1: leader peak |F_xy| {peak}")
    assert peak["follower"] <= peak["passive"]
