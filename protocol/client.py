"""A small client of protocol v1: open a session on a rig, read the model, stream states and
telemetry, send leader targets, switch mode, set config, send a plan, reset, engage or release
the emergency stop.

    with RigClient(rig="default") as c:
        model = c.model()
        c.send_leader((1.0, 0.0, 0.9), grip=True)
        state = c.wait_state(timeout=2.0)

Received messages are decoded and validated; a refused payload is counted in `rejected` and
never raised into the caller's thread.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

import zenoh

from protocol.codec import ProtocolError, decode, encode
from protocol.keys import RigKeys, service_of
from protocol.messages import (
    ConfigReply,
    ControllerTelemetry,
    ErrorReport,
    EstopReply,
    LeaderHand,
    ModeReply,
    PauseReply,
    Plan,
    PlanReply,
    Primitive,
    ResetReply,
    SimModel,
    SimState,
)
from protocol.session import ZenohCfg, close_session, open_session, undeclare_all
from protocol.vocabulary import Mode, PrimitiveKind

M = TypeVar("M")


class QueryFailed(RuntimeError):
    """A query got no reply, or the service refused it (the text says why)."""


class _Stream:
    """Latest value of a subscribed key, plus optional user callbacks (called on zenoh's thread)."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.latest: Any = None
        self.count = 0
        self.callbacks: list[Callable[[Any], None]] = []


class RigClient:
    """A zenoh client of one rig."""

    def __init__(self, rig: str = "default", zcfg: ZenohCfg | None = None,
                 session: zenoh.Session | None = None) -> None:
        self.keys = RigKeys(rig)
        self._own_session = session is None
        self.session = session if session is not None else open_session(zcfg or ZenohCfg())
        self._declared: list[Any] = []
        self._streams: dict[str, _Stream] = {}
        self._leader_pub: zenoh.Publisher | None = None
        self.rejected = 0
        self.last_rejection: ProtocolError | None = None  # the last payload refused, and why

    # -- lifetime ---------------------------------------------------------------------------
    def close(self) -> None:
        undeclare_all(self._declared)
        if self._own_session:
            close_session(self.session)

    def __enter__(self) -> RigClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- queries ----------------------------------------------------------------------------
    def _query(self, key: str, cls: type[M], parameters: dict[str, str] | None = None,
               payload: bytes | None = None, timeout: float = 5.0) -> M:
        selector = key
        if parameters:
            selector += "?" + ";".join(f"{k}={v}" for k, v in parameters.items())
        replies = self.session.get(selector, payload=payload, timeout=timeout)
        for r in replies:
            if r.ok is not None:
                return decode(key, cls, r.ok.payload.to_bytes())
            assert r.err is not None  # a reply is either ok or err
            err = r.err.payload.to_bytes()
            try:
                reason = decode(key, ErrorReport, err).reason
            except ProtocolError:
                reason = err.decode(errors="replace")
            raise QueryFailed(f"{key}: {reason}")
        raise QueryFailed(f"{key}: no reply within {timeout} s (is the service running on rig "
                          f"'{self.keys.rig}'?)")

    def model(self, timeout: float = 5.0) -> SimModel:
        return self._query(self.keys.sim_model, SimModel, timeout=timeout)

    def reset(self, timeout: float = 10.0) -> bool:
        return self._query(self.keys.sim_reset, ResetReply, timeout=timeout).ok

    def pause(self, paused: bool, timeout: float = 5.0) -> bool:
        return self._query(self.keys.sim_pause, PauseReply, {"set": str(paused).lower()},
                           timeout=timeout).paused

    def mode(self, timeout: float = 5.0) -> str:
        return self._query(self.keys.controller_mode, ModeReply, timeout=timeout).mode

    def set_mode(self, mode: Mode | str, timeout: float = 5.0) -> Mode:
        """Switch the controller's planner (`controller/mode?set=`); returns the mode now on."""
        return self._query(self.keys.controller_mode, ModeReply, {"set": str(mode)}, timeout=timeout).mode

    def estop(self, engaged: bool = True, timeout: float = 5.0) -> EstopReply:
        """Engage the controller's emergency stop (`controller/estop?set=true`) or release it
        (`engaged` False); the reply says whether a stop is still engaged, and why."""
        return self._query(self.keys.controller_estop, EstopReply, {"set": str(bool(engaged)).lower()},
                           timeout=timeout)

    def estop_state(self, timeout: float = 5.0) -> EstopReply:
        """Whether the controller's safety stop is engaged, and why (`controller/estop`)."""
        return self._query(self.keys.controller_estop, EstopReply, timeout=timeout)

    def config(self, timeout: float = 5.0) -> dict[str, float]:
        return dict(self._query(self.keys.controller_config, ConfigReply, timeout=timeout).params)

    def set_config(self, timeout: float = 5.0, **params: float) -> dict[str, float]:
        args = {k: repr(float(v)) for k, v in params.items()}
        return dict(self._query(self.keys.controller_config, ConfigReply, args, timeout=timeout).params)

    def send_plan(self, primitives: Iterable[Primitive | tuple[str, float, float]], start: bool = True,
                  timeout: float = 5.0) -> PlanReply:
        prims = tuple(p if isinstance(p, Primitive) else Primitive(PrimitiveKind(p[0]), p[1], p[2]) for p in primitives)
        payload = encode(Plan(t=time.time(), primitives=prims, start=start))
        return self._query(self.keys.controller_plan, PlanReply, payload=payload, timeout=timeout)

    def alive(self, timeout: float = 2.0) -> set[str]:
        """The services whose `alive/<service>` liveliness tokens are up."""
        names = set()
        for r in self.session.liveliness().get(self.keys.alive("*"), timeout=timeout):
            if r.ok is not None:
                name = service_of(str(r.ok.key_expr))
                if name is not None:
                    names.add(name)
        return names

    def wait_alive(self, services: Iterable[str], timeout: float = 30.0) -> set[str]:
        """Wait until every named service is alive; returns the set up (raises on timeout)."""
        wanted = set(services)
        deadline = time.monotonic() + timeout
        up: set[str] = set()
        while time.monotonic() < deadline:
            up = self.alive(timeout=1.0)
            if wanted <= up:
                return up
            time.sleep(0.1)
        raise QueryFailed(f"services not alive after {timeout} s: {', '.join(sorted(wanted - up))}")

    # -- streams ----------------------------------------------------------------------------
    def _stream(self, key: str, cls: type) -> _Stream:
        if key in self._streams:
            return self._streams[key]
        stream = _Stream()

        def on_sample(sample: zenoh.Sample) -> None:
            self._receive(key, cls, stream, sample.payload.to_bytes())

        self._declared.append(self.session.declare_subscriber(key, on_sample))
        self._streams[key] = stream
        return stream

    def _receive(self, key: str, cls: type, stream: _Stream, payload: bytes) -> None:
        """Decode a payload received on `key`: the stream's latest value and its callbacks, or a
        rejection counted (and kept in `last_rejection`)."""
        try:
            msg: Any = decode(key, cls, payload)
        except ProtocolError as exc:
            self.rejected += 1
            self.last_rejection = exc
            return
        with stream.cond:
            stream.latest = msg
            stream.count += 1
            stream.cond.notify_all()
        for cb in list(stream.callbacks):
            cb(msg)

    def on_state(self, callback: Callable[[SimState], None]) -> None:
        self._stream(self.keys.sim_state, SimState).callbacks.append(callback)

    def on_telemetry(self, callback: Callable[[ControllerTelemetry], None]) -> None:
        self._stream(self.keys.controller_telemetry, ControllerTelemetry).callbacks.append(callback)

    def on_error(self, callback: Callable[[ErrorReport], None]) -> None:
        self._stream(self.keys.errors("*"), ErrorReport).callbacks.append(callback)

    def _wait(self, key: str, cls: type[M], timeout: float,
              predicate: Callable[[M], bool] | None) -> M:
        stream = self._stream(key, cls)
        deadline = time.monotonic() + timeout
        with stream.cond:
            seen = stream.count
            while True:
                if stream.count > seen:
                    seen = stream.count
                    if predicate is None or predicate(stream.latest):
                        return stream.latest
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"no matching message on {key} within {timeout} s")
                stream.cond.wait(remaining)

    def wait_state(self, timeout: float = 5.0,
                   predicate: Callable[[SimState], bool] | None = None) -> SimState:
        """The next `sim/state` (that satisfies `predicate`, if given)."""
        return self._wait(self.keys.sim_state, SimState, timeout, predicate)

    def wait_telemetry(self, timeout: float = 5.0,
                       predicate: Callable[[ControllerTelemetry], bool] | None = None) -> ControllerTelemetry:
        return self._wait(self.keys.controller_telemetry, ControllerTelemetry, timeout, predicate)

    def latest_state(self) -> SimState | None:
        return self._stream(self.keys.sim_state, SimState).latest

    def latest_telemetry(self) -> ControllerTelemetry | None:
        return self._stream(self.keys.controller_telemetry, ControllerTelemetry).latest

    # -- leading ----------------------------------------------------------------------------
    def send_leader(self, pos: Iterable[float], grip: bool = True, t: float | None = None) -> None:
        """Publish a `leader/hand` target (world, m); `t` defaults to the wall clock."""
        if self._leader_pub is None:
            self._leader_pub = self.session.declare_publisher(
                self.keys.leader_hand, congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            self._declared.append(self._leader_pub)
        msg = LeaderHand(t=time.time() if t is None else t, pos=tuple(float(p) for p in pos), grip=grip)
        self._leader_pub.put(encode(msg))
