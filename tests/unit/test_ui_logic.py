"""The web UI's pure parts, without a browser or services: who holds the handle and what is sent,
the plots' FSM markers, the latency echo, the parameter order, the URDF kinematics.

(These are unit tests; they live here because the UI's tests are confined to tests/e2e/test_ui_*.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.messages import FSM_STATES, ControllerTelemetry
from web_ui.health import Latency, TickRate
from web_ui.history import FIGURES, MARKER_Y, History
from web_ui.leader import DRAG, HOLD, HandleArbiter, MoveGizmo, Publish, Refuse
from web_ui.panel import ModeShown, param_order

HOME = (2.0, 0.0, 0.9)


def test_first_tab_to_drag_owns_the_handle_until_its_drag_ends() -> None:
    arb = HandleArbiter(HOME, hold_period=0.05)
    [p] = arb.drag(1, "start", (2.1, 0.0, 0.9), t=10.0)
    assert isinstance(p, Publish) and p.kind == DRAG and p.t == 10.0 and p.pos == (2.1, 0.0, 0.9)
    [r] = arb.drag(2, "start", (1.0, 0.0, 0.9), t=10.1)
    assert isinstance(r, Refuse) and r.client_id == 2 and r.pos == (2.1, 0.0, 0.9)
    [r] = arb.drag(2, "update", (1.0, 0.0, 0.9), t=10.2)
    assert isinstance(r, Refuse)
    assert arb.drag(2, "end", (1.0, 0.0, 0.9), t=10.3) == [Refuse(2, (2.1, 0.0, 0.9), r.reason)]
    arb.drag(1, "end", (2.2, 0.0, 0.9), t=10.4)
    assert arb.owner is None and arb.holder == 1
    [p] = arb.drag(2, "start", (2.3, 0.0, 0.9), t=11.0)  # released: another tab may take over
    assert isinstance(p, Publish) and arb.holder == 2


def test_a_held_target_is_resent_until_the_holder_disconnects() -> None:
    arb = HandleArbiter(HOME, hold_period=0.05)
    assert arb.tick(0.0) == []  # nobody holds it: nothing is sent
    arb.drag(7, "start", (2.1, 0.0, 0.9), t=1.0)
    arb.drag(7, "end", (2.1, 0.0, 0.9), t=1.0)
    sent = [a for k in range(1, 41) for a in arb.tick(1.0 + 0.0125 * k)]  # 0.5 s of 80 Hz ticks
    assert len(sent) / 0.5 >= 1.0 / 0.05 * 0.9
    assert all(isinstance(a, Publish) and a.kind == HOLD and a.pos == (2.1, 0.0, 0.9) for a in sent)
    arb.disconnect(3)  # someone else leaving changes nothing
    assert arb.tick(2.0)
    arb.disconnect(7)
    assert arb.tick(3.0) == []


def test_grip_is_sent_with_the_target_and_reset_moves_the_handle_home() -> None:
    arb = HandleArbiter(HOME)
    arb.drag(1, "start", (2.1, 0.0, 0.9), t=1.0)
    [p] = arb.set_grip(1, False, t=1.1)
    assert p.grip is False and p.pos == (2.1, 0.0, 0.9)
    assert arb.tick(2.0)[0].grip is False
    [m] = arb.home(HOME)
    assert m == MoveGizmo(HOME) and arb.holder is None and arb.tick(3.0) == []


def test_an_unheld_gizmo_follows_the_simulated_hand_after_a_reset() -> None:
    arb = HandleArbiter(HOME)
    assert arb.follow((2.01, 0.0, 0.9), t=5.0) == []  # within tolerance
    assert arb.follow((1.5, 0.0, 0.9), t=5.0) == [MoveGizmo((1.5, 0.0, 0.9))]
    arb.drag(1, "start", (2.1, 0.0, 0.9), t=6.0)
    assert arb.follow((1.0, 0.0, 0.9), t=6.1) == []  # held: the person's target wins


def _tel(t: float, fsm: str, x: float = 0.0) -> ControllerTelemetry:
    return ControllerTelemetry(t=t, tick=int(t * 100), mode="follower", fsm=fsm, x=x, x_d=x, x_0=x, X=x, xdot=0.1,
                               v_d=0.1, V=0.1, F=1.0, F_passive=-1.0, cycle_ms=0.5)


def test_fsm_switches_are_full_height_markers_whose_joins_are_clipped() -> None:
    h = History(window=20.0, min_dt=0.02)
    states = ["0"] * 100 + ["TV"] * 100 + ["V"] * 100 + ["TV"] * 100
    for k, s in enumerate(states):
        h.add(_tel(0.01 * k, s, x=0.01 * k))
    assert [st for _, st in h.switches] == ["TV", "V", "TV"]
    data = h.chart(FIGURES[0])
    x, signals, markers = data[0], data[1:5], data[5:]
    assert len(markers) == len(FSM_STATES) and all(len(c) == len(x) for c in data)
    assert np.all(np.diff(x) >= 0)
    tv = markers[FSM_STATES.index("TV")]
    vals = tv[~np.isnan(tv)]
    # two switches into TV: (+Y, -Y) then (-Y, +Y): each a vertical line, the join at -Y is off-scale
    assert list(vals) == [MARKER_Y, -MARKER_Y, -MARKER_Y, MARKER_Y]
    assert np.allclose(x[~np.isnan(tv)], [1.0, 1.0, 3.0, 3.0])
    assert np.all(np.isnan(signals[0][~np.isnan(tv)]))  # other series have no sample at a marker


def test_history_keeps_the_window_and_restarts_when_time_goes_back() -> None:
    h = History(window=2.0, min_dt=0.02)
    for k in range(500):
        h.add(_tel(0.01 * k, "0"))
    x = h.chart(FIGURES[2], max_points=50)[0]
    assert x[-1] - x[0] <= 2.0 + 1e-9 and len(x) <= 52
    h.add(_tel(0.0, "0"))
    assert len(h) == 1 and h.restarts == 1


def test_latency_is_measured_when_a_sent_stamp_first_comes_back() -> None:
    lat = Latency()
    lat.sent(100.0, DRAG)
    assert lat.seen(99.0, arrival=100.001) is None  # a stamp we did not send
    assert math.isclose(lat.seen(100.0, arrival=100.012), 0.012)
    assert lat.seen(100.0, arrival=100.050) is None  # the same stamp again
    assert lat.stats_ms(DRAG)["n"] == 1


def test_tick_rate_and_restart_detection() -> None:
    r = TickRate(window=2.0)
    for k in range(200):
        assert not r.add(tick=k, sim_t=0.005 * k, wall=0.005 * k)
    assert math.isclose(r.rate(), 200.0, rel_tol=1e-6)
    last_wall = r._q[-1][0]
    assert r.rate(now=last_wall + 0.5 * r.window) == r.rate()
    assert r.rate(now=last_wall + 1.5 * r.window) == 0.0  # the simulator went quiet
    assert r.add(tick=0, sim_t=0.0, wall=1.5)


def test_paper_parameters_come_first() -> None:
    names = ["zmp_margin", "V_default", "k_xy", "T", "b_z", "follower.T", "m_default", "b_xy", "k_z"]
    ordered = sorted(names, key=param_order)
    assert ordered[:4] == ["k_xy", "k_z", "b_xy", "b_z"]
    assert ordered[-1] == "zmp_margin" and ordered.index("V_default") < ordered.index("zmp_margin")


def test_kinematics_agree_with_yourdfpy() -> None:
    import yourdfpy

    from robot.description import load_description
    from web_ui.kinematics import Kinematics, quat_to_matrix

    urdf = yourdfpy.URDF.load(str(load_description().urdf_path), build_scene_graph=True, load_meshes=False)
    kin = Kinematics.from_yourdfpy(urdf)
    q = np.random.default_rng(0).uniform(-0.5, 0.5, len(kin.joint_order))
    urdf.update_cfg(q)
    for link in ("left_hand", "right_hand"):
        assert np.allclose(kin.link_pose(link, q), urdf.get_transform(link, "base_link"), atol=1e-9)
    for joint, quat in zip(kin.revolute, kin.revolute_quats(q), strict=True):
        assert np.allclose(quat_to_matrix(quat), urdf.get_transform(joint.child, joint.parent)[:3, :3], atol=1e-9)


def test_the_scene_poses_each_revolute_joint_through_the_node_viser_draws_it_with() -> None:
    import viser
    import yourdfpy
    from viser.extras import ViserUrdf

    from robot.description import load_description
    from tests.conftest import free_port
    from web_ui.kinematics import Kinematics
    from web_ui.scene import ROBOT_ROOT, joint_frame

    urdf = yourdfpy.URDF.load(str(load_description().urdf_path), build_scene_graph=True, load_meshes=False)
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        drawn = ViserUrdf(server, urdf, root_node_name=ROBOT_ROOT)
        kin = Kinematics.from_yourdfpy(urdf)
        frames = [joint_frame(server, urdf, j.child) for j in kin.revolute]
        assert len({id(f) for f in frames}) == len(frames) == len(kin.revolute)
        # viser's own posing path moves exactly the nodes the scene poses, by the same rotations
        q = np.random.default_rng(1).uniform(-0.5, 0.5, len(kin.joint_order))
        drawn.update_cfg(q)
        for frame, quat in zip(frames, kin.revolute_quats(q), strict=True):
            assert abs(float(np.dot(frame.wxyz, quat))) == pytest.approx(1.0, abs=1e-9)
    finally:
        server.stop()


def test_the_mode_selector_keeps_a_fresh_choice_and_follows_telemetry_after_the_grace() -> None:
    m = ModeShown("follower", grace=2.0)
    # the selector already reads "passive" (viser set it) but the callback has not been handled:
    # telemetry still saying follower must not revert it, since the panel never showed passive
    assert m.follow("follower", now=10.0) is None
    m.chosen("passive", now=10.0)
    assert m.follow("follower", now=11.0) is None  # the controller has not switched yet
    assert m.follow("passive", now=11.5) is None  # confirmed
    assert m.follow("passive", now=30.0) is None
    # changed elsewhere (the CLI): shown once the grace since the last choice is over
    assert m.follow("leader", now=31.0) == "leader"
    assert m.follow("leader", now=31.1) is None
    # a refused choice: telemetry keeps the old mode, and the selector goes back after the grace
    m.chosen("standalone", now=40.0)
    assert m.follow("leader", now=41.0) is None
    assert m.follow("leader", now=42.5) == "leader"
    m.shown("follower")  # a query's answer put into the selector
    assert m.follow("follower", now=50.0) is None
