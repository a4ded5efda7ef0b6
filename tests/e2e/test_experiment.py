"""End to end: `cocarry experiment paper --short --profiles hit` starts the services in lockstep,
runs the paper's task and the `hit` profile with the proactive and the passive follower, and
writes every run's report and the comparison; a second experiment writes the same figures, and a
run exported to the Foxglove form gives the same report.

The paper's goals (CVP fit r >= 0.99, detection delays < 0.5 s, leader effort halved) are reported
in comparison.json, not asserted here: the test checks that the experiment measures them."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from conftest import REPO
from mcap.reader import make_reader

from services.processes import cocarry_argv
from tools import report as rp

pytestmark = pytest.mark.e2e


def experiment(out: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run(cocarry_argv("experiment", "paper", "--short", "--profiles", "hit", "--out", str(out)),
                          cwd=REPO, capture_output=True, text=True, timeout=420)
    assert proc.returncode == 0, proc.stderr[-4000:] + (out / "services.log").read_text()[-4000:]
    return proc


@pytest.fixture(scope="module")
def first(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("experiment") / "A"
    return out, experiment(out)


def test_experiment_paper_short_writes_reports_and_comparison(first):
    out, proc = first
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
        # the run is the profile, from tick 0 to its end
        assert m["t_first_s"] == 0.0 and m["duration_s"] == pytest.approx(c["profile"]["duration_s"], abs=0.011)
        assert 0.0 < m["p99_torque_ratio"] <= m["peak_torque_ratio"] <= 1.0 + 1e-9  # Talos's clamp
        for fig in ("fig5_trajectories.png", "fig6_velocities.png", "fig7_forces.png", "paths_top.png"):
            assert (out / mode / fig).stat().st_size > 10_000
        assert (out / f"{mode}.mcap").stat().st_size > 0
        assert (out / f"hit-{mode}" / "metrics.json").is_file() and (out / f"hit-{mode}.mcap").stat().st_size > 0
    follower = json.loads((out / "follower" / "metrics.json").read_text())
    assert follower["fsm_detections_s"]["start"] is not None  # the proactive FSM saw the start
    assert c["proactive"]["leader_rms_N"] > 0 and c["passive"]["leader_rms_N"] > 0
    assert c["rms_ratio_proactive_over_passive"] == pytest.approx(
        c["proactive"]["leader_rms_N"] / c["passive"]["leader_rms_N"])
    assert set(c["goals"]) == {"cvp_fit_r >= 0.99", "detection delays < 0.5 s", "leader RMS force ratio <= 0.5"}
    # one entry per profile and follower, both followers of a profile over the same span
    assert [(e["profile"], e["follower"]) for e in c["runs"]] == [
        ("paper", "proactive"), ("paper", "passive"), ("hit", "proactive"), ("hit", "passive")]
    for name in ("paper", "hit"):
        pro, pas = (e for e in c["runs"] if e["profile"] == name)
        assert pro["span_s"] == pas["span_s"] == c["profiles"][name]["span_s"]
        if not (pro["fell"] or pas["fell"]):
            assert c["profiles"][name]["span_s"][1] == pytest.approx(c["profiles"][name]["duration_s"], abs=0.011)
    for name, follower in ((n, f) for n in ("paper", "hit") for f in ("proactive", "passive")):
        assert re.search(rf"^{name} +{follower} ", proc.stdout, re.MULTILINE), (name, follower)


def test_a_second_experiment_writes_the_same_figures(first, tmp_path):
    """Lockstep with a scripted leader is deterministic: every figure of comparison.json, to the bit."""
    out_a, _ = first
    out_b = tmp_path / "B"
    experiment(out_b)
    a, b = (json.loads((o / "comparison.json").read_text()) for o in (out_a, out_b))
    assert a == b
    for name in ("follower", "passive", "hit-follower", "hit-passive"):
        ma, mb = (json.loads((o / name / "metrics.json").read_text()) for o in (out_a, out_b))
        for m in (ma, mb):
            del m["recording"], m["messages"]  # the file's path; paused states republished at wall-clock rate
        assert ma == mb, name


def test_a_run_exported_to_the_foxglove_form_gives_the_same_report(first, tmp_path):
    """A real run's recording (paused states before the reset, the leader, the commands), exported
    to the form Foxglove opens, is analysed by the report to the same figures, to the bit."""
    out, _ = first
    src = out / "follower.mcap"
    dst = tmp_path / "follower-foxglove.mcap"
    proc = subprocess.run(cocarry_argv("export", str(src), str(dst)), cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    with open(dst, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    own = json.loads((out / "follower" / "metrics.json").read_text())
    t_end = own["t_first_s"] + own["duration_s"]
    a, b = (rp.analyse(rp.until(rp.load_run(p), t_end)) for p in (src, dst))
    for m in (a, b):
        del m["recording"]
    assert a == b


@pytest.mark.parametrize("mode", ["follower", "passive"])
def test_the_sweeps_in_process_trial_gives_the_experiments_lockstep_figures(first, mode):
    # The experiment's services in lockstep and a sweep's trial in one process (`cocarry sweep`,
    # tools.inprocess.closed_loop) step the same cores with the same inputs on the same ticks: the
    # leader's target at each state's time, the controller's answer to that state, the same
    # seed. Their figures are the same run's; only the wire's rounding of nothing (msgpack
    # carries float64) could part them.
    from tools.sweep.spec import Trial
    from tools.sweep.trial import row

    out, _ = first
    lockstep = json.loads((out / mode / "metrics.json").read_text())
    trial = row(Trial(0, 0, (("carry.mode", mode), ("task.profile", "paper"), ("task.lead.short", True))))
    assert trial["status"] == "ok", trial["reason"]
    motion = lockstep["leader_force_x"]["motion"]
    assert trial["leader_rms_N"] == pytest.approx(motion["rms"], rel=1e-9)
    assert trial["leader_peak_N"] == pytest.approx(motion["peak"], rel=1e-9)
    assert trial["cvp_fit_r"] == pytest.approx(lockstep["cvp_fit_beam"]["r"], rel=1e-9)
    for name in ("start", "move_back", "stop"):
        assert trial[f"delay_{name}_s"] == pytest.approx(lockstep["detection_delays_s"][name], abs=1e-9), name
