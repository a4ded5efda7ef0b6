"""Running statistics the simulator keeps over the ticks since a reset, in constant memory and time.

`RunningQuantile` is a fixed histogram over [0, hi] with a cursor on the bin that holds the
quantile's order statistic: adding a sample is an index, an increment and (almost always) a
step or two of the cursor, so a tick pays a few hundred nanoseconds however long the run.
"""

from __future__ import annotations

import math


class RunningQuantile:
    """The q-quantile of the samples added since `reset()`, to within one bin width of [0, hi].

    The quantile is the inverted-CDF one (numpy's `method="inverted_cdf"`): the smallest sample
    value v such that at least a fraction q of the samples are <= v. `value` gives the upper edge
    of the bin holding it, so it never understates (error in [0, hi / n_bins]). Samples outside
    [0, hi] count in the first or last bin.
    """

    def __init__(self, q: float, hi: float, n_bins: int) -> None:
        if not 0.0 < q <= 1.0:
            raise ValueError(f"quantile q must be in (0, 1], got {q}")
        if not hi > 0.0 or not math.isfinite(hi):
            raise ValueError(f"histogram upper bound must be positive and finite, got {hi}")
        if n_bins < 1:
            raise ValueError(f"at least one bin, got {n_bins}")
        self.q = q
        self.width = hi / n_bins  # [unit of the samples]
        self._inv_width = n_bins / hi
        self._last = n_bins - 1
        self.reset()

    def reset(self) -> None:
        self._hist = [0] * (self._last + 1)
        self.n = 0
        self._bin = 0  # the bin of the quantile's order statistic
        self._below = 0  # samples in the bins under `_bin`

    def add(self, x: float) -> None:
        k = int(x * self._inv_width) if x > 0.0 else 0
        if k > self._last:
            k = self._last
        hist = self._hist
        hist[k] += 1
        self.n += 1
        if k < self._bin:
            self._below += 1
        # 0-based rank of the order statistic: ceil(q n) - 1, rounded first so that q n landing on
        # an integer in exact arithmetic is not pushed one rank up by the float product
        i = math.ceil(round(self.q * self.n, 9)) - 1
        b, below = self._bin, self._below
        while i >= below + hist[b]:
            below += hist[b]
            b += 1
        while i < below:
            b -= 1
            below -= hist[b]
        self._bin, self._below = b, below

    @property
    def value(self) -> float:
        """The quantile (the upper edge of its bin); 0.0 before any sample."""
        return (self._bin + 1) * self.width if self.n else 0.0
