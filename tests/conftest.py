"""Shared fixtures: free loopback ports, a `cocarry router` subprocess, clients on it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.runtime import die_with_parent, free_port, wait_port

__all__ = ["free_port", "wait_port"]  # re-exported for the tests

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts"


def cocarry(*args: str, **kw) -> subprocess.Popen:
    """Start `cocarry ARGS...` as a subprocess in its own process group."""
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], cwd=REPO,
                            start_new_session=True, preexec_fn=die_with_parent, **kw)


def stop(proc: subprocess.Popen, timeout: float = 15.0) -> int:
    """SIGINT the process group, as Ctrl-C would; kill it if it does not stop."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise AssertionError(f"{proc.args} did not stop within {timeout} s of SIGINT") from None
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
