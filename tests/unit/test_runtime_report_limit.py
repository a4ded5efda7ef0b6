"""Refusals that come at any rate make at most one `errors/<service>` report per key per second,
and none is lost from the count: a flood of 10 000 bad inputs a second is 1 report a second that
says how many more came, and the last of a burst is reported once its second is up."""

from __future__ import annotations

from services.runtime import ReportLimiter


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_flood_on_one_key_makes_one_report_a_second_with_the_count_of_the_others() -> None:
    clock = Clock()
    limiter = ReportLimiter(period=1.0, clock=clock)
    reports: list[tuple[str, str]] = []
    for i in range(30_000):  # 3 s at 10 kHz
        clock.t = i * 1e-4
        text = limiter.admit("robot/command", f"bad {i}")
        if text is not None:
            reports.append(("admit", text))
        reports += [("due", text) for _, text, _ in limiter.due()]
    clock.t = 3.0
    reports += [("due", text) for _, text, _ in limiter.due(every=True)]
    assert limiter.refused["robot/command"] == 30_000
    assert reports[0] == ("admit", "bad 0")  # the first at once, as it came
    # then one a second: the newest refusal then, with how many others came since the last report
    assert reports[1:] == [("admit", "bad 10000 (and 9999 more refused on this key in the last 1.0 s)"),
                           ("admit", "bad 20000 (and 9999 more refused on this key in the last 1.0 s)"),
                           ("due", "bad 29999 (and 9998 more refused on this key in the last 1.0 s)")]


def test_the_last_refusals_of_a_burst_are_reported_once_their_second_is_up() -> None:
    clock = Clock()
    limiter = ReportLimiter(period=1.0, clock=clock)
    assert limiter.admit("leader/hand", "field 'pos': expected 3 elements, got 2", t=4.0) is not None
    clock.t = 0.1
    assert limiter.admit("leader/hand", "field 'grip': expected true or false, got int", t=4.1) is None
    clock.t = 0.5
    assert limiter.due() == []  # not before the second is up
    clock.t = 1.0
    assert limiter.due() == [("leader/hand", "field 'grip': expected true or false, got int", 4.1)]
    assert limiter.due() == []  # reported once
    clock.t = 5.0  # after a quiet spell a refusal is reported at once again
    assert limiter.admit("leader/hand", "field 'pos': expected 3 elements, got 2") is not None


def test_each_key_has_its_own_second() -> None:
    clock = Clock()
    limiter = ReportLimiter(period=1.0, clock=clock)
    assert limiter.admit("robot/command", "a") == "a"
    assert limiter.admit("leader/hand", "b") == "b"
    assert limiter.admit("cocarry/default/sim/pause", "c") == "c"
    assert limiter.admit("robot/command", "a") is None
    assert dict(limiter.refused) == {"robot/command": 2, "leader/hand": 1, "cocarry/default/sim/pause": 1}
