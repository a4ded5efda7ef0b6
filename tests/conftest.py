"""Shared fixtures: free loopback ports, a `cocarry router` subprocess, clients on it."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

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
