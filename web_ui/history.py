"""The last seconds of the paper's signals for the live plots, and the FSM switch markers. Pure.

Every sample keeps the signals on all three planar axes (x, y, yaw: `web_ui.plots.signal`) and
each axis's FSM switches, so the panel's axis selector redraws at once from what is already here.

The plots follow Bussy et al. 2012: positions x, x_d, x_0, X (Fig. 5), velocities v, v_d, V
(Fig. 6), forces F and F_passive (Fig. 7). uPlot draws one shared x array per chart, so an FSM
switch at time ts is two extra samples at ts in a series of its own, on a scale fixed to
[-1, 1]: the samples are +-MARKER_Y (beyond that range), alternating in sign from one switch to the
next, so each switch is a full-height vertical line and the segments joining two switches run
outside the plot and are clipped. Every other series is NaN at those samples (uPlot joins over
them).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from protocol.messages import FSM_STATES, ControllerTelemetry
from web_ui.plots import AXES, fsm_of, signal

MARKER_Y = 2.0  # beyond the marker scale's [-1, 1] range
SIGNALS = ("x", "x_d", "x_0", "X", "xdot", "v_d", "V", "F", "F_passive")
X_ONLY = {"F_passive"}  # signals the telemetry carries on the transport axis only


@dataclass(frozen=True)
class Figure:
    """One chart: title, signal names (telemetry fields), legend labels (its unit on each axis:
    `web_ui.plots.UNITS`)."""

    key: str
    title: str
    signals: tuple[str, ...]
    labels: tuple[str, ...]

    def on(self, axis: str) -> tuple[tuple[str, str], ...]:
        """(signal, label) pairs this chart draws on `axis`: the telemetry has a passive force
        only on the transport axis (uPlot draws no chart at all with a series of no values)."""
        return tuple((s, lab) for s, lab in zip(self.signals, self.labels, strict=True)
                     if axis == "x" or s not in X_ONLY)


FIGURES = (
    Figure("positions", "Positions (Fig. 5)", ("x", "x_d", "x_0", "X"), ("x", "x_d", "x_0", "X")),
    Figure("velocities", "Velocities (Fig. 6)", ("xdot", "v_d", "V"), ("v", "v_d", "V")),
    Figure("forces", "Forces (Fig. 7)", ("F", "F_passive"), ("F", "F_passive")),
)


class History:
    """Telemetry samples of the last `window` seconds (simulation time), at most one per `min_dt`,
    and the FSM switches; a telemetry time that goes backwards (a restart) starts afresh."""

    def __init__(self, window: float = 20.0, min_dt: float = 0.02) -> None:
        self.window = window  # [s]
        self.min_dt = min_dt  # [s]
        cap = int(math.ceil(window / min_dt)) + 16
        self._t: deque[float] = deque(maxlen=cap)
        self._v: dict[tuple[str, str], deque[float]] = {(a, s): deque(maxlen=cap) for a in AXES for s in SIGNALS}
        # per axis: (t, state entered) of its FSM's switches
        self.switches: dict[str, deque[tuple[float, str]]] = {a: deque(maxlen=256) for a in AXES}
        self.fsm: dict[str, str | None] = dict.fromkeys(AXES)
        self.last_t = -math.inf
        self.restarts = 0

    def clear(self) -> None:
        self._t.clear()
        for d in self._v.values():
            d.clear()
        for sw in self.switches.values():
            sw.clear()
        self.fsm = dict.fromkeys(AXES)
        self.last_t = -math.inf

    def add(self, tel: ControllerTelemetry) -> None:
        """Take one telemetry message (call for every one: switches are detected on all)."""
        if tel.t < self.last_t - 1e-9:
            self.clear()
            self.restarts += 1
        for axis in AXES:
            state = fsm_of(tel, axis)
            last = self.fsm[axis]
            if last is not None and state is not None and state != last:
                self.switches[axis].append((tel.t, state))
            self.fsm[axis] = state
        if self._t and tel.t - self._t[-1] < self.min_dt:
            self.last_t = max(self.last_t, tel.t)
            return
        self.last_t = tel.t
        self._t.append(tel.t)
        for (axis, name), d in self._v.items():
            d.append(signal(tel, name, axis))

    def __len__(self) -> int:
        return len(self._t)

    def chart(self, fig: Figure, max_points: int = 400, axis: str = "x") -> tuple[np.ndarray, ...]:
        """uPlot data for `fig` on `axis`: (t, *signals, *one marker series per FSM state)."""
        t = np.fromiter(self._t, dtype=float, count=len(self._t))
        if len(t) == 0:
            empty = np.zeros(0)
            return (empty,) * (1 + len(fig.on(axis)) + len(FSM_STATES))
        t0 = t[-1] - self.window
        first = int(np.searchsorted(t, t0))
        stride = max(1, int(math.ceil((len(t) - first) / max_points)))
        idx = np.arange(first, len(t), stride)
        if idx[-1] != len(t) - 1:
            idx = np.append(idx, len(t) - 1)
        ts = t[idx]
        values = [np.fromiter(self._v[axis, s], dtype=float, count=len(t))[idx] for s, _ in fig.on(axis)]
        marks = [(mt, st) for mt, st in self.switches[axis] if mt >= t0]
        m = len(marks)
        x = np.concatenate([ts, np.repeat([mt for mt, _ in marks], 2)]) if m else ts
        order = np.argsort(x, kind="stable")
        nan_m = np.full(2 * m, np.nan)
        cols = [np.concatenate([v, nan_m])[order] for v in values]
        for state in FSM_STATES:
            col = np.full(len(ts) + 2 * m, np.nan)
            sign = 1.0
            for k, (_, st) in enumerate(marks):
                if st == state:
                    col[len(ts) + 2 * k] = sign * MARKER_Y
                    col[len(ts) + 2 * k + 1] = -sign * MARKER_Y
                    sign = -sign
            cols.append(col[order])
        return (x[order], *cols)
