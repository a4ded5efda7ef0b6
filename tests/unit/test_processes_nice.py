"""`cocarry up` starts the real-time loop's processes at a higher priority where the system allows
(`UpCfg.rt_nice`), and says so when it does not."""

from __future__ import annotations

import logging
import os
import sys

import pytest

from services.launcher import Child, UpCfg
from services.processes import spawn

PRINT_NICE = [sys.executable, "-c", "import os; print(os.getpriority(os.PRIO_PROCESS, 0))"]


def run_nice(nice: int) -> int:
    proc = spawn(PRINT_NICE, nice=nice, stdout=-1, text=True)
    out, _ = proc.communicate(timeout=60)
    return int(out)


def test_a_child_runs_at_the_niceness_asked_for_before_its_first_line():
    own = os.getpriority(os.PRIO_PROCESS, 0)
    assert run_nice(0) == own
    assert run_nice(min(own + 5, 19)) == min(own + 5, 19)  # a lower priority needs no privilege


SLEEP = [sys.executable, "-c", "import time; time.sleep(60)"]


def started_log(child: Child, caplog) -> logging.LogRecord:
    log = logging.getLogger("test-nice")
    child.start()
    try:
        with caplog.at_level(logging.INFO, logger="test-nice"):
            child.log_start(log)
    finally:
        child.proc.kill()
        child.proc.wait(timeout=60)
    return caplog.records[-1]


def test_a_refused_niceness_leaves_the_parents_and_the_start_is_a_warning(caplog, monkeypatch):
    # Without the privilege (the kernel's refusal, made here in the forked child by the patched
    # call) the child starts anyway, at the parent's niceness, and the log says what was
    # refused and why it matters.
    def refuse(*_args) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "setpriority", refuse)
    own = os.getpriority(os.PRIO_PROCESS, 0)
    assert run_nice(-10) == own
    record = started_log(Child("sim", SLEEP, nice=-10), caplog)
    assert record.levelno == logging.WARNING
    assert f"at nice {own}: nice -10 refused (needs root or CAP_SYS_NICE)" in record.getMessage()


@pytest.mark.skipif(os.geteuid() != 0, reason="raising a priority needs root")
def test_as_root_the_real_time_children_get_the_niceness_asked_for(caplog):
    record = started_log(Child("controller", SLEEP, nice=-10), caplog)
    assert record.levelno == logging.INFO and "nice -10" in record.getMessage()


def test_rt_nice_is_checked():
    assert UpCfg().rt_nice == -10
    with pytest.raises(ValueError, match="rt_nice"):
        UpCfg(rt_nice=5)
