"""End to end: `cocarry experiment paper --short` starts the services in lockstep, runs the paper's
task with the proactive and the passive follower, and writes both reports and the comparison.

The paper's goals (CVP fit r >= 0.99, detection delays < 0.5 s, leader effort halved) are reported
in comparison.json, not asserted here: the test checks that the experiment measures them."""

from __future__ import annotations

import json
import subprocess

import pytest
from conftest import REPO

from services.processes import cocarry_argv

pytestmark = pytest.mark.e2e


def test_experiment_paper_short_writes_reports_and_comparison(tmp_path):
    out = tmp_path / "exp"
    proc = subprocess.run(cocarry_argv("experiment", "paper", "--short", "--out", str(out)),
                          cwd=REPO, capture_output=True, text=True, timeout=420)
    assert proc.returncode == 0, proc.stderr[-4000:] + (out / "services.log").read_text()[-4000:]
    assert "proactive vs passive follower" in proc.stdout
    c = json.loads((out / "comparison.json").read_text())
    for mode in ("follower", "passive"):
        m = json.loads((out / mode / "metrics.json").read_text())
        assert m["mode"] == mode
        assert m["missing_ticks"] == {"sim/state": 0, "controller/telemetry": 0}  # lockstep: no gap
        # the leader did the paper's task: forward, back (a four-CVP fit with V1 > 0 > V2)
        fit = m["cvp_fit_beam"]
        assert fit["V1"] > 0.03 and fit["V2"] < -0.03
        assert m["leader_onsets_s"]["start"] is not None and m["leader_onsets_s"]["move_back"] is not None
        for fig in ("fig5_trajectories.png", "fig6_velocities.png", "fig7_forces.png", "paths_top.png"):
            assert (out / mode / fig).stat().st_size > 10_000
        assert (out / f"{mode}.mcap").stat().st_size > 0
    follower = json.loads((out / "follower" / "metrics.json").read_text())
    assert follower["fsm_detections_s"]["start"] is not None  # the proactive FSM saw the start
    assert c["proactive"]["leader_rms_N"] > 0 and c["passive"]["leader_rms_N"] > 0
    assert c["rms_ratio_proactive_over_passive"] == pytest.approx(
        c["proactive"]["leader_rms_N"] / c["passive"]["leader_rms_N"])
    assert set(c["goals"]) == {"cvp_fit_r >= 0.99", "detection delays < 0.5 s", "leader RMS force ratio <= 0.5"}
