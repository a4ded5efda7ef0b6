"""The simulator core (sim.Simulator): standing, statics, leader pulls and letting go, determinism,
command validation. Pure lockstep stepping; tolerances from the physics, not from recorded output.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from robot.description import load_description, urdf_joints
from sim import SimCfg, Simulator
from sim.config import SensorNoiseCfg

TICKS_PER_S = 200


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator()


@pytest.fixture()
def fresh(sim: Simulator) -> Simulator:
    sim.reset()
    return sim


def run(sim: Simulator, seconds: float) -> None:
    for _ in range(round(seconds * TICKS_PER_S)):
        sim.step_control()


def beam_weight(sim: Simulator) -> float:
    return sim.cfg.beam.mass * sim.cfg.gravity


def robot_force(state) -> np.ndarray:
    return state.wrench_left[:3] + state.wrench_right[:3]


# ------------------------------------------------------------------------------------ model


def test_joint_order_and_limits_are_the_urdfs(sim: Simulator):
    info = sim.model_info()
    joints = urdf_joints(load_description().urdf_path)
    assert info.joint_names == tuple(j.name for j in joints)
    assert len(info.joint_names) == 32
    assert info.joint_lower == tuple(j.lower for j in joints)
    assert info.joint_upper == tuple(j.upper for j in joints)
    assert info.dt_control == pytest.approx(info.n_substeps * info.dt_physics)
    assert sim.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert sim.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_only_the_soles_and_the_beam_touch_the_floor(sim: Simulator):
    m = sim.model
    colliding = {
        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        for g in range(m.ngeom)
        if m.geom_contype[g] or m.geom_conaffinity[g]
    }
    assert colliding == {"floor", "left_sole", "right_sole", "beam_bar", "beam_crossbar"}
    for side in ("left", "right"):
        g = m.geom(f"{side}_sole")
        assert 2 * g.size == pytest.approx([0.20, 0.12, 0.02])
        assert g.friction[0] == 1.0


def test_standing_posture_meets_its_specification(fresh: Simulator):
    """Feet flat 0.17 m apart, CoM ~0.85 m over their midpoint, trunk upright, hands at the handles."""
    sim = fresh
    m = sim.model
    d = mujoco.MjData(m)
    posture = sim.standing_posture()
    d.qpos[:] = sim.data.qpos
    d.qpos[0:3], d.qpos[3:7] = posture.base_pos, posture.base_quat
    d.qpos[sim.index.qpos_adr] = posture.q_in(sim.joint_names)
    mujoco.mj_forward(m, d)
    feet = [d.site_xpos[m.site(f"{s}_hand").id] for s in ("left", "right")]
    soles = [d.geom_xpos[m.geom(f"{s}_sole").id] for s in ("left", "right")]
    assert soles[0][1] - soles[1][1] == pytest.approx(0.17, abs=1e-3)
    for sole in soles:
        assert sole[2] == pytest.approx(0.01, abs=1e-3)  # box centre: half its 2 cm above the floor
    R_soles = [d.geom_xmat[m.geom(f"{s}_sole").id].reshape(3, 3) for s in ("left", "right")]
    for R in R_soles:
        assert R[2, 2] == pytest.approx(1.0, abs=1e-4)  # flat
    base = m.body("base_link").id
    com = d.subtree_com[base]  # the robot alone (the beam is not in base_link's subtree)
    mid = 0.5 * (soles[0] + soles[1])
    assert com[:2] == pytest.approx(mid[:2], abs=0.01)
    assert com[2] == pytest.approx(0.85, abs=0.01)
    assert d.xmat[base].reshape(3, 3)[2, 2] == pytest.approx(1.0, abs=1e-4)  # trunk upright
    info = sim.model_info()
    assert feet[0] == pytest.approx(info.robot_handle_left, abs=1e-9)
    assert feet[1] == pytest.approx(info.robot_handle_right, abs=1e-9)
    assert info.standing_q == pytest.approx(posture.q_in(sim.joint_names))


def test_hands_hold_the_robot_handles_at_waist_height_beam_forward(fresh: Simulator):
    s = fresh.state()
    info = fresh.model_info()
    left, right = np.array(info.robot_handle_left), np.array(info.robot_handle_right)
    assert 0.7 < left[2] < 1.0 and left[2] == pytest.approx(right[2], abs=1e-3)
    assert left[1] > 0.1 and right[1] < -0.1
    # The beam lies along +x, its leader handle a beam length ahead of the robot handles.
    assert s.beam_quat == pytest.approx([1, 0, 0, 0], abs=0.02)  # settled: < 2° of sag
    lead = np.array(info.leader_handle_pos)
    assert lead[0] - 0.5 * (left[0] + right[0]) == pytest.approx(info.beam_length, abs=0.01)


# --------------------------------------------------------------------------------- standing


def test_starts_in_equilibrium(fresh: Simulator):
    """No drop or jump at t = 0: after one tick nothing has moved measurably."""
    s0 = fresh.state()
    fresh.step_control()
    s1 = fresh.state()
    assert np.abs(s1.dq).max() < 1e-3  # [rad/s]
    assert np.linalg.norm(s1.beam_vel) < 1e-3
    assert np.linalg.norm(s1.base_pos - s0.base_pos) < 1e-5
    # The servo targets are the standing posture; the settled joints sag from them by at most
    # torque / kp ~ 100 N·m / 10000 (legs) and ~10 N·m / 800 (arms).
    info = fresh.model_info()
    assert np.abs(s0.q - np.array(info.standing_q)).max() < 0.03


def test_holding_the_standing_targets_it_stays_up_with_a_still_leader(fresh: Simulator):
    s0 = fresh.state()
    for _ in range(10 * TICKS_PER_S):
        fresh.hold()
        fresh.step_control()
    s = fresh.state()
    assert s.t == pytest.approx(10.0)
    assert s.tick == 10 * TICKS_PER_S
    assert not s.fallen
    assert s.feet_contact == (True, True)
    assert np.linalg.norm(s.base_pos - s0.base_pos) < 0.01  # [m] over 10 s


# ---------------------------------------------------------------------------------- statics


def test_statics_robot_and_leader_carry_the_beam(fresh: Simulator):
    run(fresh, 1.0)
    s = fresh.state()
    assert np.linalg.norm(s.beam_vel) < 1e-3  # still
    W = beam_weight(fresh)
    total = robot_force(s) + s.leader_force
    assert total[2] == pytest.approx(W, rel=0.03)
    assert np.abs(total[:2]).max() < 0.03 * W  # horizontal forces cancel
    # The leader's feed-forward carries half; its spring adds K·sag, and a still beam sags by at
    # most a few mm at the leader's handle (10 mm · 350 N/m = 3.5 N, < 10 % of the weight).
    assert robot_force(s)[2] / W == pytest.approx(1.0 - fresh.cfg.leader.weight_share, abs=0.1)


def test_statics_moments_balance_about_the_beam_centre(fresh: Simulator):
    """The wrist torques are about the wrist sensors: with them the beam's moments cancel too."""
    run(fresh, 1.0)
    s = fresh.state()
    c = s.beam_pos
    moment = np.zeros(3)
    for w, p in ((s.wrench_left, s.ft_pos_left), (s.wrench_right, s.ft_pos_right)):
        moment += w[3:] + np.cross(p - c, w[:3])
    moment += np.cross(s.leader_handle_pos - c, s.leader_force)
    scale = beam_weight(fresh) * 0.5 * fresh.cfg.beam.length  # the weight's moment about one end
    assert np.abs(moment).max() < 0.03 * scale


def test_leader_pulling_forward_is_resisted_by_the_robot(fresh: Simulator):
    info = fresh.model_info()
    target = np.array(info.leader_handle_pos) + [0.10, 0.0, 0.0]
    for _ in range(2 * TICKS_PER_S):
        fresh.set_leader_target(target, grip=True)
        fresh.step_control()
    s = fresh.state()
    assert s.leader_active
    assert not s.fallen
    # The leader pulls along +x; the robot's hands hold the beam back: robot-on-beam x force < 0,
    # and (beam nearly still) it balances the pull.
    assert s.leader_force[0] > 5.0
    assert robot_force(s)[0] < -5.0
    assert robot_force(s)[0] == pytest.approx(-s.leader_force[0], abs=0.05 * beam_weight(fresh))


def test_no_leader_target_holds_the_leader_hand_still(fresh: Simulator):
    target = np.array(fresh.model_info().leader_handle_pos)
    for k in range(TICKS_PER_S):
        fresh.set_leader_target(target + [0.1 * k / TICKS_PER_S, 0.0, 0.0], grip=True)
        fresh.step_control()
    fresh.set_leader_target(None, grip=True)
    p_stop = fresh.state().leader_target
    for _ in range(2 * TICKS_PER_S):
        fresh.step_control()
    s = fresh.state()
    assert not s.leader_active
    # 0.1 m/s braked by the 0.1 s filter travels < 4 mm; the person keeps the beam up.
    assert np.linalg.norm(s.leader_target - p_stop) < 0.005
    assert s.leader_force[2] > 0.4 * beam_weight(fresh)


# --------------------------------------------------------------------------- letting go, falls


def test_letting_go_leaves_the_robot_standing(fresh: Simulator):
    s0 = fresh.state()
    fresh.set_leader_target(None, grip=False)
    max_tilt = 0.0
    for _ in range(4 * TICKS_PER_S):
        fresh.step_control()
        _, x, y, _ = fresh.state().base_quat
        max_tilt = max(max_tilt, math.acos(min(1.0, 1.0 - 2.0 * (x * x + y * y))))
    s = fresh.state()
    assert not s.leader_grip
    assert np.all(s.leader_force == 0.0)
    assert not s.fallen
    assert s.feet_contact == (True, True)
    assert max_tilt < math.radians(5.0)
    assert np.linalg.norm(s.base_pos[:2] - s0.base_pos[:2]) < 0.03
    # Alone, Talos's torque-limited arms cannot hold the beam's moment about the hands
    # (m g L/2 = 35 N·m for 4 kg over 1.8 m, beyond what the wrists and shoulders give): the far end
    # sinks to the floor and the beam rests between it and the hands, which carry part of its weight.
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, s.beam_quat)
    p_leader_handle = s.beam_pos + R.reshape(3, 3) @ [fresh.cfg.beam.length / 2, 0.0, 0.0]
    assert p_leader_handle[2] < fresh.cfg.beam.section[1]  # the far end on the floor
    assert 0.3 * beam_weight(fresh) < robot_force(s)[2] < beam_weight(fresh)
    assert s.peak_torque_ratio <= fresh.cfg.actuator.torque_scale + 1e-9


def test_a_leader_pulling_too_hard_topples_the_robot_and_fallen_says_so(fresh: Simulator):
    far = np.array(fresh.model_info().leader_handle_pos) + [2.0, 0.0, 0.0]
    fallen_at = None
    for k in range(6 * TICKS_PER_S):
        fresh.set_leader_target(far, grip=True)
        fresh.step_control()
        if fresh.state().fallen:
            fallen_at = k
            break
    # max_force (150 N) at hand height (~0.85 m) is ~128 N·m, beyond what the soles' 10 cm
    # toe lever can balance with ~930 N of weight (~93 N·m): an unstabilised robot must tip.
    assert fallen_at is not None
    assert np.linalg.norm(fresh.state().leader_force) <= fresh.cfg.leader.max_force + 1e-9


# ------------------------------------------------------------------------------ determinism


def _scripted_run(sim: Simulator, read_every_tick: bool) -> list:
    info = sim.model_info()
    p0 = np.array(info.leader_handle_pos)
    q0 = np.array(info.standing_q)
    elbow = info.joint_names.index("arm_left_4_joint")
    states = []
    for k in range(300):
        sim.set_leader_target(p0 + [0.05 * math.sin(k / 50), 0.0, 0.0], grip=k < 250)
        q = q0.copy()
        q[elbow] += 0.1 * math.sin(k / 30)
        sim.apply_command(q)
        sim.step_control()
        if read_every_tick or k == 299:
            states.append(sim.state())
    return states


def _assert_identical(a, b) -> None:
    for field in dataclasses.fields(a):
        va, vb = getattr(a, field.name), getattr(b, field.name)
        if isinstance(va, np.ndarray):
            assert np.array_equal(va, vb), field.name
        else:
            assert va == vb, field.name


def test_same_inputs_give_bit_identical_states_and_reading_changes_nothing(fresh: Simulator):
    a = _scripted_run(fresh, read_every_tick=True)
    fresh.reset()
    b = _scripted_run(fresh, read_every_tick=False)
    _assert_identical(a[-1], b[-1])
    fresh.reset()
    c = _scripted_run(fresh, read_every_tick=True)
    for sa, sc in zip(a, c, strict=True):
        _assert_identical(sa, sc)


def test_reset_restores_the_initial_state_bit_identically(sim: Simulator):
    sim.reset()
    initial = sim.state()
    _scripted_run(sim, read_every_tick=False)
    sim.reset()
    _assert_identical(initial, sim.state())
    assert sim.state().peak_torque_ratio == 0.0
    assert np.array_equal(sim.q_target, np.array(sim.model_info().standing_q))


def test_a_second_simulator_is_bit_identical(sim: Simulator):
    other = Simulator()
    sim.reset()
    _assert_identical(sim.state(), other.state())
    _assert_identical(_scripted_run(sim, False)[-1], _scripted_run(other, False)[-1])


# ------------------------------------------------------------------------------ bad commands


@pytest.mark.parametrize(
    ("make_bad", "words"),
    [
        (lambda q: q[:-1], ["q_target", "32"]),
        (lambda q: np.append(q, 0.0), ["q_target", "32"]),
        (lambda q: np.where(np.arange(32) == 5, np.nan, q), ["q_target", "non-finite", "5"]),
        (lambda q: np.where(np.arange(32) == 7, np.inf, q), ["q_target", "non-finite", "7"]),
        (lambda q: np.where(np.arange(32) == 23, 3.0, q), ["q_target[23]", "leg_left_4_joint", "limits"]),
        (lambda q: [[v] for v in q], ["q_target", "shape"]),
    ],
)
def test_bad_commands_are_refused_and_change_nothing(fresh: Simulator, make_bad, words):
    info = fresh.model_info()
    good = np.array(info.standing_q)
    good[info.joint_names.index("arm_right_4_joint")] -= 0.05
    fresh.apply_command(good)
    run(fresh, 0.1)
    before, ctrl = fresh.state(), fresh.data.ctrl.copy()
    with pytest.raises(ValueError) as err:
        fresh.apply_command(make_bad(good.copy()))
    for word in words:
        assert word in str(err.value)
    _assert_identical(before, fresh.state())
    assert np.array_equal(fresh.data.ctrl, ctrl)
    assert np.array_equal(fresh.q_target, good)
    fresh.hold()
    assert np.array_equal(fresh.data.ctrl, ctrl)


def test_the_state_says_which_states_command_is_in_force(fresh: Simulator):
    info = fresh.model_info()
    q = np.array(info.standing_q)
    assert fresh.state().command_tick == -1  # the standing posture answers no state
    fresh.apply_command(q, answers=7)
    fresh.step_control()
    assert fresh.state().command_tick == 7
    with pytest.raises(ValueError):
        fresh.apply_command(q[:-1], answers=9)  # refused: the targets in force stay those of 7
    assert fresh.state().command_tick == 7
    fresh.apply_command(q)  # targets that answer no state (a safe hold's)
    assert fresh.state().command_tick == -1
    fresh.apply_command(q, answers=3)
    fresh.reset()
    assert fresh.state().command_tick == -1


def test_targets_within_the_tolerance_are_clipped_onto_the_limit(fresh: Simulator):
    info = fresh.model_info()
    q = np.array(info.standing_q)
    knee = info.joint_names.index("leg_left_4_joint")
    q[knee] = info.joint_lower[knee] - 0.5 * fresh.cfg.joint_limit_tolerance
    fresh.apply_command(q)
    assert fresh.q_target[knee] == info.joint_lower[knee]


@pytest.mark.parametrize("pos", [[1.0, 2.0], [np.nan, 0.0, 0.8], [0.0, np.inf, 0.0]])
def test_bad_leader_targets_are_refused(fresh: Simulator, pos):
    before = fresh.state()
    with pytest.raises(ValueError, match="leader target"):
        fresh.set_leader_target(pos, grip=True)
    _assert_identical(before, fresh.state())


# ------------------------------------------------------------------------------- reporting


def test_peak_torque_ratio_tracks_the_servo_excess(fresh: Simulator):
    assert fresh.state().peak_torque_ratio == 0.0
    fresh.step_control()
    first = fresh.state().peak_torque_ratio
    d = fresh.data
    ratio_now = float(np.max(np.abs(d.actuator_force) / np.array(fresh.model_info().effort_limits)))
    assert first == pytest.approx(ratio_now)
    run(fresh, 0.5)
    assert fresh.state().peak_torque_ratio >= first


def test_p99_torque_ratio_is_the_99th_percentile_of_the_ticks_max_ratio(fresh: Simulator):
    """Each tick's max over joints of |actuator force| / effort, read after the tick, against
    numpy: within one of the 10 000 histogram bins over [0, torque_scale], and never above the peak."""
    effort = np.array(fresh.model_info().effort_limits)
    assert fresh.state().p99_torque_ratio == 0.0
    fresh.set_leader_target(np.array(fresh.model_info().leader_handle_pos) + [0.1, 0.0, 0.0], grip=True)
    ratios = []
    for _ in range(300):
        fresh.step_control()
        ratios.append(float(np.max(np.abs(fresh.data.actuator_force) / effort)))
    s = fresh.state()
    bin_width = fresh.cfg.actuator.torque_scale / 10_000
    expected = float(np.percentile(ratios, 99, method="inverted_cdf"))
    assert expected - 1e-12 <= s.p99_torque_ratio <= expected + bin_width + 1e-12
    assert s.p99_torque_ratio <= s.peak_torque_ratio
    fresh.reset()
    assert fresh.state().p99_torque_ratio == 0.0


def test_state_holds_copies(fresh: Simulator):
    s = fresh.state()
    q, base, w = s.q.copy(), s.base_pos.copy(), s.wrench_left.copy()
    fresh.set_leader_target(np.array(fresh.model_info().leader_handle_pos) + [0.2, 0, 0], grip=True)
    run(fresh, 0.2)
    assert np.array_equal(s.q, q) and np.array_equal(s.base_pos, base) and np.array_equal(s.wrench_left, w)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.tick = 3  # type: ignore[misc]


def test_a_snapshot_is_the_state_of_its_tick_whenever_it_is_read(fresh: Simulator):
    """The service reads snapshots on its publishing thread while the next steps run."""
    fresh.set_leader_target(np.array(fresh.model_info().leader_handle_pos) + [0.2, 0, 0], grip=True)
    run(fresh, 0.3)
    raw, expected = fresh.snapshot(), fresh.state()
    run(fresh, 0.2)
    late = fresh.state_of(raw)
    again = fresh.state_of(raw)  # reading a snapshot leaves it as it was
    assert late.tick == expected.tick and fresh.tick > expected.tick
    for f in dataclasses.fields(expected):
        a, b, c = getattr(late, f.name), getattr(expected, f.name), getattr(again, f.name)
        assert np.array_equal(a, b) and np.array_equal(c, b), f.name


def test_feet_contact_is_the_sole_load(fresh: Simulator):
    """Standing: both soles loaded, about the robot's and half the beam's weight; lifted: none."""
    run(fresh, 0.2)
    s = fresh.state()
    assert s.feet_contact == (True, True)
    sd = fresh.data.sensordata
    load = sum(float(sd[fresh.index.sole_touch_adr[i]]) for i in (0, 1))
    robot_weight = float(fresh.model.body_subtreemass[1]) * fresh.cfg.gravity  # world body's first child
    assert load > 0.8 * robot_weight
    d = fresh.data
    d.qpos[fresh.index.base_qpos_adr + 2] += 0.05  # the whole robot 5 cm up: the soles leave the floor
    mujoco.mj_forward(fresh.model, d)
    fresh.step_control()
    assert fresh.state().feet_contact == (False, False)


def test_sensor_noise_and_bias_are_seeded():
    noise = SensorNoiseCfg(force_std=0.5, torque_std=0.05, force_bias=(1.0, 0.0, -2.0), seed=7)
    clean = Simulator()
    noisy = Simulator(SimCfg(noise=noise))
    n = 200
    diffs = []
    for _ in range(n):
        diffs.append(noisy.state().wrench_left - clean.state().wrench_left)
    diffs = np.array(diffs)
    # Mean = bias within 4 standard errors; spread = the configured std.
    assert diffs[:, :3].mean(axis=0) == pytest.approx([1.0, 0.0, -2.0], abs=4 * 0.5 / math.sqrt(n))
    assert diffs[:, :3].std(axis=0) == pytest.approx([0.5] * 3, rel=0.2)
    assert diffs[:, 3:].std(axis=0) == pytest.approx([0.05] * 3, rel=0.2)
    first = noisy.state().wrench_left
    noisy.reset()
    again = [noisy.state().wrench_left for _ in range(n + 1)][-1]
    assert np.array_equal(first, again)  # the seed is re-applied by reset()


def test_config_refuses_a_control_tick_that_is_not_whole_physics_steps():
    with pytest.raises(ValueError, match="dt_control"):
        SimCfg(dt_physics=0.002, dt_control=0.005)
    SimCfg(dt_physics=0.001, dt_control=0.005)
