"""Shared fixtures: free loopback ports, a `cocarry router` subprocess, clients on it."""

from __future__ import annotations

import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from protocol.client import RigClient
from protocol.messages import ErrorReport
from protocol.session import ZenohCfg
from services.processes import cocarry_argv, free_port, interrupt, spawn, wait_port

__all__ = ["free_port", "wait_port"]  # re-exported for the tests

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts"


def cocarry(*args: str, **kw) -> subprocess.Popen:
    """Start `cocarry ARGS...` as a subprocess in its own process group."""
    return spawn(cocarry_argv(*args), cwd=REPO, **kw)


def stop(proc: subprocess.Popen, timeout: float = 15.0) -> int:
    """SIGINT the process group, as Ctrl-C would; fail if it does not stop (it is then killed)."""
    if not interrupt(proc, timeout):
        raise AssertionError(f"{proc.args} did not stop within {timeout} s of SIGINT")
    return proc.returncode


@pytest.fixture
def router() -> Iterator[str]:
    """A `cocarry router` on a fresh loopback port; yields its endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = cocarry("router", "--listen", endpoint)
    try:
        wait_port(port)
        yield endpoint
    finally:
        stop(proc)


@pytest.fixture
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


class Errors:
    """The `errors/*` reports a client receives, collected as they come."""

    def __init__(self, client: RigClient) -> None:
        self.items: list[ErrorReport] = []
        self._lock = threading.Lock()
        client.on_error(self._add)

    def _add(self, e: ErrorReport) -> None:
        with self._lock:
            self.items.append(e)

    def about(self, text: str) -> list[ErrorReport]:
        with self._lock:
            return [e for e in self.items if text in e.reason]

    def wait_for(self, text: str, timeout: float = 10.0) -> ErrorReport:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if found := self.about(text):
                return found[0]
            time.sleep(0.02)
        raise AssertionError(f"no error report containing {text!r}; got {[e.reason for e in self.items]}")


@contextmanager
def sim_service(router: str, rig: str, *args: str) -> Iterator[RigClient]:
    """A `cocarry sim` on `router` (extra `args` passed on), and a client of it once it is alive;
    the simulator must stop cleanly at the end."""
    proc = cocarry("sim", "--rig", rig, "--connect", router, *args)
    client = RigClient(rig, ZenohCfg(connect=(router,)))
    try:
        client.wait_alive(["sim"], timeout=120)
        yield client
    finally:
        client.close()
        assert stop(proc) == 0
