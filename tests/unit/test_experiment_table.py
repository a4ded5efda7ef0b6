"""`cocarry experiment`'s pure parts: which profiles `--profiles` names, and the comparison table."""

from __future__ import annotations

import pytest

from tools.experiment import comparison_table, profile_names


def test_profiles_come_after_the_papers_each_once_and_unknown_ones_are_refused():
    assert profile_names("") == ["paper"]
    assert profile_names("hit, trapezoid,hit,paper") == ["paper", "hit", "trapezoid"]
    assert profile_names("all") == ["paper", "trapezoid", "minjerk", "hit"]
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
