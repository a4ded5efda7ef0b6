"""The simulator's running quantile against numpy's inverted-CDF percentile.

The histogram resolves a sample to one bin, so the running value may exceed numpy's by up to one
bin width (it reports the bin's upper edge) and never falls below it."""

from __future__ import annotations

import numpy as np
import pytest

from sim.stats import RunningQuantile


def _check_every_prefix(samples: np.ndarray, q: float, hi: float, n_bins: int) -> None:
    rq = RunningQuantile(q, hi, n_bins)
    for n, x in enumerate(samples, start=1):
        rq.add(float(x))
        expected = float(np.percentile(np.clip(samples[:n], 0.0, hi), 100 * q, method="inverted_cdf"))
        assert expected - 1e-12 <= rq.value <= expected + rq.width + 1e-12, n


def test_p99_of_a_known_sequence_matches_numpy_within_a_bin() -> None:
    # a torque-ratio-like signal: a slow oscillation, a few rare spikes, some ticks at the clamp
    t = np.arange(3000) * 0.005
    ratio = 0.4 + 0.2 * np.sin(2 * np.pi * 0.8 * t) ** 2
    ratio[::97] = 0.95
    ratio[1500:1510] = 1.0
    _check_every_prefix(ratio, 0.99, 1.0, 10_000)


def test_random_samples_in_any_order_match_numpy() -> None:
    rng = np.random.default_rng(7)
    for samples in (rng.uniform(0, 2.0, 700), np.sort(rng.uniform(0, 2.0, 700))[::-1], rng.beta(2, 8, 700)):
        _check_every_prefix(samples, 0.99, 2.0, 1000)
        _check_every_prefix(samples, 0.5, 2.0, 1000)


def test_samples_outside_the_range_count_at_its_ends_and_reset_forgets() -> None:
    rq = RunningQuantile(0.99, 1.0, 100)
    assert rq.value == 0.0
    for _ in range(10):
        rq.add(1.5)
    assert rq.value == pytest.approx(1.0)
    rq.reset()
    assert rq.n == 0 and rq.value == 0.0
    rq.add(-0.5)
    assert rq.value == pytest.approx(0.01)


def test_bad_settings_are_refused() -> None:
    for q, hi, n in ((0.0, 1.0, 10), (1.5, 1.0, 10), (0.9, 0.0, 10), (0.9, float("inf"), 10), (0.9, 1.0, 0)):
        with pytest.raises(ValueError):
            RunningQuantile(q, hi, n)
