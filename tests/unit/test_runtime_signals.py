"""A SIGINT stops a service whatever its main thread is doing when the signal comes, including
taking back the stop event's own lock inside `stop.wait()` (what a loop's `Schedule.sleep` does
every tick): the handler must not take that lock, or the service never stops."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# The main thread holds the event's lock when the signal arrives, as it does for an instant at the
# end of every `Event.wait`; a handler that sets the event itself waits for that lock forever.
PROGRAM = textwrap.dedent("""
    import os, signal, sys, threading
    from services.runtime import stop_on_signals

    stop = stop_on_signals()
    with stop._cond:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # bytecodes: the handler runs here, in this thread
            pass
    print("stopped" if stop.wait(5.0) else "not stopped", flush=True)
""")


def test_a_signal_that_comes_while_the_stop_events_lock_is_held_still_stops() -> None:
    proc = subprocess.run([sys.executable, "-c", PROGRAM], cwd=ROOT, capture_output=True, text=True,
                          timeout=20, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "stopped"


def test_sigterm_is_said_in_the_log_and_sets_the_event() -> None:
    program = textwrap.dedent("""
        import logging, os, signal, sys
        from services.runtime import stop_on_signals
        logging.basicConfig(stream=sys.stdout, level=logging.INFO, format="%(message)s")
        stop = stop_on_signals(log=logging.getLogger("t"))
        os.kill(os.getpid(), signal.SIGTERM)
        print("stopped" if stop.wait(5.0) else "not stopped", flush=True)
    """)
    proc = subprocess.run([sys.executable, "-c", program], cwd=ROOT, capture_output=True, text=True,
                          timeout=20, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["received", "SIGTERM,", "shutting", "down", "stopped"]
