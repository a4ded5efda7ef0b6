"""The thin shell every cocarry service shares: a zenoh session on one rig, a liveliness token,
error reports on `errors/<service>`, inboxes that zenoh callbacks only fill, an absolute-time
loop schedule that counts overruns, and clean shutdown on SIGINT/SIGTERM.
"""

from __future__ import annotations

import collections
import ctypes
import logging
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import zenoh

from protocol.codec import ProtocolError, decode, encode
from protocol.keys import RigKeys, check_name
from protocol.messages import ErrorReport
from protocol.session import ZenohCfg, close_session, open_session

T = TypeVar("T")


def setup_logging(name: str, verbose: bool = False) -> logging.Logger:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format=f"%(asctime)s {name:>10s} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )
    return logging.getLogger(f"cocarry.{name}")


@dataclass(frozen=True)
class Received:
    """A raw sample as a callback saw it: decoded later, in the service's loop."""

    key: str
    payload: bytes
    wall_time: float  # [s] time.monotonic() at reception


def die_with_parent() -> None:
    """For `subprocess.Popen(preexec_fn=...)`: the child gets SIGTERM when its parent dies, so a
    killed launcher, benchmark or test never leaves orphans (Linux; a no-op elsewhere)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def spawn_cocarry(*args: str, quiet: bool = False, **popen_kw: Any) -> subprocess.Popen:
    """Start `cocarry ARGS...` (this interpreter) in its own process group, dying with its parent."""
    if quiet:
        popen_kw.setdefault("stdout", subprocess.DEVNULL)
        popen_kw.setdefault("stderr", subprocess.DEVNULL)
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], start_new_session=True,
                            preexec_fn=die_with_parent, **popen_kw)


def interrupt(proc: subprocess.Popen, timeout: float = 15.0) -> bool:
    """SIGINT a process group, as Ctrl-C would, and wait; after `timeout` [s] ask it for its
    stacks (SIGUSR1) and SIGKILL it. True if it stopped on SIGINT (or had already stopped)."""
    if proc.poll() is not None:
        return True
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
        return True
    except subprocess.TimeoutExpired:
        # `cocarry` dumps its threads' stacks on SIGUSR1 (services.cli): say where it hung
        os.killpg(proc.pid, signal.SIGUSR1)
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return False


def rss_mb(pid: int | str = "self") -> float:
    """Resident set size of a process [MiB] (Linux /proc)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def free_port() -> int:
    """A TCP port free on loopback right now (for tests and benchmarks)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 15.0, host: str = "127.0.0.1",
              alive: Callable[[], bool] | None = None) -> None:
    """Block until something accepts TCP connections on host:port; raise TimeoutError after
    `timeout` [s], or RuntimeError as soon as `alive()` (the process expected to listen) is false."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if alive is not None and not alive():
            raise RuntimeError(f"the process that should listen on {host}:{port} has exited")
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listening on {host}:{port} after {timeout} s")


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
        self._value: T | None = None
        self.count = 0

    def put(self, value: T) -> None:
        self._value = value
        self.count += 1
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

    def take(self) -> T | None:
        """The newest value if it was not taken yet, else None."""
        if not self._queue.qsize():  # the idle path without raising queue.Empty
            return None
        try:
            return self._newest(self._queue.get_nowait())
        except queue.Empty:
            return None

    def peek(self) -> T | None:
        """The newest value put, taken or not (None before the first)."""
        return self._value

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
        self.ticks = 0

    def sleep(self, stop: threading.Event | None = None) -> None:
        """Sleep until the next tick time (or until `stop` is set)."""
        self.ticks += 1
        now = self._clock()
        if now > self.next_t + self.dt:
            self.overruns += 1
            self.next_t = now + self.dt
            return
        delay = self.next_t - now
        if delay > 0:
            if stop is not None:
                stop.wait(delay)
            else:
                time.sleep(delay)
        self.next_t += self.dt

    def reanchor(self) -> None:
        self.next_t = self._clock() + self.dt


class RateMeter:
    """Counts events and reports the rate over a sliding window of wall time."""

    def __init__(self, window: float = 2.0) -> None:
        self.window = window
        self._times: collections.deque[float] = collections.deque()

    def tick(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self._times.append(now)
        while self._times and self._times[0] < now - self.window:
            self._times.popleft()

    def rate(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        while self._times and self._times[0] < now - self.window:
            self._times.popleft()
        return len(self._times) / self.window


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
        self._last_log: dict[str, float] = {}
        self.errors_reported = 0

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

    def queryable(self, key: str, inbox: Inbox[zenoh.Query]) -> None:
        """Queries on `key` are queued on `inbox` and answered from the service's loop."""
        self.declare(self.session.declare_queryable(key, inbox.put))

    def publisher(self, key: str, block: bool = True, express: bool = True) -> zenoh.Publisher:
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        return self.declare(self.session.declare_publisher(key, congestion_control=cc, express=express))

    def report(self, key: str, reason: str | Exception, t: float = 0.0) -> None:
        """Publish an `errors/<service>` report for a refused input and log it (rate-limited)."""
        if isinstance(reason, ProtocolError):
            text = f"field '{reason.field}': {reason.reason}" if reason.field else reason.reason
        else:
            text = str(reason)
        self.errors_reported += 1
        msg = ErrorReport(t=max(0.0, float(t)), service=self.name, key=key, reason=text)
        try:
            self._errors_pub.put(encode(msg))
        except Exception as exc:  # the session may be closing
            self.log.debug("could not publish error report: %s", exc)
        now = time.monotonic()
        if now - self._last_log.get(key, -1e9) > 1.0:
            self._last_log[key] = now
            self.log.warning("errors/%s: %s: %s", self.name, key, text)

    def decode_or_report(self, item: Received, cls: type[T]) -> T | None:
        try:
            return decode(item.key, cls, item.payload)
        except ProtocolError as exc:
            self.report(item.key, exc)
            return None

    def install_signal_handlers(self) -> None:
        def on_signal(signum: int, _frame: Any) -> None:
            self.log.info("received %s, shutting down", signal.Signals(signum).name)
            self.stop.set()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)

    def close(self) -> None:
        for obj in reversed(self._declared):
            try:
                obj.undeclare()
            except Exception:
                pass
        self._declared.clear()
        close_session(self.session)  # one that never returns is reported by `cocarry` as it exits
        self.log.info("stopped")


def reply(query: zenoh.Query, msg: Any) -> None:
    query.reply(query.key_expr, encode(msg))


def reply_error(query: zenoh.Query, service: str, reason: str, t: float = 0.0) -> None:
    query.reply_err(encode(ErrorReport(t=t, service=service, key=str(query.key_expr), reason=reason)))
