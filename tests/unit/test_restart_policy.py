"""`cocarry up`'s restart policy (`Backoff`): the delays double from `restart_delay` up to
`restart_delay_max`, and the death after `restart_limit` restarts within `restart_window` gives up."""

from __future__ import annotations

import pytest

from cfg import CfgError
from services.launcher import Backoff, UpCfg


def test_delays_double_to_the_cap_then_it_gives_up_within_the_window():
    backoff = Backoff(UpCfg())
    delays = [backoff.after_death(float(t)) for t in range(6)]
    assert delays == [0.5, 1.0, 2.0, 4.0, 5.0, None]


def test_restarts_older_than_the_window_are_forgotten():
    backoff = Backoff(UpCfg(restart_window=60.0))
    for t in range(5):
        assert backoff.after_death(float(t)) is not None
    assert backoff.after_death(30.0) is None  # a sixth within 60 s
    assert backoff.after_death(61.5) == 4.0  # the restarts at 0 and 1 s are out of the window: 3 remain
    assert backoff.restarts_in_window(200.0) == 0
    assert backoff.after_death(200.0) == 0.5  # a long stable run starts the doubling afresh


def test_a_limit_of_zero_never_restarts():
    assert Backoff(UpCfg(restart_limit=0)).after_death(0.0) is None


def test_the_cap_below_the_first_delay_is_refused_naming_both():
    with pytest.raises(CfgError, match="restart_delay_max.*restart_delay"):
        UpCfg(restart_delay=2.0, restart_delay_max=1.0)
