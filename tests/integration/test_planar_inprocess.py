"""Following in the plane, in one process: Simulator + CarryController in lockstep (issue 14).

Scripted leaders of `tools.profiles`: a 90° corner (1.5 m legs, 0.5 m radius, 0.15 m/s), a 0.5 m
sideways step (0.1 m/s) and a full circle of 2 m radius at 0.15 m/s. Checks, each from the issue
or the physics:

- no fall;
- the beam's height held: the robot's hands move at most `vertical_reach` (0.08 m) in height and
  the leader's hand keeps its own, so the beam's centre moves less than that;
- the beam in front of the robot: the beam's yaw within 15° of the body's (the issue's figure);
- the planned footprints turn with the body: the yaw of the support the robot stands on within
  15° of the body's, and the footprints turned as far as the body did, less that;
- the distance from the robot to the leader's hand within 0.3 m of its start (the issue's figure:
  about the arms' reach, 0.19 m forward and 0.25 m back, through which the admittance gives);
- the peak leader force below the 60 N goal of the issue (the force protective stop's 140 N
  would stop the robot long before a person is hurt; 60 N is a firm pull on a carried table).

The circle's 2 m radius is shorter than the 2.15 m from the robot's trunk to the leader's hand:
a rigid beam that long cannot follow a circle that tight from behind, and the robot, pulled
round, turns about a point near the circle's centre while the leader walks round it (a trailer
longer than the radius of its tractor's path converges on its centre); the checks above still
hold along it. Measured figures are printed (`pytest -s`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from control.carry import CarryCfg, CarryController
from sim import Simulator
from tools.inprocess import closed_loop
from tools.profiles import circle, corner, sideways

BEAM_HEADING_MAX = 15.0  # [deg] the issue's bound on the beam's yaw off the body's
DISTANCE_TOL = 0.3  # [m] the issue's bound on the robot-leader distance off its start
F_GOAL = 60.0  # [N] the issue's goal for the peak leader force
SETTLE = 4.0  # [s] after the profile's end, for the robot to come to rest
# After the circle the robot stepped in place on the walk's small corrections for the whole rest
# (and once fell at 100.9 s of this 89.8 s profile): watched for this long at rest, it must have
# stopped stepping.
CIRCLE_REST = 16.0  # [s]
STOOD = 4.0  # [s] at the end of that rest without a step


def yaw_of(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def off(a: float, b: float) -> float:
    """|a - b| wrapped, in degrees."""
    return abs(math.degrees((a - b + math.pi) % (2 * math.pi) - math.pi))


def lead(sim: Simulator, profile, settle: float = SETTLE, cfg: CarryCfg | None = None) -> dict:
    sim.reset()
    info = sim.model_info()
    state = sim.state()
    cc = CarryController(cfg or CarryCfg(), info, state, sim.description.urdf_path)
    p0 = np.array(info.leader_handle_pos)
    z0 = float(state.beam_pos[2])
    d0 = float(np.linalg.norm(p0[:2] - np.array(state.base_pos[:2])))
    rows = []

    def row(state, out, *_timing) -> None:
        """The figures of a state and of the controller's answer to it."""
        tel = out.telemetry
        body = yaw_of(state.base_quat)
        support = [s.yaw for s in tel.supports[:2]]  # the current support: one or two feet
        rows.append(dict(
            t=state.t,
            fallen=state.fallen,
            dz=abs(float(state.beam_pos[2]) - z0),
            beam_off=off(yaw_of(state.beam_quat), body),
            support_off=max(off(y, body) for y in support),
            d=float(np.linalg.norm(np.array(state.leader_target[:2]) - np.array(state.base_pos[:2]))) - d0,
            F=float(np.linalg.norm(state.leader_force[:2])),
            body=body,
            base=np.array(state.base_pos[:2]),
            leader=np.array(state.leader_target[:2]),
            planar=tel.planar,
            fsm=tel.plane_fsm,
            vy=tel.walk_vy,
            wz=tel.walk_wz,
            walking=tel.walking,
        ))

    last = closed_loop(sim, cc, profile, round((profile.duration + settle) / info.dt_control), row, stop_on_fall=True)
    if last.fallen:  # the state it fell in, answered by no tick
        row(last, cc.step(last))
    return dict(rows=rows, cfg=cc.cfg, duration=profile.duration + settle, dt=info.dt_control)


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


PROFILES = {"corner": corner, "sideways": sideways, "circle": circle}


@pytest.fixture(scope="module")
def runs(sim):
    return {}


def run_of(runs, sim, name):
    """The run of profile `name` with SETTLE s after it; the circle's is the first part of one
    run with CIRCLE_REST s after it (`circle-rest`), stepped once for both."""
    if name not in runs:
        profile = PROFILES[name.removesuffix("-rest")]()
        if name.startswith("circle"):
            full = lead(sim, profile, CIRCLE_REST)
            end = profile.duration + SETTLE
            runs["circle-rest"] = full
            runs["circle"] = dict(full, rows=[x for x in full["rows"] if x["t"] <= end + full["dt"] / 2],
                                  duration=end)
        else:
            runs[name] = lead(sim, profile)
    return runs[name]


def figures(name: str, r: dict) -> dict:
    rows = r["rows"]
    f = dict(
        fallen=rows[-1]["fallen"],
        dz=max(x["dz"] for x in rows),
        beam_off=max(x["beam_off"] for x in rows),
        support_off=max(x["support_off"] for x in rows),
        d=max(abs(x["d"]) for x in rows),
        F=max(x["F"] for x in rows),
        turned=math.degrees(rows[-1]["body"] - rows[0]["body"]),
    )
    print(f"\n{name}: fell {f['fallen']}, beam height off {f['dz']:.3f} m, "
          f"beam off the heading {f['beam_off']:.1f} deg, support off the body {f['support_off']:.1f} deg, "
          f"distance off its start {f['d']:.3f} m, peak leader force {f['F']:.1f} N, "
          f"body turned {f['turned']:.1f} deg, base moved {np.round(rows[-1]['base'] - rows[0]['base'], 2)} m")
    return f


@pytest.mark.parametrize("name", ["corner", "sideways", "circle"])
def test_planar_leader_is_followed_without_falling_at_its_distance(runs, sim, name):
    r = run_of(runs, sim, name)
    f = figures(name, r)
    rows = r["rows"]
    assert not f["fallen"]
    assert rows[-1]["t"] == pytest.approx(r["duration"], abs=2 * r["dt"])
    assert all(x["planar"] for x in rows)
    assert f["dz"] < r["cfg"].carry.vertical_reach
    assert f["d"] < DISTANCE_TOL
    assert f["F"] < F_GOAL


# The soles hold their yaw (`SoleCfg.holds_yaw`): on MuJoCo's soft friction the body slipped in
# yaw while it walked (about 0.5°/s to the left walking straight, and 37-45° off its footprints
# round the circle, measured), and the planned footprints could not turn with a body that turned
# without them. With the soles holding and the stance ankles damping the tilt, the circle keeps
# the beam within 6.6° of the heading and the footprints within 3.7° of the body.
@pytest.mark.parametrize("name", ["corner", "sideways", "circle"])
def test_the_beam_stays_in_front_and_the_footprints_turn_with_the_body(runs, sim, name):
    r = run_of(runs, sim, name)
    f = figures(name, r)
    assert f["beam_off"] < BEAM_HEADING_MAX
    assert f["support_off"] < BEAM_HEADING_MAX


# After the circle the body stands 0.117 m off its nominal reach, where k_c times the dead-banded
# error is v_walk_min itself: the command flicked between 0 and v_walk_min and the body stepped in
# place for the whole rest. An axis the command stands on now restarts only beyond
# `carry.reach_restart` (0.03 m) more error. (Tried before the ankle damping and the soles that
# hold their yaw, the same hysteresis stood the body still here but the circle fell at 0.16 and
# 0.18 m/s; now the 9 paces of examples/sweep_circle.yaml stand.)
def test_after_the_circle_the_robot_stops_walking_and_stands(runs, sim):
    r = run_of(runs, sim, "circle-rest")
    rows = r["rows"]
    assert not rows[-1]["fallen"]
    assert rows[-1]["t"] == pytest.approx(r["duration"], abs=2 * r["dt"])
    assert not any(x["walking"] for x in rows if x["t"] >= r["duration"] - STOOD)


def test_the_corner_is_turned_by_stepping(runs, sim):
    rows = run_of(runs, sim, "corner")["rows"]
    # At the end the leader's hand is round the corner: seen from the robot's base it lies well
    # to the left (the leg after the corner is 1 m long at 2.15 m of beam and reach: over 25°),
    # and the body faces it within the beam's bound, having turned by stepping.
    end = rows[-1]
    to_leader = end["leader"] - end["base"]
    bearing = math.atan2(to_leader[1], to_leader[0])
    assert math.degrees(bearing) > 25.0
    assert off(end["body"], bearing) < BEAM_HEADING_MAX
    assert max(x["wz"] for x in rows) > 0.0  # a left turn commanded
    assert any(s == "TV" for x in rows for s in x["fsm"][2:])  # the yaw FSM started a turn


def test_the_sideways_step_is_followed_to_the_left(runs, sim):
    rows = run_of(runs, sim, "sideways")["rows"]
    assert max(x["vy"] for x in rows) > 0.0  # side-stepping to the left was commanded
    # By side-stepping, not by turning: the body goes more than half the leader's 0.5 m to the
    # left (0.36 m measured; 0.14 m on soles that slipped in yaw, the body turning 8.5° instead)
    # and turns less than 5° (a turn of 15° at 2.15 m would take up the whole step).
    assert rows[-1]["base"][1] - rows[0]["base"][1] > 0.25
    assert abs(math.degrees(rows[-1]["body"] - rows[0]["body"])) < 5.0


def _side_stepped(rows: list[dict]) -> float:
    return float(rows[-1]["base"][1] - rows[0]["base"][1])


def _rms_F(rows: list[dict]) -> float:
    return float(np.sqrt(np.mean([x["F"] ** 2 for x in rows])))


def test_a_walker_that_side_steps_at_the_leaders_pace_follows_the_side_step_further_and_for_less_force(runs, sim):
    # `walk.vy_max_side` (off by default, see its comment for the circle): standing forward the
    # walker side-steps at up to 0.1 m/s, the sideways leader's pace, not vy_max's 0.05 m/s
    default = run_of(runs, sim, "sideways")["rows"]
    base = CarryCfg()
    cfg = dataclasses.replace(base, walk=dataclasses.replace(base.walk, vy_max_side=0.1))
    fast = lead(sim, sideways(), cfg=cfg)["rows"]
    figures("sideways at vy_max_side 0.1 m/s", dict(rows=fast))
    print(f"side-stepped {_side_stepped(fast):.3f} m (default {_side_stepped(default):.3f} m), "
          f"leader force RMS {_rms_F(fast):.2f} N (default {_rms_F(default):.2f} N)")
    assert not fast[-1]["fallen"]
    assert max(x["vy"] for x in fast) > base.walk.vy_max  # it stepped faster than vy_max allows
    assert _side_stepped(fast) > _side_stepped(default) + 0.05
    assert _side_stepped(fast) > 0.45  # of the leader's 0.5 m
    assert _rms_F(fast) < 0.85 * _rms_F(default)
    assert max(abs(x["d"]) for x in fast) < DISTANCE_TOL
