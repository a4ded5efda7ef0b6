"""Run analysis on synthetic data with known answers: a known trapezoid gives its parameters and
correlation 1, known onsets give known delays, known forces give known RMS and work."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tools.metrics import (
    V_ONSET,
    Events,
    Switch,
    correlation,
    delays,
    fit_trapezoid,
    force_stats,
    four_cvp,
    fsm_detections,
    fsm_switches,
    leader_onsets,
    level,
    missing_ticks,
    plane_detections,
    spread,
    velocity,
)
from tools.profiles import ProfileOpts, paper, trapezoid

DT = 0.005  # [s] the control tick
TIMES = (3.0, 4.0, 10.0, 12.0, 18.0, 19.5)


def test_a_known_trapezoid_gives_its_parameters_and_correlation_one():
    t = np.arange(0.0, 25.0, DT)
    v = four_cvp(t, 0.2, -0.15, TIMES)
    fit = fit_trapezoid(t, v)
    assert fit.V1 == pytest.approx(0.2, abs=1e-6)
    assert fit.V2 == pytest.approx(-0.15, abs=1e-6)
    assert fit.times == pytest.approx(TIMES, abs=1e-4)
    assert fit.r == pytest.approx(1.0, abs=1e-9)
    assert fit.rmse < 1e-6


def test_trapezoid_fit_survives_noise_and_stepping_oscillations():
    """The paper's robot velocity oscillates with the steps (Fig. 6): the fit must still find the
    CVPs; the correlation drops by the noise's share of the variance, as it should."""
    t = np.arange(0.0, 25.0, DT)
    clean = four_cvp(t, 0.18, -0.18, TIMES)
    rng = np.random.default_rng(1)
    noise = 0.01 * rng.standard_normal(t.size) + 0.02 * np.sin(2 * np.pi * t / 0.8)
    fit = fit_trapezoid(t, clean + noise)
    assert fit.V1 == pytest.approx(0.18, abs=0.01) and fit.V2 == pytest.approx(-0.18, abs=0.01)
    assert fit.times == pytest.approx(TIMES, abs=0.15)
    expected_r = math.sqrt(np.var(clean) / (np.var(clean) + np.var(noise)))
    assert fit.r == pytest.approx(expected_r, abs=0.01)


def test_trapezoid_fit_of_the_paper_profile_is_near_perfect():
    """The paper's profile has four CVPs with smooth (not linear) blends: r stays above the
    human dyads' 0.997 (Section II-D)."""
    p = paper()
    t = np.arange(0.0, p.duration, DT)
    v = velocity(t, p.offsets(t)[:, 0])
    fit = fit_trapezoid(t, v)
    assert fit.r > 0.997
    assert fit.V1 == pytest.approx(0.15, abs=0.005) and fit.V2 == pytest.approx(-0.15, abs=0.005)


def test_trapezoid_fit_of_a_one_way_move_still_fits():
    p = trapezoid(ProfileOpts(distance=1.0))
    t = np.arange(0.0, p.duration, DT)
    fit = fit_trapezoid(t, velocity(t, p.offsets(t)[:, 0]))
    assert fit.V1 == pytest.approx(0.2, abs=1e-3)
    assert fit.r > 0.999


def test_correlation():
    a = np.array([0.0, 1.0, 2.0, 3.0])
    assert correlation(a, 2 * a + 1) == pytest.approx(1.0)
    assert correlation(a, -a) == pytest.approx(-1.0)
    assert math.isnan(correlation(a, np.ones(4)))


def test_leader_onsets_of_a_known_trapezoid():
    """Linear ramps of 1 s to 0.2 m/s: |v| passes V_ONSET = 0.02 m/s 0.1 s into a ramp from rest;
    the 2 s reversal from +0.2 to -0.2 passes -0.02 at 1.1 s; the final braking leaves the
    plateau by V_ONSET 0.1 s into the last ramp."""
    t = np.arange(0.0, 25.0, DT)
    v = four_cvp(t, 0.2, -0.2, (3.0, 4.0, 10.0, 12.0, 18.0, 19.0))
    ev = leader_onsets(t, v)
    assert ev.start == pytest.approx(3.0 + V_ONSET / 0.2, abs=2 * DT)
    assert ev.move_back == pytest.approx(11.0 + V_ONSET / 0.2, abs=2 * DT)
    assert ev.stop == pytest.approx(18.0 + V_ONSET / 0.2, abs=2 * DT)


def test_leader_onsets_of_a_forward_move_and_of_rest():
    t = np.arange(0.0, 10.0, DT)
    v = np.interp(t, [0, 2, 3, 6, 7, 10], [0, 0, -0.15, -0.15, 0, 0])  # backwards only
    ev = leader_onsets(t, v)
    assert ev.start == pytest.approx(2.0 + V_ONSET / 0.15, abs=2 * DT)
    assert ev.move_back is None
    assert ev.stop == pytest.approx(6.0 + V_ONSET / 0.15, abs=2 * DT)
    assert leader_onsets(t, np.zeros_like(t)) == Events()


def test_fsm_switches_and_detections_give_known_delays():
    # the FSM of Section IV-B through a reversal: 0 TV V T0 0 TV V T0 0
    seq = [(0.0, "0", 0.0), (3.5, "TV", 0.2), (4.5, "V", 0.19), (11.0, "T0", 0.0), (12.0, "0", 0.0),
           (12.3, "TV", -0.2), (13.3, "V", -0.2), (18.4, "T0", 0.0), (19.4, "0", 0.0)]
    t = np.arange(0.0, 22.0, DT)
    idx = np.searchsorted([s[0] for s in seq], t, side="right") - 1
    fsm = [seq[i][1] for i in idx]
    V = np.array([seq[i][2] for i in idx])
    switches = fsm_switches(t, fsm, V)
    assert [(s.src, s.dst) for s in switches] == [(a[1], b[1]) for a, b in zip(seq, seq[1:], strict=False)]
    assert [s.t for s in switches] == pytest.approx([s[0] for s in seq[1:]], abs=DT)
    det = fsm_detections(switches)
    assert (det.start, det.move_back, det.stop) == pytest.approx((3.5, 12.3, 18.4), abs=DT)
    d = delays(Events(3.1, 11.1, 18.1), det)
    assert d["start"] == pytest.approx(0.4, abs=DT)
    assert d["move_back"] == pytest.approx(1.2, abs=DT)
    assert d["stop"] == pytest.approx(0.3, abs=DT)
    assert delays(Events(3.1), Events())["start"] is None


def test_fsm_detections_without_a_reversal():
    sw = [Switch(2.0, "0", "TV", 0.2), Switch(3.0, "TV", "V", 0.2), Switch(8.0, "V", "T0", 0.0)]
    det = fsm_detections(sw)
    assert (det.start, det.move_back, det.stop) == (2.0, None, 8.0)
    assert fsm_detections([]) == Events()


def _axis_states(t: np.ndarray, seq: list[tuple[float, str]]) -> list[str]:
    idx = np.searchsorted([s[0] for s in seq], t, side="right") - 1
    return [seq[i][1] for i in idx]


def test_plane_detections_of_a_corner_hand_the_motion_from_x_to_y_and_time_the_last_brake():
    # A 90° corner: x starts at 3.5 s and brakes at the corner (10.0 s); y starts at 9.8 s, before
    # x has braked, and brakes at 18.4 s; the yaw FSM turning on its own (2.0-4.0 s, 19-21 s) is
    # no motion of the object.
    t = np.arange(0.0, 22.0, DT)
    x = _axis_states(t, [(0.0, "0"), (3.5, "TV"), (4.5, "V"), (10.0, "T0"), (11.0, "0")])
    y = _axis_states(t, [(0.0, "0"), (9.8, "TV"), (10.8, "V"), (18.4, "T0"), (19.4, "0")])
    yaw = _axis_states(t, [(0.0, "0"), (2.0, "TV"), (3.0, "V"), (4.0, "T0"), (5.0, "0"), (19.0, "TV"),
                           (21.0, "T0")])
    det = plane_detections(t, [{"x": a, "y": b, "yaw": c} for a, b, c in zip(x, y, yaw, strict=True)])
    assert (det.start, det.move_back, det.stop) == pytest.approx((3.5, None, 18.4), abs=DT)


def test_plane_detections_of_a_pause_between_the_axes_time_the_final_stop():
    # x stops at 8.0 s, the object rests, then y moves and brakes at 15.0 s: the stop is y's brake
    t = np.arange(0.0, 20.0, DT)
    x = _axis_states(t, [(0.0, "0"), (2.0, "TV"), (3.0, "V"), (8.0, "T0"), (9.0, "0")])
    y = _axis_states(t, [(0.0, "0"), (10.0, "TV"), (11.0, "V"), (15.0, "T0"), (16.0, "0")])
    det = plane_detections(t, [{"x": a, "y": b} for a, b in zip(x, y, strict=True)])
    assert (det.start, det.move_back, det.stop) == pytest.approx((2.0, None, 15.0), abs=DT)
    assert plane_detections(t, [{"x": "0", "y": "0"}] * t.size) == Events()
    assert plane_detections(t, [{}] * t.size) == Events()


def test_plane_detections_see_no_stop_while_an_axis_is_still_in_motion_at_the_end():
    # x brakes at 8.0 s, y starts again at 12.0 s and is still in V when the run ends: the brake at
    # 8.0 s was not the stop, and the stop is not seen within the run
    t = np.arange(0.0, 20.0, DT)
    x = _axis_states(t, [(0.0, "0"), (2.0, "TV"), (3.0, "V"), (8.0, "T0"), (9.0, "0")])
    y = _axis_states(t, [(0.0, "0"), (12.0, "TV"), (13.0, "V")])
    det = plane_detections(t, [{"x": a, "y": b} for a, b in zip(x, y, strict=True)])
    assert det.start == pytest.approx(2.0, abs=DT) and det.stop is None


def test_known_forces_give_known_rms_peak_and_work():
    t = np.arange(0.0, 10.0 + DT / 2, DT)
    F = 3.0 * np.sin(2 * np.pi * t)  # RMS 3/sqrt(2) over whole periods
    s = force_stats(t, F, np.ones_like(t))
    assert s.rms == pytest.approx(3.0 / math.sqrt(2), rel=1e-4)
    assert s.peak == pytest.approx(3.0, rel=1e-4)
    assert s.work == pytest.approx(0.0, abs=1e-9)
    # a constant 10 N pushing a body at 0.2 m/s for 5 s does 10 J
    c = force_stats(t, np.full_like(t, 10.0), np.full_like(t, 0.2), 2.0, 7.0)
    assert (c.rms, c.peak, c.work, c.duration) == pytest.approx((10.0, 10.0, 10.0, 5.0), rel=1e-9)
    # resisting the motion is negative work
    assert force_stats(t, np.full_like(t, -10.0), np.full_like(t, 0.2)).work == pytest.approx(-20.0)


def test_a_force_on_the_plane_counts_its_size_and_the_work_along_the_motion():
    t = np.arange(0.0, 10.0 + DT / 2, DT)
    # 3 N along x and 4 N along y: |F| = 5 N; on a body moving along y at 0.1 m/s it does 0.4 W
    F = np.tile([3.0, 4.0], (t.size, 1))
    v = np.tile([0.0, 0.1], (t.size, 1))
    s = force_stats(t, F, v)
    assert (s.rms, s.peak, s.work) == pytest.approx((5.0, 5.0, 4.0), rel=1e-9)
    # a force turning with the body, always across its motion, does no work
    th = 2 * np.pi * t / 10.0
    across = force_stats(t, 2.0 * np.stack([-np.sin(th), np.cos(th)], 1), np.stack([np.cos(th), np.sin(th)], 1))
    assert across.rms == pytest.approx(2.0) and across.work == pytest.approx(0.0, abs=1e-9)


def test_level_spread_and_missing_ticks():
    t = np.arange(0.0, 4.0, 0.5)
    y = np.array([1.0, 1.0, 5.0, 1.0, 9.0, 9.0, 9.0, 2.0])
    assert level(t, y, 0.0, 1.5) == 1.0
    assert level(t, y, 2.0, None) == 9.0
    assert level(t, y, 10.0, 11.0) is None
    s = spread(np.array([-0.3, 0.31, 0.29, 5.0]), np.array([True, True, True, False]))
    assert (s.median, s.max, s.n) == pytest.approx((0.3, 0.31, 3))
    assert spread(np.array([1.0]), np.array([False])).n == 0
    assert missing_ticks(np.array([5, 6, 7, 9, 12])) == 3
    assert missing_ticks(np.array([5, 6, 6, 7])) == 0
