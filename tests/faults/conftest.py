"""A supervised rig for fault injection: `cocarry up --headless` in real time on a fresh port, a
client of its router that watches every state, a scripted leader, and the pids of its children."""

from __future__ import annotations

import os
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from protocol.client import RigClient
from protocol.messages import ControllerTelemetry, ErrorReport, SimState
from protocol.session import ZenohCfg
from tests.conftest import ARTIFACTS, cocarry, free_port, stop

BACK_WITHIN = 15.0  # [s] a killed service is back (restarted and answering) within this


def pids_of(token: str, service: str) -> list[int]:
    """The pids of live `cocarry SERVICE` processes whose command line holds `token`."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if token in cmdline and f"services.cli {service} " in cmdline and state != "Z":
            found.append(int(entry.name))
    return found


class Watcher:
    """Every `sim/state` and `controller/telemetry` the client receives, as the test needs them."""

    def __init__(self, client: RigClient) -> None:
        self.lock = threading.Lock()
        self.fallen_at: float | None = None  # [s] simulation time of a fall
        self.state: SimState | None = None
        self.state_wall = 0.0  # [s] monotonic time of the last state
        self.telemetry: ControllerTelemetry | None = None
        self.telemetry_wall = 0.0
        self.errors: list[tuple[float, ErrorReport]] = []  # (monotonic time, report) of errors/*
        client.on_state(self._on_state)
        client.on_telemetry(self._on_telemetry)
        client.on_error(self._on_error)

    def _on_state(self, s: SimState) -> None:
        with self.lock:
            self.state, self.state_wall = s, time.monotonic()
            if s.fallen and self.fallen_at is None:
                self.fallen_at = s.t

    def _on_telemetry(self, tel: ControllerTelemetry) -> None:
        with self.lock:
            self.telemetry, self.telemetry_wall = tel, time.monotonic()

    def _on_error(self, report: ErrorReport) -> None:
        with self.lock:
            self.errors.append((time.monotonic(), report))

    def reported(self, key_suffix: str, text: str, since: float) -> bool:
        """Whether an error report on a key ending with `key_suffix` and saying `text` came after `since`."""
        return any(t > since and r.key.endswith(key_suffix) and text in r.reason for t, r in self.errors)

    def wait(self, what: str, predicate: Callable[[Watcher], bool], timeout: float) -> float:
        """Wait until `predicate(self)`; returns the seconds it took (fails after `timeout`)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            with self.lock:
                if predicate(self):
                    return time.monotonic() - t0
            assert self.fallen_at is None, f"the robot fell at t = {self.fallen_at:.2f} s while waiting for {what}"
            time.sleep(0.02)
        raise AssertionError(f"not within {timeout} s: {what} (last state {self.state and self.state.tick}, "
                             f"last telemetry {self.telemetry and self.telemetry.tick})")


def answers_since(w: Watcher, t_wall: float) -> bool:
    """Whether the controller answers states of a simulation that started (or was reset) after
    `t_wall` (monotonic): telemetry received since, for a simulated time no later than the wall
    time since (in real time the simulation runs no faster than the clock)."""
    now = time.monotonic()
    return (w.telemetry is not None and w.state is not None and w.telemetry_wall > t_wall
            and w.telemetry.t <= now - t_wall + 0.5 and w.telemetry_wall > now - 1.0)


class Leader:
    """A scripted leader: the hand goes forward at `speed` while `walking`, else holds still."""

    def __init__(self, client: RigClient, p0: tuple[float, float, float], speed: float = 0.15) -> None:
        self.client, self.speed = client, speed
        self.p = np.array(p0, dtype=float)
        self.walking = False
        self.sending = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        dt, next_t = 0.02, time.monotonic()
        while not self._stop.is_set():
            if self.walking:
                self.p[0] += self.speed * dt
            if self.sending:
                try:
                    self.client.send_leader(self.p)
                except Exception:  # the router may be restarting: the next one goes through
                    pass
            next_t += dt
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


FORCE_STOP_OFF = 2000.0  # [N] SafetyCfg.F_limit's upper bound


class Rig:
    """`cocarry up --headless` on its own rig name and port, its output collected."""

    def __init__(self, rig: str) -> None:
        self.rig = rig
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        # The force protective stop (140 N for 0.2 s) is lifted out of the way: these tests check
        # recovery, and a scripted leader who walks on regardless of the robot pulled 142 N after a
        # takeover once (fresh-clone CI), which latched the stop for every later test of this
        # shared rig. The stop itself is tested in tests/integration/test_safety_inprocess.py and
        # test_estop_service.py; the interaction is open in issue 13.
        self.proc = cocarry("up", "--headless", "--rig", rig, "--listen", self.endpoint,
                            f"--controller-arg=--set=F_limit={FORCE_STOP_OFF}",
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(iter(self.proc.stdout.readline, "")),  # type: ignore[union-attr]
                         daemon=True).start()

    def wait_for(self, text: str, timeout: float, since: int = 0) -> str:
        """The first output line from line `since` on that holds `text`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines[since:]):
                if text in line:
                    return line
            assert self.proc.poll() is None, "cocarry up exited; output:\n" + "".join(self.lines[-60:])
            time.sleep(0.1)
        raise AssertionError(f"{text!r} not printed within {timeout} s; output:\n" + "".join(self.lines[-60:]))

    def pid(self, service: str) -> int:
        token = self.endpoint if service == "router" else f"--rig {self.rig} "
        pids = pids_of(token, service)
        assert len(pids) == 1, f"{len(pids)} {service} processes: {pids}"
        return pids[0]

    def kill(self, service: str) -> int:
        """SIGKILL the service's process (not its group: as the kernel's OOM killer or a crash
        would end it); returns the line count of the output at the kill."""
        mark = len(self.lines)
        os.kill(self.pid(service), 9)
        return mark


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    up = Rig(f"faults{os.getpid()}")
    try:
        up.wait_for("cocarry up: ready", timeout=240.0)
        yield up
    finally:
        code = stop(up.proc, timeout=60)
        ARTIFACTS.mkdir(exist_ok=True)
        (ARTIFACTS / "faults-up.log").write_text("".join(up.lines))  # what the rig said, for a failure
        assert code == 0, "cocarry up did not stop cleanly; output:\n" + "".join(up.lines[-60:])


@pytest.fixture(scope="module")
def client(rig: Rig) -> Iterator[RigClient]:
    with RigClient(rig.rig, ZenohCfg(mode="client", connect=(rig.endpoint,))) as c:
        yield c


@pytest.fixture(scope="module")
def watcher(client: RigClient) -> Watcher:
    return Watcher(client)


@pytest.fixture
def leader(rig: Rig, client: RigClient, watcher: Watcher) -> Iterator[Leader]:
    """A fresh scene (sim/reset), a controller answering it, and a leader at the beam's far handle."""
    t_reset = time.monotonic()
    assert client.reset(timeout=30.0)
    watcher.fallen_at = None  # a fall before the reset was the previous test's
    watcher.wait("a controller answering the reset scene", lambda w: answers_since(w, t_reset), 60.0)
    lead = Leader(client, client.model(timeout=10.0).leader_handle_pos)
    yield lead
    lead.close()
