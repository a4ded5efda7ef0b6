"""Faults injected into a real rig (`cocarry up --headless`, real time), each by SIGKILL of a
process by its pid, and what a user must see afterwards.

- The controller killed mid-step (one foot in the air): the robot does not fall while no
  controller runs (the simulator's safe hold), `cocarry up` restarts the controller, which takes
  the robot over from the live state within `BACK_WITHIN`, and following resumes: the body walks
  at least `MIN_WALK` while the leader moves on. The leader holds still while the robot does not
  answer, as a person would: frozen, the robot would otherwise be dragged by the leader's arm
  (350 N/m).
- The simulator killed: the controller says it lost the simulator, stops commanding, and starts
  afresh with the restarted one (its ticks back at 0), without being restarted itself.
- The router killed: it is restarted; the simulator and controller run on (same pids), and this
  test's client, a client of the router like `cocarry watch`, receives states and telemetry again
  without being restarted; so does a `cocarry record` running across it.
- The recorder killed: its file is readable up to at most its flush interval (0.5 s) before the
  kill, and `cocarry report` accepts it.
- The leader gone mid-move (`cocarry lead` killed): the simulator's leader holds still after
  250 ms, and the robot stops walking with it.

`MIN_WALK` = 0.2 m: the follower trails the leader by about a step (1.1-1.4 s, 0.2 m at 0.15 m/s);
8 s of leading at 0.15 m/s (1.2 m) less that lag and a walk start of about a second is well over it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from protocol.client import RigClient
from protocol.codec import decode
from protocol.messages import SimState
from services.processes import cocarry_argv
from tests.conftest import cocarry, stop
from tests.faults.conftest import BACK_WITHIN, Leader, Rig, Watcher, answers_since
from tools.record import read_messages

pytestmark = pytest.mark.e2e

MIN_WALK = 0.2  # [m]
LEAD_AFTER = 8.0  # [s]


def single_support(w: Watcher) -> bool:
    return (w.telemetry is not None and w.telemetry.walking and w.state is not None
            and sum(w.state.feet_contact) == 1)


def base_x(w: Watcher) -> float:
    assert w.state is not None
    return float(w.state.base_pos[0])


def test_controller_killed_mid_step_robot_stands_and_the_restarted_controller_walks_on(
        rig: Rig, watcher: Watcher, leader: Leader) -> None:
    for attempt in range(2):
        leader.walking = True
        watcher.wait("the robot in single support", single_support, 90.0)
        mark = rig.kill("controller")
        leader.walking = False
        t_kill = time.monotonic()
        rig.wait_for("controller killed by signal SIGKILL; restarting it", 10.0, since=mark)
        rig.wait_for("controller took over the robot at sim/state tick", BACK_WITHIN, since=mark)
        watcher.wait("telemetry of the restarted controller",
                     lambda w, t=t_kill: w.telemetry_wall > t + 0.5 and w.telemetry is not None, BACK_WITHIN)
        assert time.monotonic() - t_kill < BACK_WITHIN + 1.0
        x0 = base_x(watcher)
        leader.walking = True
        watcher.wait(f"the body walking {MIN_WALK} m after takeover {attempt + 1}",
                     lambda w, x=x0: base_x(w) - x >= MIN_WALK, LEAD_AFTER * 3)
    assert watcher.fallen_at is None


def test_simulator_killed_the_controller_stops_then_starts_afresh_with_the_new_one(
        rig: Rig, watcher: Watcher, leader: Leader) -> None:
    controller = rig.pid("controller")
    mark = rig.kill("sim")
    t_kill = time.monotonic()
    rig.wait_for("simulator lost", 10.0, since=mark)
    rig.wait_for("sim killed by signal SIGKILL; restarting it", 10.0, since=mark)
    watcher.wait("telemetry answering the restarted simulator", lambda w: answers_since(w, t_kill + 0.5), BACK_WITHIN)
    assert rig.pid("controller") == controller, "the controller was restarted instead of starting afresh"
    assert not any("controller killed" in line or "controller exited" in line for line in rig.lines[mark:])


def test_router_killed_is_restarted_and_services_and_clients_carry_on(
        rig: Rig, client: RigClient, watcher: Watcher, tmp_path) -> None:
    services = {name: rig.pid(name) for name in ("sim", "controller")}
    out = tmp_path / "across.mcap"
    recorder = cocarry("record", str(out), "--rig", rig.rig, "--connect", rig.endpoint, "--quiet")
    try:
        watcher.wait("the recorder's first flush", lambda w: out.exists() and out.stat().st_size > 4096, 60.0)
        mark = rig.kill("router")
        t_kill = time.monotonic()
        rig.wait_for("router killed by signal SIGKILL; restarting it", 10.0, since=mark)
        watcher.wait("states and telemetry through the restarted router",
                     lambda w: w.state_wall > t_kill + 1.0 and w.telemetry_wall > t_kill + 1.0, BACK_WITHIN)
        assert {"sim", "controller"} <= client.wait_alive(["sim", "controller"], timeout=BACK_WITHIN)
        assert {name: rig.pid(name) for name in services} == services
        time.sleep(2.0)  # two recorder flushes after the router is back
        wall_after = time.time_ns()
    finally:
        assert stop(recorder, timeout=30) == 0
    latest = max(r.log_time for r in read_messages(out) if r.key.endswith("/sim/state"))
    assert latest > wall_after - 1_000_000_000, "the recorder received nothing after the router came back"


def test_recorder_killed_leaves_a_file_read_to_its_last_flush_that_report_accepts(
        rig: Rig, watcher: Watcher, leader: Leader, tmp_path) -> None:
    out = tmp_path / "killed.mcap"
    recorder = cocarry("record", str(out), "--rig", rig.rig, "--connect", rig.endpoint, "--quiet")
    leader.walking = True
    time.sleep(6.0)
    assert watcher.fallen_at is None
    killed_ns = time.time_ns()
    os.kill(recorder.pid, signal.SIGKILL)
    recorder.wait(timeout=10)
    states = [r for r in read_messages(out) if r.key.endswith("/sim/state")]
    assert states, "nothing readable in the killed recorder's file"
    assert states[-1].log_time > killed_ns - 1_000_000_000, "more than a second lost"
    assert decode(states[-1].key, SimState, states[-1].payload).tick > 0
    report = subprocess.run(cocarry_argv("report", str(out), "--out", str(tmp_path / "report")),
                            capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr


def test_leader_gone_mid_move_holds_still_and_the_robot_stops(
        rig: Rig, watcher: Watcher, leader: Leader) -> None:
    leader.sending = False  # this test's leader is a `cocarry lead` process
    lead = cocarry("lead", "trapezoid", "--rig", rig.rig, "--connect", rig.endpoint, "--quiet",
                   "--distance", "3.0", "--speed", "0.15", "--hold-start", "0.5")
    try:
        watcher.wait("the robot walking after the leader", lambda w: w.telemetry is not None and w.telemetry.walking,
                     90.0)
        time.sleep(1.0)
        t_kill = time.monotonic()
        os.kill(lead.pid, signal.SIGKILL)
        lead.wait(timeout=10)
        watcher.wait("the simulator's report of a stale leader",
                     lambda w: w.reported("/leader/hand", "no leader/hand target for", t_kill), 10.0)
        watcher.wait("the robot standing", lambda w: w.telemetry is not None and not w.telemetry.walking, 30.0)
        x0 = base_x(watcher)
        time.sleep(3.0)
        assert abs(base_x(watcher) - x0) < 0.05, "the robot walked on after its leader was gone"
    finally:
        if lead.poll() is None:
            stop(lead)
    assert watcher.fallen_at is None
