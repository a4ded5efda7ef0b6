"""End to end: `cocarry sweep` on its worker pool, stopped with Ctrl-C (SIGINT to its process
group) after its first trial, exits 130 with the finished trials in its ledger and its table
written; the same command then runs only the trials left and writes the whole table."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
from conftest import REPO

from services.processes import cocarry_argv, interrupt, spawn
from tools.sweep.results import RESULTS, read_table
from tools.sweep.runner import LEDGER

pytestmark = pytest.mark.e2e

SPEC = """\
name: cli
seed: 1
fixed: {profile: hit, lead.hold_start: 0.5, lead.hold_end: 1.0}
params:
  mode: [follower, passive]
  k_xy: [30, 60]
"""


def ledger_keys(out: Path) -> list[str]:
    path = out / LEDGER
    return [json.loads(line)["key"] for line in path.read_text().splitlines()] if path.exists() else []


def test_ctrl_c_keeps_the_finished_trials_and_the_same_command_runs_only_the_rest(tmp_path: Path):
    spec, out = tmp_path / "spec.yaml", tmp_path / "out"
    spec.write_text(SPEC)
    argv = cocarry_argv("sweep", str(spec), "--out", str(out), "--workers", "2", "--no-progress")
    proc = spawn(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not ledger_keys(out) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert interrupt(proc, timeout=60)
    _, err = proc.communicate()
    done = ledger_keys(out)
    if proc.returncode == 0:  # every trial finished before the signal came: nothing to resume
        pytest.skip("the sweep finished before it was interrupted")
    assert proc.returncode == 130, err[-2000:]
    assert "the same command resumes" in err
    assert 1 <= len(done) < 4
    assert len(read_table(out / RESULTS)) == len(done)

    again = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"this run: {4 - len(done)} in" in again.stdout
    keys = ledger_keys(out)
    assert keys[: len(done)] == done and len(keys) == len(set(keys)) == 4
    assert sorted(r["trial"] for r in read_table(out / RESULTS)) == [0, 1, 2, 3]
