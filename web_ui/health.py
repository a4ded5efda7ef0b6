"""Service health as the UI sees it: tokens up, rates, latency from a drag to the simulator, refused
payloads, the last errors. Pure (times are passed in), rendered as markdown for the panel.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from protocol.keys import SERVICES, split_key
from protocol.messages import ErrorReport, SimState


def percentile(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else math.nan


class Latency:
    """Drag -> simulator latency from `leader_stamp` echoes.

    The UI stamps each `leader/hand` with a wall time (the drag event's, or the send time of a hold
    re-send) and notes it here; when a `sim/state` first carries a new `leader_stamp` that the UI
    sent, latency = the state's arrival (wall) - that stamp.
    """

    def __init__(self, keep: int = 512) -> None:
        self._sent: collections.OrderedDict[float, str] = collections.OrderedDict()
        self._keep = keep
        self.last_stamp: float | None = None
        self.samples: dict[str, collections.deque[float]] = collections.defaultdict(
            lambda: collections.deque(maxlen=keep))

    def sent(self, t: float, kind: str) -> None:
        self._sent[t] = kind
        while len(self._sent) > self._keep:
            self._sent.popitem(last=False)

    def seen(self, leader_stamp: float, arrival: float) -> float | None:
        """Feed every state's stamp; returns the latency [s] when a stamp we sent first appears."""
        if leader_stamp == self.last_stamp:
            return None
        self.last_stamp = leader_stamp
        kind = self._sent.pop(leader_stamp, None)
        if kind is None:
            return None
        dt = arrival - leader_stamp
        self.samples[kind].append(dt)
        return dt

    def stats_ms(self, kind: str) -> dict[str, float]:
        s = [1000.0 * v for v in self.samples.get(kind, ())]
        return {"n": len(s), "p50": percentile(s, 50), "p95": percentile(s, 95),
                "last": s[-1] if s else math.nan}


class TickRate:
    """Simulator ticks per wall second over a sliding window; notices ticks going backwards."""

    def __init__(self, window: float = 2.0) -> None:
        self.window = window
        self._q: collections.deque[tuple[float, int, float]] = collections.deque()
        self.restarts = 0

    def add(self, tick: int, sim_t: float, wall: float) -> bool:
        """Returns True when `tick` went backwards (the simulator restarted or was reset)."""
        restarted = bool(self._q) and tick < self._q[-1][1]
        if restarted:
            self._q.clear()
            self.restarts += 1
        self._q.append((wall, tick, sim_t))
        while len(self._q) > 2 and self._q[0][0] < wall - self.window:
            self._q.popleft()
        return restarted

    def rate(self, now: float | None = None) -> float:
        """[ticks/s] wall-clock tick rate (nan until two samples; 0 once no tick came for a whole
        window before `now`, e.g. the simulator stopped)."""
        if now is not None and self._q and now - self._q[-1][0] > self.window:
            return 0.0
        if len(self._q) < 2 or self._q[-1][0] <= self._q[0][0]:
            return math.nan
        return (self._q[-1][1] - self._q[0][1]) / (self._q[-1][0] - self._q[0][0])

    def realtime(self) -> float:
        """Simulated seconds per wall second."""
        if len(self._q) < 2 or self._q[-1][0] <= self._q[0][0]:
            return math.nan
        return (self._q[-1][2] - self._q[0][2]) / (self._q[-1][0] - self._q[0][0])


@dataclass
class Health:
    """Everything the health panel shows."""

    alive: set[str] = field(default_factory=set)
    ticks: TickRate = field(default_factory=TickRate)
    latency: Latency = field(default_factory=Latency)
    cycle_ms: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=200))
    errors: collections.deque[ErrorReport] = field(default_factory=lambda: collections.deque(maxlen=5))
    rejected: int = 0  # payloads refused by the UI's decoder
    last_rejection: str = ""
    ui_hz: float = math.nan  # 3D scene update rate
    state: SimState | None = None
    model_ok: bool = False
    last_state_wall: float = -math.inf
    last_telemetry_wall: float = -math.inf

    def markdown(self, now: float) -> str:
        up = " · ".join(f"{s} ✓" if s in self.alive else f"**{s} ✗**" for s in SERVICES)
        rows = [f"{up}"]
        sim_age = now - self.last_state_wall
        if sim_age > 1.0:
            rows.append(f"sim/state: **none for {sim_age:.0f} s**" if math.isfinite(sim_age)
                        else "sim/state: **none yet**")
        else:
            rt = self.ticks.realtime()
            st = self.state
            flags = []
            if st is not None:
                flags += ["paused"] if st.paused else []
                flags += ["lockstep"] if st.lockstep else []
                flags += ["**FALLEN**"] if st.fallen else []
                flags += ["leader active"] if st.leader_active else ["leader idle"]
            rows.append(f"sim: {self.ticks.rate():.0f} ticks/s, {rt:.2f}× real time"
                        + (f" · {', '.join(flags)}" if flags else ""))
        if self.cycle_ms and now - self.last_telemetry_wall < 1.0:
            c = list(self.cycle_ms)
            rows.append(f"controller: cycle {c[-1]:.2f} ms (p95 {percentile(c, 95):.2f}, max {max(c):.2f})")
        else:
            rows.append("controller/telemetry: **none**")
        d = self.latency.stats_ms("drag")
        h = self.latency.stats_ms("hold")
        if d["n"] or h["n"]:
            rows.append(f"drag→sim: {d['last']:.0f} ms (p50 {d['p50']:.0f}, p95 {d['p95']:.0f}, n {d['n']}) · "
                        f"hold {h['p50']:.0f} ms")
        rows.append(f"UI scene {self.ui_hz:.0f} Hz · refused payloads {self.rejected}")
        return "  \n".join(rows)

    def errors_markdown(self) -> str:
        if not self.errors and not self.last_rejection:
            return "_no errors_"
        lines = [f"- **{e.service}** `{_suffix(e.key)}`: {_short(e.reason)}" for e in reversed(self.errors)]
        if self.last_rejection:
            lines.append(f"- **ui** refused: {_short(self.last_rejection)}")
        return "\n".join(lines)


def _short(text: str, n: int = 140) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 1] + "…"


def _suffix(key: str) -> str:
    """A protocol key without its `cocarry/<rig>/` prefix (any other key unchanged)."""
    parts = split_key(key)
    return parts[1] if parts is not None else key
