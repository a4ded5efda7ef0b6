"""`cocarry up --secure DIR`: the whole rig (router, simulator, controller) behind TLS, passwords
and access control, in lockstep, driven from outside with the roles' files as they are.

Lockstep makes the controller's commands visible: the simulator steps only when a
`robot/command` answering its last state comes, so states that keep advancing show the
`controller` role commanding the robot through the router. Used again for the same endpoint,
DIR is reused as it is: every file unchanged."""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import pytest

from protocol.client import RigClient
from protocol.session import resolve_zenoh_cfg
from services import security
from services.processes import cocarry_argv
from tests.conftest import cocarry, free_port, stop

pytestmark = pytest.mark.e2e

RIG = "upsecure"


class SecureUp:
    def __init__(self, secure_dir: Path, port: int) -> None:
        self.proc = cocarry("up", "--secure", str(secure_dir), "--listen", f"tls/127.0.0.1:{port}", "--headless",
                            "--lockstep", "--rig", RIG, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(iter(self.proc.stdout.readline, "")), daemon=True).start()

    def wait_ready(self, timeout: float = 180.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            if any("cocarry up: ready" in line for line in list(self.lines)):
                return
            time.sleep(0.1)
        raise AssertionError("cocarry up --secure was not ready; output:\n" + "".join(self.lines[-40:]))


def test_a_secured_rig_runs_and_is_led_with_the_leader_role(tmp_path: Path) -> None:
    secure_dir = tmp_path / "secure"
    up = SecureUp(secure_dir, free_port())
    try:
        up.wait_ready()
        d = security.SecureDir(secure_dir.absolute())
        with RigClient(RIG, resolve_zenoh_cfg(config_file=d.role_config("observer"))) as observer:
            first = observer.wait_state(timeout=60.0)
            later = observer.wait_state(timeout=60.0, predicate=lambda s: s.tick >= first.tick + 20)
            assert not later.fallen
            assert observer.wait_telemetry(timeout=60.0).tick >= first.tick
            with RigClient(RIG, resolve_zenoh_cfg(config_file=d.role_config("leader"))) as leader:
                stamp = 4242.0
                x, y, z = leader.model(timeout=30.0).leader_handle_pos
                leader.send_leader((x, y, z), t=stamp)
                observer.wait_state(timeout=60.0, predicate=lambda s: s.leader_stamp == stamp)
        assert "listening on tls/127.0.0.1" in "".join(up.lines)
        # The paper's experiment, joined with the `leader` role's file as it is: it pauses, resets
        # and sets modes through the router's access control, and its recorder reads the rig.
        out = tmp_path / "experiment"
        run = subprocess.run(cocarry_argv("experiment", "paper", "--short", "--rig", RIG, "--out", str(out),
                                          "--zenoh-config", str(d.role_config("leader"))),
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        comparison = json.loads((out / "comparison.json").read_text())
        runs = {r["follower"]: r for r in comparison["runs"] if r["profile"] == "paper"}
        assert set(runs) == {"proactive", "passive"}
        assert not any(r["fell"] for r in runs.values())
        assert runs["proactive"]["leader_rms_N"] < runs["passive"]["leader_rms_N"]
    finally:
        assert stop(up.proc, timeout=30.0) == 0
    before = {p.name: p.read_bytes() for p in secure_dir.iterdir()}
    security.ensure(secure_dir, f"tls/127.0.0.1:{_port_of(secure_dir)}")
    assert {p.name: p.read_bytes() for p in secure_dir.iterdir()} == before


def _port_of(secure_dir: Path) -> int:
    endpoint = resolve_zenoh_cfg(config_file=secure_dir / "observer.json5").connect[0]
    return int(endpoint.rpartition(":")[2])
