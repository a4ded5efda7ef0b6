"""The pure carrying controller (control/carry.py) on the simulator's initial state.

Tolerances: the hands' targets move by less than the admittance's answer to sensor-level residual
forces (1 N at k = 40 N/m is 2.5 cm; standing still must stay well under it), joint targets by
less than a milliradian (the walking core's own standing-hold bound).
"""

from __future__ import annotations

import dataclasses
import math

import msgspec
import numpy as np
import pytest

from control.carry import (
    CarryCfg,
    CarryController,
    StepNotch,
    TickOutput,
    apply_updates,
    command_lag,
    params,
    reach_dead_band,
)
from protocol.messages import SimState
from sim import Simulator


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


def make(sim: Simulator, cfg: CarryCfg | None = None) -> CarryController:
    sim.reset()
    return CarryController(cfg or CarryCfg(), sim.model_info(), sim.state(), sim.description.urdf_path)


def run(sim: Simulator, cc: CarryController, seconds: float, leader_dx=None, on_tick=None) -> list[TickOutput]:
    info = sim.model_info()
    p0 = np.array(info.leader_handle_pos)
    outs = []
    state = sim.state()
    for _ in range(round(seconds / info.dt_control)):
        if leader_dx is not None:
            sim.set_leader_target(p0 + np.array([leader_dx(state.t), 0.0, 0.0]))
        out = cc.step(state)
        if on_tick is not None:
            on_tick(cc, out)
        sim.apply_command(out.q_target)
        cc.do_pending_work()
        sim.step_control()
        state = sim.state()
        outs.append(out)
    return outs


def test_construction_and_first_tick_match_the_standing_robot(sim):
    cc = make(sim)
    out = cc.step(sim.state())
    assert out.q_target.shape == (len(sim.joint_names),)
    np.testing.assert_allclose(out.q_target, sim.state().q, atol=1e-3)  # starts from the measured q
    tel = out.telemetry
    assert tel.mode == "follower" and tel.fsm == "0" and out.diagnostics.estimating
    assert not tel.walking and tel.walk_vx == 0.0
    hands = np.mean([sim.model_info().hand_left, sim.model_info().hand_right], axis=0)
    assert np.linalg.norm(np.array(tel.hands_pos) - hands) < 0.01  # IK hands vs simulated grasp [m]
    assert {s.side for s in tel.supports} == {"left", "right"}
    assert cc.axis.tolist() == [1.0, 0.0, 0.0]


def test_standing_still_holds_after_the_mass_estimate(sim):
    cc = make(sim)
    # the arms settle on the mass estimate within 3 s (their largest target change per second:
    # 3e-3, 1.1e-3, 1.9e-4 rad in the 2nd to 4th second on soles that hold their yaw)
    outs = run(sim, cc, 4.0)
    est = next(i for i, o in enumerate(outs) if not o.diagnostics.estimating)
    m = outs[-1].diagnostics.m
    # the robot carries about the half the leader does not (weight_share 0.5)
    assert m == pytest.approx(0.5 * sim.model_info().beam_mass, rel=0.2)
    after = outs[est:]
    x = np.array([o.telemetry.hands_pos for o in after])
    assert np.abs(x - x[0]).max() < 0.01  # [m] the hands settle on the residual force, then hold
    last = np.array([o.q_target for o in outs[-round(1.0 / cc.dt) :]])
    assert np.abs(last - last[0]).max() < 1e-3  # [rad] over the last second: no drift
    assert all(o.telemetry.fsm == "0" and not o.telemetry.walking for o in after)
    assert not sim.state().fallen


def test_mode_switching_keeps_x_d_continuous(sim):
    cc = make(sim)
    assert cc.set_plan([("change", 0.1, 1.0), ("stay", 0.1, 1.0), ("change", 0.0, 1.0)]) == pytest.approx(3.0)
    switches = {
        round(0.6 / cc.dt): "passive",
        round(1.0 / cc.dt): "standalone",
        round(1.8 / cc.dt): "leader",
        round(2.4 / cc.dt): "follower",
    }
    ticks = iter(range(10**6))

    def on_tick(c, out):
        k = next(ticks)
        if k in switches:
            c.set_mode(switches[k])

    outs = run(sim, cc, 3.0, on_tick=on_tick)
    x_d = np.array([o.telemetry.x_d for o in outs])
    x = np.array([o.telemetry.x for o in outs])
    modes = [o.telemetry.mode for o in outs]
    assert {"passive", "standalone", "leader", "follower"} <= set(modes)
    # x_d moves at the plan's speed (0.1 m/s, the follower's up to V_max), the hands' (well under
    # 0.5 m/s), or a braking plan's rest point easing onto x (gap / brake_tau): no jump
    f = cc.cfg.controller.follower
    bound = np.maximum(0.5, np.abs(x_d - x)[:-1] / f.brake_tau + f.V_max) * cc.dt
    assert (np.abs(np.diff(x_d)) < bound).all()
    switched = [i for i in range(1, len(modes)) if modes[i] != modes[i - 1]]
    assert len(switched) == 4
    for i in switched:  # at a switch, a tick of the plan's or the hands' motion
        assert abs(x_d[i] - x_d[i - 1]) < 0.5 * cc.dt
    assert not sim.state().fallen
    with pytest.raises(ValueError, match="mode"):
        cc.set_mode("dancing")
    with pytest.raises(ValueError, match=r"primitives\[0\]\.kind"):
        cc.set_plan([("jump", 0.1, 1.0)])


def test_config_updates_by_short_names():
    cfg = CarryCfg()
    new = apply_updates(
        cfg,
        {
            "k_xy": 50,
            "b_xy": "90",
            "k_z": 300,
            "b_z": 210,
            "T": 1.5,
            "V_default": 0.15,
            "k_c": 0.2,
            "reach_deadband": 0.04,
        },
    )
    p = params(new)
    assert (p["k_xy"], p["b_xy"], p["k_z"], p["b_z"]) == (50.0, 90.0, 300.0, 210.0)
    assert p["T"] == p["follower.T"] == 1.5 and p["V_default"] == 0.15
    assert p["k_c"] == 0.2 and p["reach_deadband"] == 0.04
    assert params(cfg)["k_xy"] == 40.0  # the original is untouched
    assert all(isinstance(v, float) for v in p.values())
    for updates, name in (
        ({"k_xy": -1}, "admittance.k_xy"),
        ({"k_xy": "soft"}, "admittance.k_xy"),
        ({"k_c": 5}, "walk.k_c"),
        ({"reach_margin": 1.0}, "carry.reach_margin"),
        ({"nope": 1}, "nope"),
        ({"single_support_duration": 0.6}, "walk.single_support_duration"),
    ):
        with pytest.raises(ValueError, match=rf"^{name}"):
            apply_updates(cfg, updates)
    assert apply_updates(cfg, {"single_support_duration": 0.6}, startup=True).walk.single_support_duration == 0.6


def test_set_cfg_applies_at_run_time_and_refuses_startup_fields(sim):
    cc = make(sim)
    cc.set_cfg(apply_updates(cc.cfg, {"k_xy": 60, "k_c": 0.25}))
    assert cc.admittance.admittance.cfg.k_xy == 60 and cc.walker.cfg.k_c == 0.25
    bad = dataclasses.replace(cc.cfg, walk=dataclasses.replace(cc.cfg.walk, single_support_duration=0.6))
    with pytest.raises(ValueError, match="walk.single_support_duration"):
        cc.set_cfg(bad)


def _leader(t: float) -> float:
    """0.3 m minimum-jerk move in 2 s from t = 0.3 s: the walker starts and replans."""
    s = min(max((t - 0.3) / 2.0, 0.0), 1.0)
    return 0.3 * s**3 * (10 - 15 * s + 6 * s * s)


def test_two_identical_runs_are_identical(sim):
    q = []
    for _ in range(2):
        cc = make(sim)
        outs = run(sim, cc, 1.5, leader_dx=_leader)
        q.append(np.array([o.q_target for o in outs]))
        walking = any(o.telemetry.walking for o in outs)
    assert walking
    np.testing.assert_array_equal(q[0], q[1])


def test_protocol_sim_state_drives_it_like_the_simulator_state(sim):
    fields = [f.name for f in msgspec.structs.fields(SimState)]
    qs = []
    for wire in (False, True):
        cc = make(sim)
        state = sim.state()
        for _ in range(80):
            if wire:
                kw = {n: getattr(state, n) for n in fields if hasattr(state, n)}
                kw = {n: tuple(v.tolist()) if isinstance(v, np.ndarray) else v for n, v in kw.items()}
                obs = SimState(**kw)
            else:
                obs = state
            out = cc.step(obs)
            sim.apply_command(out.q_target)
            sim.step_control()
            state = sim.state()
        qs.append(out.q_target)
    np.testing.assert_array_equal(qs[0], qs[1])


def test_planar_telemetry_names_its_axes_and_a_1dof_controller_leaves_it_empty(sim):
    cc = make(sim)
    outs = run(sim, cc, 0.5)
    tel = outs[-1].telemetry
    assert tel.planar and tel.plane_fsm_axes == ("x", "y", "yaw") and len(tel.plane_fsm) == 3
    # the planar x, y are the hands' midpoint, ψ the grasp's yaw: the robot faces +x at the start
    np.testing.assert_allclose(tel.plane_x[:2], tel.hands_pos[:2], atol=1e-9)
    assert abs(tel.plane_x[2]) < 0.01  # [rad] standing still: the grasp holds the heading
    assert (tel.plane_x[0], tel.plane_F[0]) == (tel.x, tel.F)  # the 1-DoF fields are its x axis
    flat = make(sim, apply_updates(CarryCfg(), {"carry.planar": "false"}, startup=True))
    tel_1 = run(sim, flat, 0.5)[-1].telemetry
    assert not tel_1.planar and tel_1.plane_fsm == () and tel_1.walk_vy == 0.0 and tel_1.walk_wz == 0.0


def test_a_yaw_arm_whose_derived_rates_leave_their_range_is_refused_naming_it_and_changes_nothing():
    from control.carry import apply_updates

    # the yaw FSM's thresholds are the follower's speeds over the arm: v_reverse 1 m/s at 0.5 m is
    # 2 rad/s, beyond the follower's range (what the fuzz test found: refused, but half applied)
    cfg = apply_updates(CarryCfg(), {"follower.v_reverse": "1.0"})
    with pytest.raises(ValueError, match="yaw_arm 0.5 m.*v_reverse"):
        apply_updates(cfg, {"yaw_arm": "0.5"})
    assert cfg.controller.admittance.yaw_arm == CarryCfg().controller.admittance.yaw_arm


def test_the_step_notch_removes_the_step_frequency_and_passes_the_partners_pace():
    # H(s) = (s² + ω0²) / (s² + (ω0/Q) s + ω0²): a zero at the step's ω0 (exact in the digital
    # biquad, whose zeros lie on the unit circle at ω0·dt), unit gain at zero frequency, and a
    # ramp's lag of 1/(Q ω0), the first-order term of the denominator over ω0² (the bilinear
    # transform warps it by about (ω·dt)² / 12, 1e-4 here).
    f0, dt, Q = 2.0, 0.005, 0.7  # [Hz], [s], [-]
    w0 = 2 * math.pi * f0
    k = np.arange(4000)  # 20 s

    notch = StepNotch(f0, dt, Q)
    out = np.array([notch.step(0.05 * math.sin(w0 * i * dt)) for i in k])
    assert np.abs(out[-400:]).max() < 1e-9  # the step's ripple, gone once the start has died out

    notch = StepNotch(f0, dt, Q)
    out = np.array([notch.step(0.15) for _ in k])
    assert out[-1] == pytest.approx(0.15, abs=1e-9)  # a partner's steady pace passes

    notch = StepNotch(f0, dt, Q)
    a = 0.1  # [m/s²] a partner speeding up
    out = np.array([notch.step(a * i * dt) for i in k])
    assert (a * k[-1] * dt - out[-1]) / a == pytest.approx(1.0 / (Q * w0), rel=1e-3)

    held, stepped = StepNotch(f0, dt, Q), StepNotch(f0, dt, Q)
    for u in (0.1, -0.2, 0.3):  # skipped ticks: the input held over them
        assert held.step(u, ticks=3) == [stepped.step(u) for _ in range(3)][-1]
    off = StepNotch(f0, dt, 0.0)
    assert [off.step(u) for u in (0.1, -0.2)] == [0.1, -0.2]


def test_command_lag_is_how_many_ticks_back_the_command_in_force_answered():
    class Obs:
        def __init__(self, tick, command_tick=None):
            self.tick = tick
            if command_tick is not None:
                self.command_tick = command_tick

    assert command_lag(Obs(10, 9)) == 1  # on time: state 9's answer acted from tick 10
    assert command_lag(Obs(10, 6)) == 4
    assert command_lag(Obs(10, -1)) == 1  # no command in force: nothing is late
    assert command_lag(Obs(10)) == 1  # a state that does not say (before the field)
    assert command_lag(Obs(10, 10)) == 1


def test_the_reach_dead_band_restarts_a_standing_axis_only_beyond_reach_restart_more():
    band, restart = 0.05, 0.03
    err = np.array([0.08, -0.08, 0.10, 0.04])
    walking = reach_dead_band(err, band, restart, np.zeros(4, dtype=bool))
    standing = reach_dead_band(err, band, restart, np.ones(4, dtype=bool))
    assert walking == pytest.approx([0.03, -0.03, 0.05, 0.0])
    assert standing == pytest.approx([0.0, 0.0, 0.02, 0.0])
    # The walk command k_c·dz, zero below v_walk_min, swept up and back down over the error: it
    # starts at band + restart + v_min/k_c and stops at band + v_min/k_c (a hysteresis of `restart`);
    # without `restart` it starts and stops at the same error, where the circle left the body.
    k_c, v_min = 0.3, 0.02
    for r, start, stop in ((restart, band + restart + v_min / k_c, band + v_min / k_c),
                           (0.0, band + v_min / k_c, band + v_min / k_c)):
        sweep = np.concatenate([np.linspace(0.0, 0.2, 2001), np.linspace(0.2, 0.0, 2001)])
        v, started, stopped = 0.0, None, None
        for i, e in enumerate(sweep):
            v = k_c * float(reach_dead_band(np.array([e]), band, r, np.array([v == 0.0]))[0])
            v = v if abs(v) >= v_min else 0.0
            if v and started is None:
                started = e
            if not v and started is not None and stopped is None and i > 0:
                stopped = e
        assert started == pytest.approx(start, abs=2e-4) and stopped == pytest.approx(stop, abs=2e-4)
