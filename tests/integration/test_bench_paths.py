"""The benchmark's own measuring paths (`cocarry bench`), small: they must run where CI runs."""

from __future__ import annotations

import math

import pytest

from benchmarks.bench import bench_recording, lockstep_ceiling, peer_rtt_p50_us


def test_two_peers_round_trip_a_state_sized_payload_through_the_echo_process() -> None:
    # a figure at all means at least half the pings came back, each byte for byte as it was sent
    # (a late echo of an earlier ping does not end a round trip); how fast is the benchmark's to say
    rtt_us = peer_rtt_p50_us(1200, n=100)
    assert math.isfinite(rtt_us) and rtt_us > 0.0


def test_the_lockstep_ceiling_is_the_control_period_over_the_three_sequential_floors() -> None:
    # 5 ms of simulated time per tick; 0.4 ms physics + 0.1 ms IK + 0.5 ms round trip = 1 ms
    assert lockstep_ceiling(0.005, 0.0004, 0.0001, 0.0005) == pytest.approx(5.0)


def test_the_recording_section_writes_both_forms_of_real_states() -> None:
    res = bench_recording(ticks=20, rounds=1)
    for form in ("msgpack", "foxglove", "foxglove_all_joints"):
        assert res[f"record_{form}_us_per_tick"] > 0.0 and res[f"record_{form}_bytes_per_tick"] > 0.0
    # the robot's 66 link transforms at every state are more to write than at every 4th
    assert res["record_foxglove_all_joints_bytes_per_tick"] > res["record_foxglove_bytes_per_tick"]
