"""`cocarry report`'s top view and planar metrics, from small recordings written as `cocarry record`
writes them: the leader's hand path, the robot's path with its heading every 0.5 s and the
footprints it stood on; a planar run's leader force is |F| on the plane, a 1-DoF run's stays along x.

The recordings are synthetic, so every expected figure is known in closed form: the robot turns at a
constant rate (its heading at each arrow is ω t), the leader pulls with a constant (3, 4) N (|F| =
5 N) while it moves, and the stance foot changes every second (one footprint per step). The report's
motion window runs from the leader's start to 1 s after it stops, so a force F over the 4 s of motion
has an RMS of F sqrt(4 / 5) there.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from protocol.codec import encode
from protocol.keys import RigKeys
from protocol.messages import ControllerTelemetry, SimState, Support
from tools import report as rp
from tools.record import McapSink

DT = 0.005  # [s] the control tick
DURATION = 6.0  # [s]
OMEGA = 0.1  # [rad/s] the robot's turning rate
MOVE = (1.0, 5.0)  # [s] the leader moves between these times
V_LEAD = 0.2  # [m/s] its speed
STEP = 1.0  # [s] a stance phase
IN_MOTION = math.sqrt((MOVE[1] - MOVE[0]) / (MOVE[1] - MOVE[0] + 1.0))  # RMS / F over the motion window


def leader_xy(t: float, planar: bool) -> tuple[float, float]:
    """Forward, then (planar) to the left: an L walked at V_LEAD, offsets from (2, 0)."""
    s = V_LEAD * min(max(t - MOVE[0], 0.0), MOVE[1] - MOVE[0])  # [m] along the path
    if not planar:
        return 2.0 + s, 0.0
    return 2.0 + min(s, 0.4), max(s - 0.4, 0.0)


def stance(t: float) -> Support:
    k = int(t // STEP)
    return Support(x=0.15 * k, y=0.1 if k % 2 else -0.1, yaw=OMEGA * STEP * k, side="left" if k % 2 else "right")


def write_recording(path: Path, planar: bool) -> None:
    keys = RigKeys("toprig")
    with path.open("wb") as f:
        sink = McapSink(f, "toprig")
        for tick in range(round(DURATION / DT) + 1):
            t = tick * DT
            yaw = OMEGA * t
            moving = MOVE[0] <= t <= MOVE[1]
            lx, ly = leader_xy(t, planar)
            state = SimState(
                t=t, tick=tick, base_pos=(0.05 * t, 0.01 * t, 1.0),
                base_quat=(math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)),
                q=(0.0,) * 32, dq=(0.0,) * 32, beam_pos=(lx - 0.8, ly, 0.9), beam_quat=(1.0, 0.0, 0.0, 0.0),
                beam_vel=(0.0,) * 6, wrench_left=(0.0,) * 6, wrench_right=(0.0,) * 6,
                leader_force=(3.0, 4.0, 0.0) if moving else (0.0, 0.0, 0.0),
                leader_target=(lx, ly, 0.9), leader_active=True, feet_contact=(True, True), fallen=False,
            )
            nxt = stance(t + STEP)
            tel = ControllerTelemetry(t=t, tick=tick, mode="follower", fsm="0", x=0.0, x_d=0.0, x_0=0.0, X=0.0,
                                      xdot=0.0, v_d=0.0, V=0.0, F=0.0, F_passive=0.0, cycle_ms=0.1,
                                      supports=(stance(t), nxt))
            for key, msg in ((keys.sim_state, state), (keys.key("controller/telemetry"), tel)):
                sink.write(key, encode(msg), round(t * 1e9))
        sink.close()


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("top")
    out = {}
    for name, planar in (("planar", True), ("axial", False)):
        out[name] = folder / f"{name}.mcap"
        write_recording(out[name], planar)
    return out


def test_the_top_view_draws_the_heading_every_half_second_and_each_footprint_once(recordings):
    view = rp.top_view(rp.load_run(recordings["planar"]))
    assert np.allclose(np.diff(view.heading_t), 0.5, atol=DT)
    assert view.heading_t[0] == 0.0 and view.heading_t[-1] == pytest.approx(DURATION, abs=DT)
    assert np.allclose(view.heading_yaw, OMEGA * view.heading_t, atol=1e-6)
    assert np.allclose(view.heading_xy, np.stack([0.05 * view.heading_t, 0.01 * view.heading_t], 1), atol=1e-9)
    # the stance foot of each step of the 6 s, and the last tick's planned one
    expected = {(round(0.15 * k, 3), k % 2 == 1) for k in range(int(DURATION / STEP) + 2)}
    assert {(round(x, 3), side == "left") for x, _, _, side in view.footprints} == expected
    assert view.leader is not None
    assert view.leader[-1] == pytest.approx(leader_xy(DURATION, True))


def test_report_writes_the_top_view_and_planar_force_of_a_planar_run(recordings, tmp_path):
    m, files = rp.report(recordings["planar"], tmp_path / "planar")
    top = tmp_path / "planar" / "paths_top.png"
    assert top in files and top.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert m["planar"]
    # the leader moves from 1 s to 5 s at 0.2 m/s along an L; its speed on the plane gives the start
    assert m["leader_onsets_s"]["start"] == pytest.approx(MOVE[0], abs=0.05)
    plane = m["leader_force_plane"]["motion"]
    assert plane["rms"] == pytest.approx(5.0 * IN_MOTION, rel=0.01)  # |(3, 4)| N
    assert plane["peak"] == pytest.approx(5.0)
    assert "leader |force| in the plane in motion: RMS / peak" in rp.table(m)


def test_a_one_dof_run_keeps_its_figures_along_x_and_still_has_a_top_view(recordings, tmp_path):
    m, files = rp.report(recordings["axial"], tmp_path / "axial")
    assert tmp_path / "axial" / "paths_top.png" in files
    assert not m["planar"]
    run = rp.load_run(recordings["axial"])
    t0, t1 = m["leader_force_x"]["motion_window_s"]
    along_x = rp.mt.force_stats(run.s_t, run.leader_force[:, 0], run.beam_vel[:, 0], t0, t1)
    assert m["leader_force_x"]["motion"]["rms"] == pytest.approx(along_x.rms)  # |Fx|: 3 N
    assert along_x.rms == pytest.approx(3.0 * IN_MOTION, rel=0.01)
    assert "in the plane" not in rp.table(m)
