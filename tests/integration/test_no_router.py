"""A tool started with no router to reach says so in one line, names the endpoint it tried and
how to start a router, and exits non-zero without a traceback."""

from __future__ import annotations

import subprocess
import time

import pytest

from protocol.session import Unreachable, ZenohCfg, open_session
from services.processes import cocarry_argv, free_port
from tests.conftest import REPO


@pytest.mark.parametrize("command", ["watch", "lead paper", "record {tmp}/never-written.mcap"])
def test_a_tool_with_no_router_says_where_it_looked_in_one_line(command: str, tmp_path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    args = command.format(tmp=tmp_path).split()
    t0 = time.monotonic()
    out = subprocess.run(cocarry_argv(*args, "--connect", endpoint), cwd=REPO, capture_output=True, text=True,
                         timeout=60)
    assert time.monotonic() - t0 < 20.0  # refused at once on loopback: no retry loop
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert lines == [f"cocarry {args[0]}: no zenoh router answers at {endpoint}: start one with "
                     "`make up` (or `cocarry up`), or pass --connect ENDPOINT"], out.stderr
    assert "Traceback" not in out.stdout + out.stderr
    assert not (tmp_path / "never-written.mcap").exists()


def test_open_session_raises_one_exception_type_naming_the_endpoints() -> None:
    endpoints = (f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}")
    with pytest.raises(Unreachable) as info:
        open_session(ZenohCfg(connect=endpoints))
    assert info.value.endpoints == endpoints
    assert str(info.value) == f"no zenoh router answers at {endpoints[0]}, {endpoints[1]}"


