"""Filters of the measured signals, sampled at the control rate: pure objects, no clock.

`StepNotch` takes the walker's step frequency out of a velocity: every step shakes the beam, and
so the object's velocity, at that frequency (the paper's Fig. 6 oscillations).
"""

from __future__ import annotations

import math

MAX_TICKS = 200  # samples of a held input filtered one by one; longer gaps are cut there


class StepNotch:
    """A second-order notch filter: a signal sampled every `dt` [s] without its component at
    `f0` [Hz] (the walker's step frequency), unit gain at zero frequency; `Q` sets the width
    (the band within about f0/Q of f0 is damped; at low frequency it delays by about
    1/(2π f0 Q) [s]); Q = 0 passes the signal through. The digital biquad of the bilinear
    transform, prewarped at f0 (R. Bristow-Johnson's audio EQ cookbook)."""

    def __init__(self, f0: float, dt: float, Q: float) -> None:
        self.f0, self.dt = f0, dt
        self._x = [0.0, 0.0]  # the last two inputs
        self._y = [0.0, 0.0]  # the last two outputs
        self.set_Q(Q)

    def set_Q(self, Q: float) -> None:
        """Use the quality factor Q from the next step on, keeping the filter's state."""
        self.Q = Q
        if Q <= 0.0:
            return
        w0 = 2.0 * math.pi * self.f0 * self.dt
        alpha = math.sin(w0) / (2.0 * Q)
        c = -2.0 * math.cos(w0) / (1.0 + alpha)
        self._b = (1.0 / (1.0 + alpha), c, 1.0 / (1.0 + alpha))
        self._a = (c, (1.0 - alpha) / (1.0 + alpha))

    def prime(self, u: float) -> None:
        """Start at rest on a constant input u (the notch's gain at zero frequency is one)."""
        self._x = [u, u]
        self._y = [u, u]

    def step(self, u: float, ticks: int = 1) -> float:
        """The filtered value after `ticks` samples of u (an input held over skipped ticks)."""
        for _ in range(min(ticks, MAX_TICKS)):
            if self.Q <= 0.0:
                y = u
            else:
                (b0, b1, b2), (a1, a2) = self._b, self._a
                y = b0 * u + b1 * self._x[0] + b2 * self._x[1] - a1 * self._y[0] - a2 * self._y[1]
            self._x = [u, self._x[0]]
            self._y = [y, self._y[0]]
        return self._y[0]
