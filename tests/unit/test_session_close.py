"""A zenoh close that never returns must not hold a service's stop: `close_session` bounds the wait
and `cocarry` then exits with the command's own status instead of hanging on zenoh's threads."""

from __future__ import annotations

import threading
import time

import pytest

from protocol import session as session_module
from protocol.session import ZenohCfg, close_session, close_stuck, open_session
from services import cli


class BlockingSession:
    """A session whose close blocks until released (what a stuck link teardown looks like)."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.close_called = threading.Event()

    def close(self) -> None:
        self.close_called.set()
        self.release.wait(30.0)


@pytest.fixture
def no_stuck(monkeypatch):
    monkeypatch.setattr(session_module, "_stuck_closes", [])


def test_a_close_that_blocks_is_given_up_after_the_timeout_and_reported(no_stuck):
    s = BlockingSession()
    t0 = time.monotonic()
    assert close_session(s, timeout_s=0.2) is False  # type: ignore[arg-type]
    waited = time.monotonic() - t0
    s.release.set()
    assert s.close_called.is_set()
    assert 0.2 <= waited < 5.0
    assert close_stuck() == ["a zenoh session did not close within 0.2 s"]


def test_a_real_session_closes_in_time_and_nothing_is_reported(no_stuck):
    s = open_session(ZenohCfg(mode="peer", connect=()))
    assert close_session(s) is True
    assert s.is_closed()
    assert close_stuck() == []


def test_a_close_that_raises_counts_as_closed(no_stuck):
    class Raising:
        def close(self) -> None:
            raise RuntimeError("already closed")

    assert close_session(Raising()) is True  # type: ignore[arg-type]
    assert close_stuck() == []


def test_cli_exits_with_the_commands_status_when_a_close_was_stuck(no_stuck, monkeypatch, capsys):
    exits: list[int] = []
    monkeypatch.setattr(cli, "run_command", lambda argv: 3)
    monkeypatch.setattr(cli.os, "_exit", exits.append)
    session_module._stuck_closes.append("a zenoh session did not close within 5 s")
    cli.main(["router"])
    assert exits == [3]
    assert "did not close within 5 s; exiting without waiting" in capsys.readouterr().err


def test_cli_returns_normally_when_every_close_returned(no_stuck, monkeypatch):
    monkeypatch.setattr(cli, "run_command", lambda argv: 0)
    monkeypatch.setattr(cli.os, "_exit", lambda rc: pytest.fail("os._exit called"))
    assert cli.main(["router"]) == 0


def test_interrupt_asks_a_process_that_ignores_sigint_for_its_stacks_before_killing_it():
    import subprocess
    import sys

    from services.processes import interrupt, spawn

    code = ("import faulthandler, signal, sys, time\n"
            "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "print('ready', flush=True)\n"
            "def stuck_in_close():\n"
            "    time.sleep(60)\n"
            "stuck_in_close()\n")
    proc = spawn([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    assert proc.stdout.readline() == b"ready\n"
    assert interrupt(proc, timeout=0.3) is False
    assert proc.returncode == -9
    assert "stuck_in_close" in proc.stderr.read().decode()


def test_a_process_whose_exit_is_held_by_a_thread_leaves_with_the_commands_status():
    """What a session that never finished closing does to a process (its callback threads stay):
    the exit backstop ends it with the command's own status."""
    import subprocess
    import sys

    code = ("import sys, threading, time\n"
            "from services import cli\n"
            "def command(argv):\n"
            "    threading.Thread(target=time.sleep, args=(60,)).start()  # non-daemon: holds the exit\n"
            "    return 3\n"
            "cli.run_command = command\n"
            "cli.EXIT_BACKSTOP_S = 0.3\n"
            "sys.exit(cli.main())\n")
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-c", code], cwd=cli.__file__.rsplit("/services/", 1)[0],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 3, out.stderr
    assert "still not exited 0.3 s after the command returned" in out.stderr
    assert time.monotonic() - t0 < 20.0
