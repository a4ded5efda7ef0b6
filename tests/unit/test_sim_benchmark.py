"""The build-time / stepping-rate script runs and reports sane figures (nothing timed is asserted)."""

from __future__ import annotations

from benchmarks import sim as sim_benchmark


def test_benchmark_script_runs_and_reports():
    results = sim_benchmark.main(["--ticks", "20", "--repeats", "1"])
    assert results["build_cold_s"] > 0.0 and results["build_warm_s"] > 0.0
    assert results["bare_steps_per_s"] > 0.0 and results["step_control_steps_per_s"] > 0.0
