"""Log lines that can repeat at tick rate stay readable: the first of a kind at once, then one line
per period with the count, and the total at shutdown; an overrunning tick says so."""

from __future__ import annotations

import logging

from services.runtime import RepeatedLog, Schedule


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_warning_repeated_every_tick_logs_one_line_per_period_with_its_count(caplog) -> None:
    clock = Clock()
    log = logging.getLogger("test.warnings")
    repeated = RepeatedLog(log, period=10.0, clock=clock)
    with caplog.at_level(logging.WARNING, logger="test.warnings"):
        for tick in range(5000):  # 25 s of 5 ms ticks, every one overrunning
            clock.t = 0.005 * tick
            repeated.warning("overrun", "a tick overran the 5.0 ms period")
        repeated.warning("replan", "walking replan refused")
        repeated.info("resumed", "commands resumed at tick 3")  # below the level captured
        repeated.close()
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [
        "a tick overran the 5.0 ms period",
        "a tick overran the 5.0 ms period (×2000 in the last 10 s)",
        "a tick overran the 5.0 ms period (×2000 in the last 10 s)",
        "walking replan refused",
        "a tick overran the 5.0 ms period (×5000 in all)",
    ]


def test_kinds_are_counted_apart_and_the_latest_text_is_kept(caplog) -> None:
    clock = Clock()
    repeated = RepeatedLog(logging.getLogger("test.kinds"), period=1.0, clock=clock)
    with caplog.at_level(logging.INFO, logger="test.kinds"):
        repeated.warning("a", "a 1")
        repeated.info("b", "b 1")
        repeated.warning("a", "a 2")
        clock.t = 1.5
        repeated.warning("a", "a 3")
        repeated.close()
    assert [(r.levelname, r.getMessage()) for r in caplog.records] == [
        ("WARNING", "a 1"), ("INFO", "b 1"), ("WARNING", "a 3 (×2 in the last 2 s)"), ("WARNING", "a 3 (×3 in all)")]


def test_a_schedule_says_when_a_tick_overran_and_re_anchors() -> None:
    clock = Clock()
    schedule = Schedule(0.005, clock=clock)
    clock.t = 0.005
    assert schedule.sleep() is False
    clock.t = 0.1  # this tick took 95 ms
    assert schedule.sleep() is True
    assert schedule.overruns == 1
    assert abs(schedule.next_t - 0.105) < 1e-12  # from now, not catching up
