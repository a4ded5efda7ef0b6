"""`cocarry sweep --ray ADDRESS` on a Ray cluster the sweep did not start: a head node started
with `ray start --head` as its own process (as a lab's cluster runs apart from the people who
submit to it), joined by its address. Its table is the inline run's (the trials are
deterministic: the same trial function, `tools.sweep.trial.row`, runs on the cluster's workers).

The cluster uses Ray's token authentication (its default for clusters started on this machine
from Ray 2.59, for every cluster from 2.61): head and sweep share the token through the
environment (`RAY_AUTH_MODE=token`, `RAY_AUTH_TOKEN`), as any Ray client of such a cluster does.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from services.processes import cocarry_argv, free_port, wait_port
from tests.conftest import REPO
from tests.integration.test_sweep import SPEC, SPEC_DATA, deterministic
from tools.sweep import results
from tools.sweep.runner import run_sweep

RAY = Path(sys.executable).with_name("ray")


@pytest.fixture(scope="module")
def cluster():
    """A one-node Ray cluster with token authentication: its address and token; stopped (the
    whole process group) after."""
    if not RAY.is_file():
        pytest.fail(f"{RAY}: ray's command-line tool is not installed beside {sys.executable}")
    port = free_port()
    token = secrets.token_hex(16)
    # a short root: Ray's sockets live under it, and a Unix socket's path holds 107 bytes at most
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "PYTHONPATH": str(REPO),
           "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": token}
    head = subprocess.Popen(
        [str(RAY), "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port),
         "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", temp],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_port(port, timeout=120.0, alive=lambda: head.poll() is None)
        time.sleep(1.0)  # the GCS listens before the raylet has registered the node
        yield f"127.0.0.1:{port}", token
    finally:
        # Ctrl-C, which `ray start --block` answers by stopping its node (1.3 s); it did not
        # answer SIGTERM within 30 s, and the teardown then waited all of it and killed the group
        os.killpg(head.pid, signal.SIGINT)
        try:
            head.wait(timeout=30.0)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        shutil.rmtree(temp, ignore_errors=True)


def test_a_sweep_on_an_existing_ray_cluster_gives_the_inline_table(cluster, tmp_path: Path):
    # `cocarry sweep --ray ADDRESS` in a process of its own, as a person runs it (Ray keeps the
    # first token it loads for the whole process: a `--ray local` earlier in this one would stay)
    address, token = cluster
    inline = run_sweep(SPEC, tmp_path / "inline", workers=1, progress=False, pool=False)
    results.write_all(SPEC, inline.rows, tmp_path / "inline")
    spec = tmp_path / "grid.yaml"
    spec.write_text(json.dumps(SPEC_DATA))  # JSON is YAML
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": token}
    run = subprocess.run(cocarry_argv("sweep", str(spec), "--out", str(tmp_path / "cluster"), "--workers", "2",
                                      "--ray", address, "--no-progress"),
                         env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    remote = results.read_table(tmp_path / "cluster" / results.RESULTS)
    expected = results.read_table(tmp_path / "inline" / results.RESULTS)
    assert [r["status"] for r in remote] == ["ok"] * len(expected)
    assert deterministic(remote) == deterministic(expected)


def test_a_sweep_without_the_clusters_token_is_refused_saying_what_it_needs(cluster, tmp_path: Path):
    address, _ = cluster
    spec = tmp_path / "grid.yaml"
    spec.write_text(json.dumps(SPEC_DATA))
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_AUTH")}
    env["RAY_AUTH_TOKEN_PATH"] = str(tmp_path / "no-token-here")  # not the person's ~/.ray/auth_token
    env["RAY_AUTH_MODE"] = "token"
    (tmp_path / "no-token-here").write_text("0" * 32)  # a token, the wrong one
    run = subprocess.run(cocarry_argv("sweep", str(spec), "--out", str(tmp_path / "out"), "--ray", address,
                                      "--no-progress"), env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 2
    assert f"--ray {address}" in run.stderr and "RAY_AUTH_TOKEN" in run.stderr
