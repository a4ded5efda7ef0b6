"""`cocarry bench --repeat N`: how repeated runs of a section are reported."""

from __future__ import annotations

from benchmarks.bench import combine


def test_medians_with_the_spread_of_each_ratio() -> None:
    runs = [
        {"lockstep_rtf": 2.0, "lockstep_to_inprocess_ratio": 0.55, "lockstep_fallen": False, "replan_count": 10},
        {"lockstep_rtf": 2.6, "lockstep_to_inprocess_ratio": 0.66, "lockstep_fallen": True, "replan_count": 12},
        {"lockstep_rtf": 2.3, "lockstep_to_inprocess_ratio": 0.60, "lockstep_fallen": False, "replan_count": 11},
    ]
    out = combine(runs)
    assert out["lockstep_rtf"] == 2.3 and out["replan_count"] == 11
    assert out["lockstep_to_inprocess_ratio"] == 0.60
    assert (out["lockstep_to_inprocess_ratio_min"], out["lockstep_to_inprocess_ratio_max"]) == (0.55, 0.66)
    assert out["lockstep_fallen"] is True  # any fall is reported
    assert out["repeats"] == 3


def test_one_run_is_reported_as_it_is() -> None:
    run = {"protocol_to_raw_rtt_ratio": 1.24, "protocol_rtt_samples": 2000}
    assert combine([run]) == run
