"""Scripted leader profiles: each produces the motion it names (distance, peak velocity, stops,
smoothness), and CSV profiles are validated with errors that name the line and column.

The planar paths are checked against their geometry in closed form (length, end point, radius,
the corner's closest approach to its vertex). Their velocity must be continuous: between 1 ms
samples it may change by at most a_max x 1 ms, a_max being the speed blend's peak 1.875 V / ramp
plus the centripetal V² / R on an arc, so a jump of 1 mm/s (many times that) would fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.profiles import (
    ARM_PRESETS,
    BUILTIN,
    MIN_JERK_PEAK,
    PLANAR,
    V_HUMAN,
    ProfileOpts,
    build_profile,
    circle,
    corner,
    hit,
    minjerk,
    paper,
    parse_csv,
    sideways,
    trapezoid,
)

DT = 0.001  # [s] sampling step of the checks


def sample(profile, margin: float = 1.0):
    t = np.arange(-margin, profile.duration + margin, DT)
    xyz = profile.offsets(t)
    x = xyz[:, 0]
    v = np.gradient(x, t)
    a = np.gradient(v, t)
    return t, xyz, x, v, a


def held_at(t, x, value, tol=1e-9) -> float:
    """How long [s] x stays within tol of value (a smooth approach is that close for ~10 ms)."""
    near = np.flatnonzero(np.abs(x - value) < tol)
    return float(t[near[-1]] - t[near[0]])


def still(t, v, t0, t1, tol=1e-9) -> bool:
    m = (t >= t0) & (t <= t1)
    return bool(np.all(np.abs(v[m]) < tol))


@pytest.mark.parametrize("name", BUILTIN)
@pytest.mark.parametrize("short", [False, True])
def test_every_builtin_starts_at_rest_at_the_origin_and_stays_on_the_transport_axis(name, short):
    p = build_profile(name, ProfileOpts(short=short))
    t, xyz, x, v, _ = sample(p)
    assert np.allclose(p.offset(0.0), (0.0, 0.0, 0.0))
    assert np.all(xyz[:, 1:] == 0.0)  # y and z untouched: the motion is along +x
    assert still(t, v, -1.0, 1.0)  # the hand is still while the robot settles
    assert still(t, v, p.duration + 0.01, p.duration + 1.0)  # and still after the end
    assert np.all(np.isfinite(xyz))


def test_paper_goes_forward_the_distance_and_back_with_four_cvps():
    D, V, r = 1.5, 0.15, 1.0
    p = paper(ProfileOpts(distance=D, speed=V, ramp=r, hold_start=3.0, hold_end=4.0))
    t, _, x, v, a = sample(p)
    assert x.max() == pytest.approx(D, abs=1e-6)
    assert x[-1] == pytest.approx(0.0, abs=1e-9)  # back to the start
    assert v.max() == pytest.approx(V, abs=1e-6) and v.min() == pytest.approx(-V, abs=1e-6)
    # four CVPs: zero, +V, -V, zero; the cruises are where |v| = V
    cruise_fwd = (np.abs(v - V) < 1e-9)
    cruise_back = (np.abs(v + V) < 1e-9)
    assert cruise_fwd.sum() * DT == pytest.approx(D / V - r / 2 - 0.6875 * r, abs=0.01)
    assert cruise_back.sum() * DT == pytest.approx(cruise_fwd.sum() * DT, abs=0.01)
    assert np.all(t[cruise_fwd] < t[cruise_back].min())  # forward, then back
    # stops at both ends
    assert still(t, v, -1.0, 3.0) and still(t, v, p.duration - 4.0 + 1e-3, p.duration + 1.0)
    # smooth: the acceleration is continuous and bounded by the min-jerk blend's 1.875 V / r
    assert np.abs(a).max() <= MIN_JERK_PEAK * V / r * 1.01
    assert np.abs(np.diff(a)).max() < 1e-3  # no jump in acceleration between 1 ms samples


def test_paper_short_is_shorter_and_a_middle_hold_stops_at_the_far_point():
    assert paper(ProfileOpts(short=True)).duration < 0.6 * paper().duration
    p = paper(ProfileOpts(hold_mid=2.0))
    t, _, x, v, _ = sample(p)
    assert x.max() == pytest.approx(1.5, abs=1e-9)
    assert held_at(t, x, 1.5) == pytest.approx(2.0, abs=0.02)


def test_trapezoid_uses_the_scaled_human_velocity_and_linear_ramps():
    p = trapezoid(ProfileOpts(distance=1.0, speed_scale=1 / 3, ramp=1.0, hold_start=2.0))
    t, _, x, v, a = sample(p)
    V = V_HUMAN / 3
    assert V == pytest.approx(0.2)
    assert v.max() == pytest.approx(V, abs=1e-6)
    assert x[-1] == pytest.approx(1.0, abs=1e-9)
    assert v.min() >= -1e-9  # forward only
    # linear ramps: a constant acceleration V / ramp during each transition
    ramping = (t > 2.05) & (t < 2.95)
    assert np.allclose(a[ramping], V / 1.0, atol=1e-6)
    with pytest.raises(ValueError, match="too short"):
        trapezoid(ProfileOpts(distance=0.1, ramp=1.0))


def test_trapezoid_speed_scale_scales_the_peak_velocity():
    for scale in (0.25, 0.5):
        _, _, _, v, _ = sample(trapezoid(ProfileOpts(distance=2.0, speed_scale=scale)))
        assert v.max() == pytest.approx(V_HUMAN * scale, abs=1e-6)


def test_minjerk_peak_velocity_distance_and_zero_end_accelerations():
    p = minjerk(ProfileOpts(distance=0.8, speed=0.16, hold_start=1.0, hold_mid=2.0, hold_end=1.0))
    t, _, x, v, a = sample(p)
    assert p.move_time == pytest.approx(MIN_JERK_PEAK * 0.8 / 0.16)
    assert x.max() == pytest.approx(0.8, abs=1e-9) and x[-1] == pytest.approx(0.0, abs=1e-9)
    assert v.max() == pytest.approx(0.16, abs=1e-5) and v.min() == pytest.approx(-0.16, abs=1e-5)
    # minimum jerk: velocity and acceleration both start and end at zero (no jump anywhere)
    assert np.abs(np.diff(v)).max() < 1e-4 and np.abs(np.diff(a)).max() < 1e-3
    assert held_at(t, x, 0.8) == pytest.approx(2.0, abs=0.02)


def test_hit_is_still_then_a_brief_push_then_still_again():
    p = hit(ProfileOpts(distance=0.05, push_time=0.3, hold_start=2.0, hold_end=3.0))
    t, _, x, v, _ = sample(p)
    assert still(t, v, -1.0, 2.0) and still(t, v, 2.3 + 1e-3, p.duration + 1.0)
    assert x.max() == pytest.approx(0.05, abs=1e-6)
    assert t[np.argmax(x)] == pytest.approx(2.15, abs=2 * DT)  # the push peaks mid-way
    assert x.min() >= 0.0 and x[-1] == pytest.approx(0.0, abs=1e-12)  # and the hand comes back


def test_invalid_options_are_refused_naming_the_option():
    with pytest.raises(ValueError, match=r"^speed=0\.0: out of range, must be > 0"):
        paper(ProfileOpts(speed=0.0))
    with pytest.raises(ValueError, match=r"^hold_start=-1\.0: out of range, must be >= 0"):
        minjerk(ProfileOpts(hold_start=-1.0))
    with pytest.raises(ValueError, match="unknown profile 'walk': choose one of paper, .*, circle or csv:FILE"):
        build_profile("walk")


def test_csv_profile_interpolates_rows_and_holds_beyond_them(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("t,x,y,z\n# a comment\n0,0,0,0\n1.0,0.2,0.0,0.0\n\n3.0,0.2,0.1,-0.05\n")
    p = build_profile(f"csv:{f}")
    assert p.duration == 3.0
    assert p.offset(0.5) == pytest.approx((0.1, 0.0, 0.0))
    assert p.offset(2.0) == pytest.approx((0.2, 0.05, -0.025))
    assert p.offset(10.0) == pytest.approx((0.2, 0.1, -0.05))
    assert p.offset(-1.0) == pytest.approx((0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("0,0,0,0\n1,abc,0,0\n", r"line 2, column 2 \(x\): 'abc' is not a number"),
        ("0,0,0,0\n1,0,0\n", r"line 2: expected 4 columns \(t, x, y, z\) as in the first row, got 3"),
        ("0,0,0\n1,0,0,0\n", r"line 2: expected 3 columns \(t, x, y\) as in the first row, got 4"),
        ("0,0\n", r"line 1: expected 4 columns \(t, x, y, z\) or 3 \(t, x, y\), got 2"),
        ("t,x,y\n0,0,0,0\n", r"line 2: expected 3 columns"),
        ("0,0,0,0\n0,0.1,0,0\n", r"line 2, column 1 \(t\): time 0.0 s does not increase"),
        ("-1,0,0,0\n", r"line 1, column 1 \(t\): time -1.0 s is negative"),
        ("0,0,0,nan\n", r"line 1, column 4 \(z\): 'nan' is not finite"),
        ("0,0,0,0\n1,0,20,0\n", r"line 2, column 3 \(y\): offset 20.0 m is beyond 10 m"),
        ("time,x,y,z\n0,0,0,0\n", r"line 1, column 1 \(t\): 'time' is not a number"),
        ("# only a comment\n", r"no data rows"),
    ],
)
def test_csv_errors_name_the_line_and_column(text, match):
    with pytest.raises(ValueError, match=match):
        parse_csv(text, "p.csv")


def test_csv_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="csv profile .*nope.csv"):
        build_profile(f"csv:{tmp_path / 'nope.csv'}")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.text(alphabet="0123456789.,-e \n#abx", max_size=30), max_size=8))
def test_csv_parser_either_builds_a_valid_table_or_raises_value_error(lines):
    try:
        p = parse_csv("\n".join(lines))
    except ValueError:
        return
    assert all(b > a for a, b in zip(p.t, p.t[1:], strict=False))
    assert np.all(np.isfinite(p.offsets(np.linspace(0, p.duration, 5))))


def test_arm_presets_are_ordered_and_normal_is_the_simulator_default():
    from sim.config import LeaderArmCfg

    k = [ARM_PRESETS[n].stiffness for n in ("relaxed", "normal", "stiff")]
    assert k == sorted(k)
    assert ARM_PRESETS["normal"].stiffness == LeaderArmCfg().stiffness[0]
    assert ARM_PRESETS["normal"].damping == LeaderArmCfg().damping[0]


def sample_plane(profile, margin: float = 1.0):
    """Times, (x, y) offsets, planar velocity and speed of a profile sampled every DT."""
    t = np.arange(-margin, profile.duration + margin, DT)
    xyz = profile.offsets(t)
    v = np.gradient(xyz[:, :2], t, axis=0)
    return t, xyz, v, np.linalg.norm(v, axis=1)


def path_length(xy) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def assert_velocity_continuous(v, V, ramp, R=math.inf):
    a_max = MIN_JERK_PEAK * V / ramp + V**2 / R
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() <= 1.05 * a_max * DT


@pytest.mark.parametrize("name", PLANAR)
@pytest.mark.parametrize("short", [False, True])
def test_every_planar_builtin_starts_and_ends_at_rest_at_constant_height(name, short):
    p = build_profile(name, ProfileOpts(short=short))
    assert not set(PLANAR) & set(BUILTIN)  # BUILTIN stays the profiles along the transport axis
    t, xyz, v, speed = sample_plane(p)
    assert np.allclose(p.offset(0.0), (0.0, 0.0, 0.0))
    assert np.all(xyz[:, 2] == 0.0)  # the height is the start's throughout
    assert still(t, speed, -1.0, 1.0) and still(t, speed, p.duration - 1.0, p.duration + 1.0)
    assert path_length(xyz[:, :2]) == pytest.approx(p.length, rel=1e-6)
    assert np.all(np.isfinite(xyz))


def test_sideways_steps_the_distance_to_the_left_with_a_smooth_velocity():
    D, V, r = 0.5, 0.1, 1.0
    p = sideways(ProfileOpts(distance=D, speed=V, ramp=r))
    assert p.name == "sideways" and sideways().offset(1e9) == pytest.approx((0.0, 0.5, 0.0))  # 0.5 m default
    t, xyz, v, speed = sample_plane(p)
    assert np.all(np.abs(xyz[:, 0]) < 1e-12)  # no motion forward or back
    assert xyz[-1, 1] == pytest.approx(D, abs=1e-9)
    assert np.all(np.diff(xyz[:, 1]) >= -1e-12)  # one way, to +y
    assert v[:, 1].max() == pytest.approx(V, abs=1e-6)
    cruise = np.abs(v[:, 1] - V) < 1e-9
    assert cruise.sum() * DT == pytest.approx(D / V - r, abs=0.01)
    assert_velocity_continuous(v, V, r)


def test_corner_goes_forward_turns_left_on_its_radius_and_goes_left():
    D, R, V, r = 1.5, 0.5, 0.15, 1.0
    p = corner(ProfileOpts(distance=D, radius=R, speed=V, ramp=r))
    t, xyz, v, speed = sample_plane(p)
    xy = xyz[:, :2]
    assert p.length == pytest.approx(2 * (D - R) + math.pi / 2 * R)
    assert path_length(xy) == pytest.approx(p.length, rel=1e-6)
    assert xy[-1] == pytest.approx((D, D), abs=1e-9)
    # first along +x (y = 0 until x reaches D - R), last along +y (x = D once y passes R)
    assert np.all(np.abs(xy[xy[:, 0] <= D - R - 1e-9, 1]) < 1e-9)
    assert np.all(np.abs(xy[xy[:, 1] >= R + 1e-9, 0] - D) < 1e-9)
    # the rounded corner: on the arc of radius R about (D - R, R), and passing the L's vertex (D, 0)
    # at R (sqrt 2 - 1)
    arc = (xy[:, 0] > D - R + 1e-6) & (xy[:, 1] < R - 1e-6)
    assert np.allclose(np.linalg.norm(xy[arc] - (D - R, R), axis=1), R, atol=1e-9)
    assert np.linalg.norm(xy - (D, 0.0), axis=1).min() == pytest.approx(R * (math.sqrt(2) - 1), abs=1e-4)
    # the direction of travel turns from +x to +y through 90° and never back
    moving = speed > 1e-3
    heading = np.unwrap(np.arctan2(v[moving, 1], v[moving, 0]))
    assert heading[0] == pytest.approx(0.0, abs=1e-6) and heading[-1] == pytest.approx(math.pi / 2, abs=1e-6)
    assert np.all(np.diff(heading) >= -1e-9)
    assert speed.max() == pytest.approx(V, abs=1e-6)
    assert_velocity_continuous(v, V, r, R)


def test_corner_radius_must_fit_in_its_legs():
    with pytest.raises(ValueError, match=r"corner: --radius 2.0 m must be at most --distance 1.5 m"):
        corner(ProfileOpts(radius=2.0))


def test_circle_is_a_full_turn_of_its_radius_counter_clockwise_from_the_start():
    R, V, r = 2.0, 0.15, 1.0
    p = circle(ProfileOpts(radius=R, speed=V, ramp=r))
    assert circle().length == pytest.approx(2 * math.pi * 2.0)  # defaults: 2 m
    t, xyz, v, speed = sample_plane(p)
    xy = xyz[:, :2]
    assert np.allclose(np.linalg.norm(xy - (0.0, R), axis=1), R, atol=1e-9)
    assert path_length(xy) == pytest.approx(2 * math.pi * R, rel=1e-6)
    assert xy[-1] == pytest.approx((0.0, 0.0), abs=1e-9)  # back at the start
    assert np.all(xy[:, 1] >= -1e-9)  # the centre is to the left: never behind the start line
    moving = speed > 1e-3
    heading = np.unwrap(np.arctan2(v[moving, 1], v[moving, 0]))
    # the first motion is forward, along +x, and makes one full turn counter-clockwise (above 1 mm/s
    # the hand has gone less than 1 mm, so it has turned by less than 1 mm / R)
    assert heading[0] == pytest.approx(0.0, abs=1e-3 / R)
    assert heading[-1] == pytest.approx(2 * math.pi, abs=1e-3 / R)
    assert np.all(np.diff(heading) >= -1e-9)
    cruise = np.abs(speed - V) < 1e-9
    assert cruise.sum() * DT == pytest.approx(2 * math.pi * R / V - r, abs=0.01)
    assert_velocity_continuous(v, V, r, R)


def test_planar_paths_too_short_for_the_speed_are_refused():
    with pytest.raises(ValueError, match=r"sideways: a path of 0.05 m is too short for --speed 0.1 m/s"):
        sideways(ProfileOpts(distance=0.05))
    with pytest.raises(ValueError, match=r"^radius=0.0: out of range, must be > 0"):
        ProfileOpts(radius=0.0)


def test_csv_profile_with_x_and_y_columns_keeps_the_start_height(tmp_path):
    f = tmp_path / "xy.csv"
    f.write_text("t,x,y\n0,0,0\n2.0,0.4,0.0\n4.0,0.4,0.6\n")
    p = build_profile(f"csv:{f}")
    assert p.offset(1.0) == pytest.approx((0.2, 0.0, 0.0))
    assert p.offset(3.0) == pytest.approx((0.4, 0.3, 0.0))
    assert parse_csv("0,0,0\n1,0.1,0.2\n").offset(1.0) == pytest.approx((0.1, 0.2, 0.0))  # without a header


def test_leader_script_is_keyed_to_simulation_time_from_the_handle():
    from tools.lead import LeaderScript

    p = paper(ProfileOpts(short=True))
    origin = (2.0, 0.1, 0.9)
    script = LeaderScript(p, origin, t_start=10.0)
    assert script.target(10.0) == pytest.approx(origin)
    assert script.target(5.0) == pytest.approx(origin)  # before the start: where the hand starts
    t_far = 10.0 + p.times[3]  # end of the forward cruise
    x_far = origin[0] + p.offset(p.times[3])[0]
    assert script.target(t_far) == pytest.approx((x_far, 0.1, 0.9))
    assert not script.done(10.0 + p.duration - 0.01) and script.done(10.0 + p.duration)
