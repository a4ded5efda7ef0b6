"""`cocarry up` starts every service, reports a dying child, and leaves no process behind (its
restarts are tested with the faults they recover from, in tests/faults)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from tests.conftest import cocarry, free_port, stop

pytestmark = pytest.mark.e2e


def processes_mentioning(token: str) -> dict[int, str]:
    """pid -> command line of every live process whose command line contains `token`."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if token in cmdline and state != "Z":
            found[int(entry.name)] = cmdline
    return found


class Up:
    """`cocarry up --headless` on a fresh port and rig, its output collected line by line."""

    def __init__(self, rig: str, *extra: str) -> None:
        self.rig = rig
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.proc = cocarry("up", "--headless", "--lockstep", "--rig", rig, "--listen", self.endpoint, *extra,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(iter(self.proc.stdout.readline, "")),
                         daemon=True).start()

    def wait_for(self, text: str, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in list(self.lines)):
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"{text!r} not printed; output:\n" + "".join(self.lines[-40:]))


def test_up_starts_all_services_and_stops_them_all_on_sigint() -> None:
    up = Up("launchertest")
    try:
        up.wait_for("cocarry up: ready")
        children = processes_mentioning("launchertest")
        names = " ".join(children.values())
        for service in ("services.cli sim", "services.cli controller"):
            assert service in names, f"{service} not running: {names}"
        assert any("services.cli router" in c and up.endpoint in c for c in processes_mentioning(up.endpoint).values())
    finally:
        assert stop(up.proc, timeout=60) == 0
    assert processes_mentioning("launchertest") == {}
    assert processes_mentioning(up.endpoint) == {}
    assert any("all stopped" in line for line in up.lines)


def test_with_no_restart_up_says_which_child_died_and_why_then_stops_the_rest() -> None:
    up = Up("launcherdeath", "--no-restart")
    try:
        up.wait_for("cocarry up: ready")
        sims = [pid for pid, c in processes_mentioning("launcherdeath").items() if "services.cli sim" in c]
        assert len(sims) == 1
        os.kill(sims[0], signal.SIGKILL)
        up.wait_for("sim killed by signal SIGKILL", timeout=30)
        assert up.proc.wait(timeout=60) == 1
    finally:
        stop(up.proc, timeout=60)
    assert processes_mentioning("launcherdeath") == {}


def test_a_child_that_keeps_dying_is_restarted_up_to_the_limit_then_up_gives_up_and_stops_the_rest() -> None:
    # a controller refused at start-up (an unknown parameter) dies every time it is started: a crash
    # loop, which the supervisor must not keep feeding
    up = Up("launchergiveup", "--restart-limit", "2", "--restart-delay", "0.2",
            "--controller-arg=--set=no_such_param=1")
    try:
        assert up.proc.wait(timeout=120) == 1
    finally:
        stop(up.proc, timeout=60)
    text = "".join(up.lines)
    assert "no_such_param: unknown parameter" in text  # the child's own reason reaches the person
    assert text.count("restarted controller") == 2, text
    assert "controller exited with status 2, after 2 restarts within 60 s; giving up: stopping everything" in text
    assert "all stopped" in text
    assert processes_mentioning("launchergiveup") == {}
