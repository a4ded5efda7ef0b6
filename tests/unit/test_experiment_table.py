"""`cocarry experiment`'s pure parts: which profiles `--profiles` names, and the comparison table."""

from __future__ import annotations

import logging

import pytest

from protocol.messages import EstopReply
from protocol.vocabulary import StopCause
from tools.experiment import comparison_table, profile_names, release_stop


def test_profiles_come_after_the_papers_each_once_and_unknown_ones_are_refused():
    assert profile_names("") == ["paper"]
    assert profile_names("hit, trapezoid,hit,paper") == ["paper", "hit", "trapezoid"]
    assert profile_names("all") == ["paper", "trapezoid", "minjerk", "hit", "sideways", "corner", "circle"]
    assert profile_names("corner,circle") == ["paper", "corner", "circle"]
    with pytest.raises(ValueError, match="unknown profile 'walk'"):
        profile_names("hit,walk")


def _entry(profile: str, follower: str, fell_at: float | None) -> dict:
    return {"profile": profile, "follower": follower, "mode": follower, "span_s": [0.0, 5.0],
            "leader_rms_N": 10.0, "leader_peak_N": 30.0, "leader_work_J": 2.0,
            "detection_delays_s": {"start": 0.4, "move_back": None, "stop": 0.3}, "cvp_fit_r": 0.97,
            "torque_p99": 0.81, "torque_peak": 1.0, "fell": fell_at is not None, "fell_at_s": fell_at}


def test_the_table_has_a_row_per_run_and_says_where_a_fall_cut_the_span():
    c = {"runs": [_entry("paper", "proactive", None), _entry("paper", "passive", 5.0)],
         "profiles": {"paper": {"span_s": [0.0, 5.0], "span": "up to the passive follower's fall at 5.00 s",
                                "rms_ratio_proactive_over_passive": 1.0, "work_ratio_proactive_over_passive": 1.0}},
         "goals": {"cvp_fit_r >= 0.99": False}}
    lines = comparison_table(c).splitlines()
    assert lines[0].split()[:2] == ["profile", "follower"]
    assert lines[1].split()[:2] == ["paper", "proactive"] and lines[1].endswith("no")
    assert lines[2].endswith("at 5.00 s")
    assert "0.81 / 1" in lines[1] and "0.4 / - / 0.3 s" in lines[1]
    assert "compared over 0.0-5.00 s (up to the passive follower's fall at 5.00 s)" in lines[3]
    assert lines[4] == "paper goal: cvp_fit_r >= 0.99: NOT met"


def test_a_planar_profile_is_marked_and_its_effort_said_to_be_on_the_plane():
    c = {"runs": [_entry("paper", "proactive", None), {**_entry("corner", "proactive", None), "planar": True}],
         "profiles": {}, "goals": {}}
    lines = comparison_table(c).splitlines()
    assert lines[1].split()[0] == "paper" and lines[2].split()[0] == "corner*"
    assert lines[3].startswith("* planar: the leader's |force| and work on the ground plane")


def test_the_profile_flags_shape_the_added_profiles_and_leave_the_papers_task_alone():
    import argparse

    from tools import experiment

    parser = argparse.ArgumentParser()
    experiment.add_args(parser)
    args = parser.parse_args(["paper", "--profiles", "circle", "--radius", "1.5", "--speed", "0.3"])
    assert experiment.from_flags(experiment.ProfileOpts(), args, experiment.PROFILE_FLAGS).radius == 1.5
    with pytest.raises(ValueError, match="^--radius -1: out of range"):
        experiment.from_flags(experiment.ProfileOpts(), parser.parse_args(["paper", "--radius", "-1"]),
                              experiment.PROFILE_FLAGS)


class _StopClient:
    """A controller's `controller/estop` as `release_stop` sees it through the RigClient."""

    def __init__(self, engaged: bool, causes=(), sticks: bool = False) -> None:
        self.engaged, self.causes, self.sticks, self.released = engaged, causes, sticks, 0

    def estop_state(self):
        return EstopReply(t=0.0, engaged=self.engaged, causes=self.causes)

    def estop(self, engaged: bool):
        assert engaged is False
        self.released += 1
        self.engaged = self.sticks
        return self.estop_state()


def test_a_stop_latched_before_the_reset_is_released_with_a_warning_that_names_it(caplog):
    log = logging.getLogger("experiment-test")
    client = _StopClient(True, (StopCause.FALLEN,))
    with caplog.at_level(logging.WARNING, logger="experiment-test"):
        assert release_stop(client, log, "circle-passive") == ("fallen",)
    assert client.released == 1 and not client.engaged
    assert "circle-passive" in caplog.text and "fallen" in caplog.text
    idle = _StopClient(False)
    assert release_stop(idle, log, "paper") == () and idle.released == 0
    with pytest.raises(RuntimeError, match="stays engaged"):
        release_stop(_StopClient(True, (StopCause.FALLEN,), sticks=True), log, "circle-passive")
    operator = _StopClient(True, (StopCause.OPERATOR, StopCause.FALLEN))
    with pytest.raises(RuntimeError, match="operator"):
        release_stop(operator, log, "paper")
    assert operator.released == 0 and operator.engaged  # the operator's stop is theirs to release
