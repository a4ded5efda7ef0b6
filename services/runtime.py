"""The thin shell every cocarry service shares: a zenoh session on one rig, a liveliness token,
error reports on `errors/<service>` (at most one per key per second, with the count of those
held back), inboxes that zenoh callbacks only fill, an absolute-time
loop schedule that counts overruns, log lines that repeat at tick rate logged with their counts,
and clean shutdown on SIGINT/SIGTERM.
"""

from __future__ import annotations

import collections
import logging
import os
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import zenoh

from protocol.codec import ProtocolError, decode, encode
from protocol.keys import RigKeys, check_name
from protocol.messages import MAX_STRING_LEN, MAX_T, ErrorReport
from protocol.session import ZenohCfg, close_session, open_session, undeclare_all

T = TypeVar("T")

QUERIES_PER_TICK = 4  # a loop answers at most this many queries a tick (800/s at 200 Hz)


def setup_logging(name: str, verbose: bool = False) -> logging.Logger:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format=f"%(asctime)s {name:>10s} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )
    return logging.getLogger(f"cocarry.{name}")


def stop_on_signals(stop: threading.Event | None = None, log: logging.Logger | None = None) -> threading.Event:
    """Set `stop` (a new event if none) on SIGINT or SIGTERM, saying which in `log` when given;
    returns it.

    The handler itself only writes the signal's number to a pipe; a thread of its own reads it,
    logs and sets the event. Python runs a handler in the main thread between two bytecodes, and
    `Event.set` takes the event's lock: when the signal came while the main thread was inside
    `stop.wait()` taking that same lock back (the loops' `Schedule.sleep`), the handler waited for
    a lock its own thread held and the service never stopped (seen once in CI: `cocarry sim` stuck
    in `Condition._acquire_restore` under `on_signal`)."""
    event = threading.Event() if stop is None else stop
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)

    def on_signal(signum: int, _frame: Any) -> None:
        try:
            os.write(write_fd, bytes((signum,)))
        except OSError:  # the pipe is full: stops are already on their way
            pass

    def relay() -> None:
        while data := os.read(read_fd, 64):
            for signum in data:
                if log is not None:
                    log.info("received %s, shutting down", signal.Signals(signum).name)
                event.set()

    threading.Thread(target=relay, name="signals", daemon=True).start()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    return event


class RepeatedLog:
    """Log lines that can repeat at tick rate (overruns, the command watchdog, refused inputs),
    logged so that a person can read them: the first of each kind at once, then at most one line
    per `period` [s] with how many came meanwhile, and at `close` the total of every kind that
    repeated."""

    def __init__(self, log: logging.Logger, period: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.log = log
        self.period = period
        self._clock = clock
        self._kinds: dict[str, _Kind] = {}

    def warning(self, kind: str, message: str) -> None:
        """One occurrence of `kind` (any stable name), at WARNING; `message` is its latest text."""
        self._count(kind, message, logging.WARNING)

    def info(self, kind: str, message: str) -> None:
        """As `warning`, at INFO."""
        self._count(kind, message, logging.INFO)

    def _count(self, kind: str, message: str, level: int) -> None:
        now = self._clock()
        k = self._kinds.get(kind)
        if k is None:
            self._kinds[kind] = _Kind(message, level, now)
            self.log.log(level, "%s", message)
            return
        k.total += 1
        k.pending += 1
        k.message = message
        if now - k.logged_at >= self.period:
            self.log.log(level, "%s (×%d in the last %.0f s)", message, k.pending, now - k.logged_at)
            k.pending, k.logged_at = 0, now

    def close(self) -> None:
        """Log the total of every kind that came more than once."""
        for k in self._kinds.values():
            if k.total > 1:
                self.log.log(k.level, "%s (×%d in all)", k.message, k.total)
        self._kinds.clear()


@dataclass
class _Kind:
    message: str
    level: int
    logged_at: float  # [s] when a line of this kind was last logged
    total: int = 1
    pending: int = 0  # since the last line


class ReportLimiter:
    """At most one `errors/<service>` report per key per `period` [s], however fast bad input comes.

    `admit` says whether a refusal on a key is reported now: the first at once; those that follow
    within the period are held back, counted, and the latest of them is reported once the period
    is up (by `due`, which the service's loop calls every tick), saying how many more came. A
    refusal after a quiet period is again reported at once. `refused` counts every refusal per
    key, reported or not.
    """

    def __init__(self, period: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period = period
        self._clock = clock
        self.refused: collections.Counter[str] = collections.Counter()
        self._last: dict[str, float] = {}  # [s] when a report on the key last went out
        self._held: dict[str, _Held] = {}  # refusals since then, not reported

    def admit(self, key: str, text: str, t: float = 0.0) -> str | None:
        """The text to report now for a refusal on `key` (`text`, with the count of those held
        back before it), or None: held back, to be reported by `due`."""
        now = self._clock()
        self.refused[key] += 1
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            held = self._held.get(key)
            if held is None:
                self._held[key] = _Held(text, t)
            else:
                held.n, held.text, held.t = held.n + 1, text, t
            return None
        self._last[key] = now
        held = self._held.pop(key, None)
        return text if held is None or last is None else _with_count(text, held.n, now - last)

    def due(self, every: bool = False) -> list[tuple[str, str, float]]:
        """(key, text, t) of the held-back refusals whose key's period is up (`every`: all of
        them), the latest of each key with the count of the others."""
        if not self._held:
            return []
        now = self._clock()
        out = []
        for key, held in list(self._held.items()):
            last = self._last[key]
            if every or now - last >= self.period:
                del self._held[key]
                self._last[key] = now
                out.append((key, _with_count(held.text, held.n - 1, now - last), held.t))
        return out


@dataclass
class _Held:
    text: str  # the latest refusal held back
    t: float  # [s] its time stamp
    n: int = 1  # refusals held back


def _with_count(text: str, others: int, since: float) -> str:
    return f"{text} (and {others} more refused on this key in the last {since:.1f} s)" if others else text


@dataclass(frozen=True)
class Received:
    """A raw sample as a callback saw it: decoded later, in the service's loop."""

    key: str
    payload: bytes
    wall_time: float  # [s] time.monotonic() at reception


class LatestSlot(Generic[T]):
    """Holds only the newest value; `wait` blocks until one newer than the last `take` arrives.

    Built on `queue.SimpleQueue` (C, no Python-level Condition): a put from a zenoh callback and
    the wake-up of the waiting loop stay in C, which matters on the lockstep path where every
    tick crosses two of these. Values not taken yet stay queued (at most `backlog`); take and
    wait return the newest and drop the rest.
    """

    def __init__(self, backlog: int = 8) -> None:
        self._queue: queue.SimpleQueue[T] = queue.SimpleQueue()
        self._backlog = backlog

    def put(self, value: T) -> None:
        q = self._queue
        q.put(value)
        if q.qsize() > self._backlog:  # nobody is taking: keep only the newest few
            try:
                q.get_nowait()
            except queue.Empty:
                pass

    def _newest(self, first: T) -> T:
        value, q = first, self._queue
        while q.qsize():
            try:
                value = q.get_nowait()
            except queue.Empty:  # trimmed by put() meanwhile (only ever past `backlog` values)
                break
        return value

    def take_all(self) -> list[T]:
        """Every value not taken yet (at most `backlog`), oldest first."""
        values, q = [], self._queue
        while q.qsize():
            try:
                values.append(q.get_nowait())
            except queue.Empty:
                break
        return values

    def wait_all(self, timeout: float) -> list[T]:
        """As `take_all`, waiting up to `timeout` [s] for a first value (empty on timeout)."""
        try:
            first = self._queue.get(timeout=timeout)
        except queue.Empty:
            return []
        return [first, *self.take_all()]

    def take(self) -> T | None:
        """The newest value if it was not taken yet, else None."""
        if not self._queue.qsize():  # the idle path without raising queue.Empty
            return None
        try:
            return self._newest(self._queue.get_nowait())
        except queue.Empty:
            return None

    def wait(self, timeout: float) -> T | None:
        """Wait up to `timeout` [s] for a value not yet taken; take and return it (None on timeout)."""
        try:
            first = self._queue.get(timeout=timeout)
        except queue.Empty:
            return None
        return self._newest(first)


class Inbox(Generic[T]):
    """A bounded FIFO that callbacks append to and the loop drains; counts what it dropped."""

    def __init__(self, maxlen: int = 1024) -> None:
        self._dq: collections.deque[T] = collections.deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self.dropped = 0

    def put(self, item: T) -> None:
        with self._lock:
            if len(self._dq) == self._dq.maxlen:
                self.dropped += 1
            self._dq.append(item)

    def drain(self) -> list[T]:
        if not self._dq:  # a plain read (atomic under the GIL): no lock on the idle path
            return []
        with self._lock:
            items = list(self._dq)
            self._dq.clear()
        return items


class QueryInbox:
    """The queries waiting on some queryables, drained by the loop.

    Each queryable queues its queries in a zenoh ring channel of `capacity` (the oldest dropped
    unanswered beyond it): zenoh fills it without running Python, so a flood of queries does not
    make zenoh's receiving thread wait for the interpreter, which would hold up the samples
    behind them (a controller's `sim/state`: its commands would come late).
    """

    def __init__(self, capacity: int = 64) -> None:
        self.capacity = capacity
        self._queryables: list[zenoh.Queryable[Any]] = []

    def add(self, queryable: zenoh.Queryable[Any]) -> None:
        self._queryables.append(queryable)

    def drain(self) -> list[zenoh.Query]:
        out = []
        for q in self._queryables:
            while (query := q.try_recv()) is not None:
                out.append(query)
        return out


class Schedule:
    """An absolute-time loop schedule: `next_t += dt`; a tick that overruns is counted and the
    schedule re-anchors instead of catching up."""

    def __init__(self, dt: float, clock: Callable[[], float] = time.monotonic) -> None:
        if not dt > 0:
            raise ValueError(f"loop period must be positive, got {dt}")
        self.dt = dt
        self._clock = clock
        self.next_t = clock() + dt
        self.overruns = 0

    def sleep(self, stop: threading.Event | None = None) -> bool:
        """Sleep until the next tick time (or until `stop` is set); True if this tick overran."""
        now = self._clock()
        if now > self.next_t + self.dt:
            self.overruns += 1
            self.next_t = now + self.dt
            return True
        delay = self.next_t - now
        if delay > 0:
            if stop is not None:
                stop.wait(delay)
            else:
                time.sleep(delay)
        self.next_t += self.dt
        return False


class Service:
    """A zenoh-connected service on one rig: session, liveliness token, error reports, stop flag."""

    def __init__(self, name: str, rig: str, zcfg: ZenohCfg, log: logging.Logger) -> None:
        check_name("service", name)
        self.name = name
        self.keys = RigKeys(rig)
        self.log = log
        self.stop = threading.Event()
        self._declared: list[Any] = []
        log.info("opening zenoh session (mode %s, connect %s, listen %s)", zcfg.mode,
                 ",".join(zcfg.connect) or "-", ",".join(zcfg.listen) or "-")
        self.session = open_session(zcfg)
        self._errors_pub = self.session.declare_publisher(
            self.keys.errors(name), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.repeated = RepeatedLog(log)
        self.limiter = ReportLimiter()
        self.last_refusal = ""  # the text of the last refusal, reported or held back

    def announce(self) -> None:
        """Declare the liveliness token `alive/<service>`: call once the service is ready."""
        self._declared.append(self.session.liveliness().declare_token(self.keys.alive(self.name)))
        self.log.info("ready: liveliness token %s", self.keys.alive(self.name))

    def declare(self, obj: Any) -> Any:
        """Keep a declared zenoh entity alive for the service's lifetime."""
        self._declared.append(obj)
        return obj

    def subscribe(self, key: str, sink: Callable[[Received], None]) -> None:
        """Subscribe to `key`; the callback only wraps the raw sample and hands it to `sink`."""

        def on_sample(sample: zenoh.Sample) -> None:
            sink(Received(str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

        self.declare(self.session.declare_subscriber(key, on_sample))

    def watch_alive(self, service: str, sink: Callable[[bool], None]) -> None:
        """Follow `service`'s liveliness token: `sink(True)` when it appears, `sink(False)` when
        it goes (its process ended or was killed, or its link broke); the callback only hands
        the news on."""

        def on_change(sample: zenoh.Sample) -> None:
            sink(sample.kind == zenoh.SampleKind.PUT)

        self.declare(self.session.liveliness().declare_subscriber(self.keys.alive(service), on_change))

    def queryable(self, key: str, inbox: QueryInbox) -> None:
        """Queries on `key` are queued on `inbox` and answered from the service's loop."""
        inbox.add(self.declare(self.session.declare_queryable(key, zenoh.handlers.RingChannel(inbox.capacity))))

    def publisher(self, key: str, block: bool = True, express: bool = True) -> zenoh.Publisher:
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        return self.declare(self.session.declare_publisher(key, congestion_control=cc, express=express))

    def report(self, key: str, reason: str | Exception, t: float = 0.0) -> None:
        """Publish an `errors/<service>` report and log it (rate-limited).

        An exception is a refused input (a `ProtocolError`, or a `ValueError` saying what is
        wrong): at most one report per key per second goes out (`ReportLimiter`), saying how
        many more were held back. A sentence is a condition the service noticed itself (a
        watchdog, a timeout): rare, so always sent.
        """
        text = reason_text(reason)
        if isinstance(reason, Exception):
            self.last_refusal = text
            admitted = self.limiter.admit(key, text, t)
            if admitted is None:
                return
            text = admitted
        self._publish_report(key, text, t)

    def flush_reports(self, every: bool = False) -> None:
        """Report the refusals held back whose period is up (`every`: all): call every tick."""
        for key, text, t in self.limiter.due(every):
            self._publish_report(key, text, t)

    def _publish_report(self, key: str, text: str, t: float) -> None:
        msg = ErrorReport(t=_stamp(t), service=self.name, key=_fit(key), reason=_fit(text))
        try:
            self._errors_pub.put(encode(msg))
        except Exception as exc:  # the session may be closing
            self.log.debug("could not publish error report: %s", exc)
        self.repeated.warning(f"errors/{key}", f"errors/{self.name}: {key}: {text}")

    def take_queries(self, inbox: QueryInbox, limit: int = QUERIES_PER_TICK) -> list[zenoh.Query]:
        """The oldest `limit` queries waiting on `inbox`, to answer this tick; the others are
        dropped unanswered (their queriers see no reply) and reported, so that a flood of
        queries costs a tick a bounded time."""
        queries = inbox.drain()
        for query in queries[limit:]:
            key = str(query.key_expr)
            query.drop()
            self.report(key, ValueError(f"dropped unanswered: more than {limit} queries in one tick"))
        return queries[:limit]

    def decode_or_report(self, item: Received, cls: type[T]) -> T | None:
        try:
            return decode(item.key, cls, item.payload)
        except ProtocolError as exc:
            self.report(item.key, exc)
            return None

    def install_signal_handlers(self) -> None:
        stop_on_signals(self.stop, self.log)

    def close(self) -> None:
        self.flush_reports(every=True)  # the tail of a burst
        undeclare_all(self._declared)
        close_session(self.session)  # one that never returns is reported by `cocarry` as it exits
        self.repeated.close()
        self.log.info("stopped")


def reason_text(reason: str | Exception) -> str:
    """The words of a refusal: a `ProtocolError`'s field and reason (its key is said apart)."""
    if isinstance(reason, ProtocolError):
        return f"field '{reason.field}': {reason.reason}" if reason.field else reason.reason
    return str(reason)


def _fit(text: str) -> str:
    """`text` cut to what an `ErrorReport` field holds: a refused value quoted at length would
    make receivers refuse the report itself."""
    return text if len(text) <= MAX_STRING_LEN else text[: MAX_STRING_LEN - 1] + "…"


def _stamp(t: float) -> float:
    return min(max(0.0, float(t)), MAX_T)


def not_answered(key: str, answered: Iterable[str]) -> ValueError:
    """The refusal of a query that reached a queryable without naming it: a wildcard such as
    `cocarry/<rig>/sim/*` reaches every queryable it matches, and none acts on it (a wildcard
    must never reset a simulator); the querier is told which keys are answered."""
    return ValueError(f"{key}: not answered (a wildcard reaches no action here); "
                      f"ask one of {', '.join(answered)}")


def check_query(query: zenoh.Query, takes: tuple[str, ...] | None, payload: bool) -> None:
    """Refuse (ValueError) a query with a parameter other than `takes` (None: any name; zenoh's
    own, which start with '_', aside) or, unless `payload`, with a payload: a reset with garbage
    attached is not a reset."""
    key = str(query.key_expr)
    if not payload and query.payload is not None and len(query.payload):
        raise ValueError(f"{key} takes no payload, got {len(query.payload)} bytes")
    if takes is None:
        return
    # zenoh 1.10's stub types Parameters.__iter__ as returning a list (it yields pairs)
    for name, _ in query.parameters:  # type: ignore[attr-defined]
        if name not in takes and not name.startswith("_"):
            known = f"only {', '.join(repr(k) for k in takes)}" if takes else "none"
            raise ValueError(f"parameter {name[:64]!r} is not one that {key} takes ({known})")


def reply(query: zenoh.Query, msg: Any) -> None:
    query.reply(query.key_expr, encode(msg))


def reply_error(query: zenoh.Query, service: str, reason: str, t: float = 0.0) -> None:
    query.reply_err(encode(ErrorReport(t=_stamp(t), service=service, key=_fit(str(query.key_expr)),
                                       reason=_fit(reason))))
