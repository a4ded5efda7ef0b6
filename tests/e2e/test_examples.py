"""End to end: every script in examples/ runs against the real services (`cocarry up --headless
--lockstep`) and does what its docstring says; `cocarry lead`, `record` and `report` work together
from the command line."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, cocarry, free_port, stop, wait_port

from protocol.client import RigClient
from protocol.session import ZenohCfg
from services.processes import cocarry_argv
from tools.record import decode_messages

pytestmark = pytest.mark.e2e
EXAMPLES = sorted((REPO / "examples").glob("*.py"))


@pytest.fixture(scope="module")
def rig():
    """The services in lockstep on a fresh port and rig; yields (endpoint, rig)."""
    port = free_port()
    endpoint, name = f"tcp/127.0.0.1:{port}", f"e2e-examples-{port}"
    proc = cocarry("up", "--headless", "--lockstep", "--rig", name, "--listen", endpoint)
    try:
        wait_port(port, timeout=30.0)
        with RigClient(name, ZenohCfg(connect=(endpoint,))) as c:
            c.wait_alive(["sim", "controller"], timeout=120.0)
        yield endpoint, name
    finally:
        assert stop(proc, timeout=30.0) == 0


def run_example(path: Path, endpoint: str, rig: str, *extra: str, timeout: float = 90.0) -> str:
    out = subprocess.run([sys.executable, str(path), "--connect", endpoint, "--rig", rig, *extra],
                         cwd=REPO, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr + out.stdout
    return out.stdout


def reset(endpoint: str, rig: str) -> None:
    with RigClient(rig, ZenohCfg(connect=(endpoint,))) as c:
        assert c.reset()


def test_every_example_opens_with_a_docstring_and_takes_the_common_flags():
    assert {p.name for p in EXAMPLES} >= {"push_and_hold.py", "switch_modes.py", "record_states.py", "side_step.py"}
    for p in EXAMPLES:
        text = p.read_text()
        assert text.startswith('"""'), f"{p.name} must open with a docstring saying what it shows"
        for flag in ("--connect", "--rig", "--duration"):
            assert flag in text, f"{p.name} lacks {flag}"


def test_push_and_hold_moves_the_beam_forward(rig):
    endpoint, name = rig
    reset(endpoint, name)
    out = run_example(REPO / "examples/push_and_hold.py", endpoint, name, "--duration", "5", "--distance", "0.15")
    moved = float(out.split("beam moved ")[1].split(" m")[0])
    # the robot follows a push: the beam moves forward, by a good part of the hand's 15 cm
    assert 0.03 < moved < 0.3, out
    assert "fallen False" in out


def test_side_step_is_followed_by_side_stepping(rig):
    endpoint, name = rig
    reset(endpoint, name)
    out = run_example(REPO / "examples/side_step.py", endpoint, name, "--duration", "10", "--distance", "0.3")
    beam = float(out.split("beam moved y ")[1].split(" m")[0])
    base = float(out.split("base moved y ")[1].split(" m")[0])
    # the beam's leader end is carried most of the hand's 0.3 m (the robot does not hold it back),
    # and the body steps to the left: more than the 2-3 cm a walking sway moves it
    assert beam > 0.5 * 0.3, out
    assert base > 0.05, out
    assert "planar True" in out and "fallen False" in out


def test_switch_modes_is_confirmed_by_the_reply_and_the_telemetry(rig):
    endpoint, name = rig
    out = run_example(REPO / "examples/switch_modes.py", endpoint, name, "--duration", "0.5")
    assert "set passive: reply passive, telemetry reports passive" in out
    assert "set follower: reply follower, telemetry reports follower" in out


def test_record_states_writes_every_tick(rig, tmp_path):
    endpoint, name = rig
    csv_path = tmp_path / "states.csv"
    out = run_example(REPO / "examples/record_states.py", endpoint, name, "--duration", "2", "--out", str(csv_path))
    assert "missing ticks: 0" in out, out
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) > 50
    ticks = [int(r["tick"]) for r in rows]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))


def test_lead_record_and_report_from_the_command_line(rig, tmp_path):
    """A user's session: record, lead the `hit` profile to its end, stop, report."""
    endpoint, name = rig
    reset(endpoint, name)
    mcap = tmp_path / "hit.mcap"
    rec = cocarry("record", str(mcap), "--rig", name, "--connect", endpoint, stderr=subprocess.PIPE)
    try:
        line = ""
        while "first message received" not in line:
            line = rec.stderr.readline().decode()
            assert line, "cocarry record exited before receiving anything"
        lead = cocarry("lead", "hit", "--rig", name, "--connect", endpoint, "--hold-start", "1",
                       "--hold-end", "2", "--quiet")
        assert lead.wait(timeout=120) == 0  # ends by itself at the profile's end
    finally:
        assert stop(rec) == 0
    suffixes = {s for s, _, _ in decode_messages(mcap)}
    assert {"sim/state", "controller/telemetry", "leader/hand", "robot/command"} <= suffixes
    report_dir = tmp_path / "report"
    out = subprocess.run(cocarry_argv("report", str(mcap), "--out", str(report_dir)),
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    m = json.loads((report_dir / "metrics.json").read_text())
    assert m["missing_ticks"] == {"sim/state": 0, "controller/telemetry": 0}  # lockstep: no gap
    assert m["leader_force_x"]["whole"]["peak"] > 1.0  # the push was felt
    for fig in ("fig5_trajectories.png", "fig6_velocities.png", "fig7_forces.png", "paths_top.png"):
        assert (report_dir / fig).stat().st_size > 10_000
