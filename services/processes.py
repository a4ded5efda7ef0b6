"""Child processes: the argv of a `cocarry` sub-command, starting a child that dies with its
parent, stopping one as Ctrl-C would, and the loopback ports and memory figures that the
launcher, the experiment, the benchmarks and the tests read.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any


def cocarry_argv(*args: str) -> list[str]:
    """The command line of `cocarry ARGS...` run by this interpreter.

    `-P`: `python -m` would put the working directory first on the module path, and a `sim.py`
    or `control/` of the person's own there would shadow cocarry's (the console script does not
    do that either)."""
    return [sys.executable, "-P", "-m", "services.cli", *args]


def die_with_parent() -> None:
    """For `subprocess.Popen(preexec_fn=...)`: the child gets SIGTERM when its parent dies, so a
    killed launcher, benchmark or test never leaves orphans (Linux; a no-op elsewhere)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def spawn(argv: Sequence[str], quiet: bool = False, nice: int = 0, **popen_kw: Any) -> subprocess.Popen:
    """Start `argv` in its own process group (so `interrupt` reaches its children too), dying
    with its parent; `quiet` sends its output to /dev/null. `nice` [-20, 19] is the child's
    scheduling niceness, set before it runs (every thread it starts inherits it); one the
    system refuses (below the parent's without root or CAP_SYS_NICE) leaves it at the parent's:
    `niceness(proc.pid)` says which it got."""
    if quiet:
        popen_kw.setdefault("stdout", subprocess.DEVNULL)
        popen_kw.setdefault("stderr", subprocess.DEVNULL)

    def before_exec() -> None:
        die_with_parent()
        if nice:
            try:
                os.setpriority(os.PRIO_PROCESS, 0, nice)
            except OSError:
                pass  # refused: the parent's niceness

    return subprocess.Popen(list(argv), start_new_session=True, preexec_fn=before_exec, **popen_kw)


def niceness(pid: int) -> int | None:
    """The scheduling niceness of process `pid` (None when it is gone)."""
    try:
        return os.getpriority(os.PRIO_PROCESS, pid)
    except OSError:
        return None


def interrupt(proc: subprocess.Popen, timeout: float = 15.0) -> bool:
    """SIGINT a process group, as Ctrl-C would, and wait; after `timeout` [s] ask it for its
    stacks (SIGUSR1) and SIGKILL it. True if it stopped on SIGINT (or had already stopped)."""
    if proc.poll() is not None:
        return True
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=timeout)
        return True
    except ProcessLookupError:  # it ended between the poll and the signal
        proc.wait()
        return True
    except subprocess.TimeoutExpired:
        # `cocarry` dumps its threads' stacks on SIGUSR1 (services.cli): say where it hung
        os.killpg(proc.pid, signal.SIGUSR1)
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return False


def rss_mb(pid: int | str = "self") -> float:
    """Resident set size of a process [MiB] (Linux /proc)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def free_port() -> int:
    """A TCP port free on loopback right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 15.0, host: str = "127.0.0.1",
              alive: Callable[[], bool] | None = None) -> None:
    """Block until something accepts TCP connections on host:port; raise TimeoutError after
    `timeout` [s], or RuntimeError as soon as `alive()` (the process expected to listen) is false."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if alive is not None and not alive():
            raise RuntimeError(f"the process that should listen on {host}:{port} has exited")
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listening on {host}:{port} after {timeout} s")
