"""`cocarry record OUT.mcap` and `cocarry replay OUT.mcap`: every message of a rig into an MCAP
file, and back onto the network with its original timing.

One MCAP channel per key (topic = the full key, message encoding "msgpack", a JSON schema named
after the protocol message class, channel metadata `protocol_version` "1" and `rig`). log_time is
the reception wall time [ns]; publish_time the message's own `t` [ns] when it has one (simulation
time for the simulator and controller, wall time for clients), else log_time. `--foxglove` writes
the form Foxglove opens instead (JSON, FrameTransforms, log time = simulation time: tools.foxglove);
`read_messages` reads both.

The zenoh callback only enqueues the raw sample; the writer loop writes. Chunks are small and
flushed every `--flush-interval` seconds, so a recorder killed with SIGKILL leaves a file that
`read_messages` reads up to its last complete chunk. Queries and their replies are not puts and
are not recorded (controller/mode, sim/reset, ...), with one exception: the recorder asks the
simulator for `sim/model` when it starts, at the first state, and whenever the ticks go back (a
reset or a new simulator), and records each reply on channel `cocarry/<rig>/sim/model` at the
time it came. `cocarry replay` answers `sim/model` queries from those replies (the one in force
at the replayed time), so that a web UI on the replay rig can draw the robot; it does not
republish them as puts. Liveliness tokens are not recorded.
"""

from __future__ import annotations

import argparse
import struct
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import msgpack
import msgspec
import zenoh
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from cfg import Flag, add_flags, check, flag, from_flags, integer, num
from protocol.client import QueryFailed, RigClient
from protocol.codec import PROTOCOL_VERSION, ProtocolError, decode
from protocol.keys import ALIVE, DEFAULT_RIG, REPLAY_RIG, SIM_MODEL, SIM_STATE, RigKeys, split_key
from protocol.messages import SimModel, message_class_for
from protocol.schemas import json_schema
from protocol.session import add_zenoh_args, close_session, open_session, zenoh_cfg_from_args
from services.runtime import Inbox, check_query, reply, reply_error, stop_on_signals
from services.security import REPLAY_ROLE

if TYPE_CHECKING:  # tools.foxglove builds on this module: imported where the Foxglove form is written
    from tools.foxglove import FoxgloveSink

MESSAGE_ENCODING = "msgpack"
JSON_ENCODING = "json"  # the Foxglove form's (tools.foxglove)
SCHEMA_ENCODING = "jsonschema"
PROFILE = "cocarry"
DEFAULT_CHUNK_KIB = 128  # [KiB] uncompressed chunk size
DEFAULT_FLUSH_S = 0.5  # [s] at most this much is lost when the recorder is killed
# what reading a recording cut short raises (a recorder killed mid-chunk)
_TRUNCATION_ERRORS: tuple[type[Exception], ...] = (McapError, EOFError, struct.error, ValueError, MemoryError)
try:  # the error zstandard raises on a chunk cut short
    from zstandard import ZstdError

    _TRUNCATION_ERRORS += (ZstdError,)
except ImportError:  # pragma: no cover - mcap then cannot read zstd chunks at all
    pass


_MSGPACK = msgspec.msgpack.Encoder()

# -- writing --------------------------------------------------------------------------------------


def _tick_of(payload: bytes) -> int | None:
    """A `sim/state` payload's `tick`, or None when it has none (a payload the protocol refuses)."""
    try:
        data = msgpack.unpackb(payload, raw=False)
    except Exception:
        return None
    tick = data.get("tick") if isinstance(data, dict) else None
    return tick if isinstance(tick, int) and not isinstance(tick, bool) else None


class ModelAsker:
    """Asks the rig's simulator for `sim/model` and hands each reply to `deliver` (key, payload,
    reception wall time [ns]), as if it had been put: at `start`, and from `saw_state` at the
    first state and whenever the ticks go back. One query at a time; a simulator that never
    answers is asked again at the next of those moments only."""

    TIMEOUT_S = 5.0  # [s] a query's reply timeout

    def __init__(self, session: zenoh.Session, keys: RigKeys,
                 deliver: Callable[[tuple[str, bytes, int]], None]) -> None:
        self.session = session
        self.key = keys.sim_model
        self.deliver = deliver
        self.asked = 0
        self.answered = 0
        self._pending = False
        self._last_tick: int | None = None

    def start(self) -> None:
        self._ask()

    def saw_state(self, payload: bytes) -> None:
        tick = _tick_of(payload)
        if tick is None:
            return
        first, last = self._last_tick is None, self._last_tick
        self._last_tick = tick
        if (first and not self.answered) or (last is not None and tick < last):
            self._ask()

    def _ask(self) -> None:
        if self._pending:
            return
        self._pending = True
        self.asked += 1
        try:
            self.session.get(self.key, zenoh.handlers.Callback(self._on_reply, self._done), timeout=self.TIMEOUT_S)
        except zenoh.ZError:
            self._pending = False

    def _on_reply(self, reply: zenoh.Reply) -> None:
        if reply.ok is not None:
            self.answered += 1
            self.deliver((self.key, reply.ok.payload.to_bytes(), time.time_ns()))

    def _done(self) -> None:  # the query is over: its replies are in, or it timed out
        self._pending = False


def _publish_time(payload: bytes, default: int) -> int:
    """The message's `t` [ns] when it is a msgpack map with a number `t` >= 0, else `default`."""
    try:
        data = msgpack.unpackb(payload, raw=False)
        t = data.get("t") if isinstance(data, dict) else None
    except Exception:  # a payload the protocol would refuse is still recorded as it came
        return default
    if isinstance(t, (int, float)) and not isinstance(t, bool) and 0 <= t < 1e10:
        return int(round(t * 1e9))
    return default


class McapSink:
    """Writes raw protocol payloads into an MCAP file, one channel per key; `channel` and `add`
    write any channel (the Foxglove form's)."""

    def __init__(self, out: BinaryIO, rig: str, chunk_size: int = DEFAULT_CHUNK_KIB * 1024,
                 form: str = MESSAGE_ENCODING) -> None:
        self.rig = rig
        self._keys = RigKeys(rig)
        self._out = out
        self._writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="cocarry record")
        self._writer.add_metadata("cocarry", {"rig": rig, "protocol_version": str(PROTOCOL_VERSION),
                                              "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "form": form})
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.count = 0
        self.per_key: dict[str, int] = {}

    def channel(self, topic: str, message_encoding: str, schema: tuple[str, bytes] | None) -> int:
        """The id of `topic`'s channel, registered with its schema (name, JSON schema) on first use."""
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        schema_id = 0
        if schema is not None:
            name, data = schema
            schema_id = self._schemas.get((name, message_encoding), 0)
            if not schema_id:
                schema_id = self._writer.register_schema(name, SCHEMA_ENCODING, data)
                self._schemas[(name, message_encoding)] = schema_id
        cid = self._writer.register_channel(
            topic, message_encoding, schema_id,
            {"protocol_version": str(PROTOCOL_VERSION), "rig": self.rig},
        )
        self._channels[topic] = cid
        return cid

    def add(self, cid: int, log_time_ns: int, payload: bytes, publish_time_ns: int) -> None:
        seq = self._sequence.get(cid, 0)
        self._sequence[cid] = seq + 1
        self._writer.add_message(cid, log_time_ns, payload, publish_time_ns, seq)

    def write(self, key: str, payload: bytes, log_time_ns: int) -> None:
        """Record a payload received on `key` at wall time `log_time_ns` as it came (msgpack)."""
        cid = self._channels.get(key)
        if cid is None:
            cls = message_class_for(self._keys.suffix_of(key))
            cid = self.channel(key, MESSAGE_ENCODING, None if cls is None else (cls.__name__, json_schema(cls)))
        self.add(cid, log_time_ns, payload, _publish_time(payload, log_time_ns))
        self.count += 1
        self.per_key[key] = self.per_key.get(key, 0) + 1

    def notes(self) -> str:
        """What the closing line adds to the count of messages and channels (nothing here)."""
        return ""

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS (survives SIGKILL)."""
        self._writer.flush()

    def close(self) -> None:
        self._writer.finish()


# -- reading --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Recorded:
    """One recorded message."""

    key: str
    log_time: int  # [ns] reception wall time (the Foxglove form: simulation time, see tools.foxglove)
    publish_time: int  # [ns] the message's `t`
    payload: bytes  # msgpack, as on the wire: a JSON message (the Foxglove form) is read back into msgpack
    schema: str  # the protocol message class name, "" when the key has none


def read_messages(path: str | Path) -> Iterator[Recorded]:
    """Every message of a recording in file order; a truncated file (a recorder killed) is read
    up to its last complete record, without error. CRCs are not checked. Raises ValueError when
    the file is not an MCAP file."""
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=False)
        schemas: dict[int, str] = {}
        channels: dict[int, Channel] = {}
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except InvalidMagic:
                if Path(path).stat().st_size < len(MCAP0_MAGIC):
                    return  # killed before the magic was written: an empty recording
                raise ValueError(f"{path}: not an MCAP file") from None
            except _TRUNCATION_ERRORS:
                return  # a cut tail: what came before is all there is
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is not None:
                    data = bytes(record.data)
                    if ch.message_encoding == JSON_ENCODING:
                        data = msgpack_of_json(data)
                    yield Recorded(ch.topic, record.log_time, record.publish_time, data,
                                   schemas.get(ch.schema_id, ""))


def msgpack_of_json(data: bytes) -> bytes:
    """The msgpack of a JSON message (the same map, floats as floats), or `data` when it is no JSON."""
    try:
        return _MSGPACK.encode(msgspec.json.decode(data))
    except msgspec.DecodeError:
        return data


def decode_messages(path: str | Path) -> Iterator[tuple[str, Any, Recorded]]:
    """(suffix, decoded message, raw) for every recorded message of a protocol key; payloads the
    protocol refuses are skipped."""
    for rec in read_messages(path):
        parts = split_key(rec.key)
        if parts is None:
            continue
        suffix = parts[1]
        cls = message_class_for(suffix)
        if cls is None:
            continue
        try:
            yield suffix, decode(rec.key, cls, rec.payload), rec
        except ProtocolError:
            continue


# -- cocarry record -------------------------------------------------------------------------------


@dataclass(frozen=True)
class FoxgloveCfg:
    """The Foxglove form of a recording (`cocarry record --foxglove`, `cocarry export`; tools.foxglove)."""

    # the robot's link transforms at most this often in simulation time (0: with every state); the
    # world's, the base's, the beam's and the leader hand's come with every state
    joints_period: float = num(0.02, ge=0.0, le=10.0, unit="s")

    def __post_init__(self) -> None:
        check(self)


FOXGLOVE_FLAGS = (Flag("--joints-period", "joints_period",
                       "in the Foxglove form, the robot's link transforms at most this often (0: every state)",
                       metavar="S"),)


@dataclass(frozen=True)
class RecordCfg:
    """`cocarry record`'s settings."""

    # write the Foxglove form (JSON messages, foxglove.FrameTransforms on /tf, simulation time)
    foxglove: bool = flag(False)
    form: FoxgloveCfg = field(default_factory=FoxgloveCfg)
    duration: float = num(0.0, ge=0.0, le=1e7, unit="s")  # stop after this long (0: on Ctrl-C)
    chunk_kib: int = integer(DEFAULT_CHUNK_KIB, ge=1, le=1 << 20, unit="KiB")  # uncompressed chunk size
    # close a chunk and flush at least this often: a killed recorder loses at most this much
    flush_interval: float = num(DEFAULT_FLUSH_S, gt=0.0, le=3600.0, unit="s")

    def __post_init__(self) -> None:
        check(self)


RECORD_FLAGS = (
    Flag("--duration", "duration", "stop after this long (0: on Ctrl-C)"),
    Flag("--chunk-size", "chunk_kib", "uncompressed chunk size", metavar="KIB"),
    Flag("--flush-interval", "flush_interval", "close a chunk and flush at least this often", metavar="S"),
    *FOXGLOVE_FLAGS,
)


@dataclass(frozen=True)
class ReplayCfg:
    """`cocarry replay`'s settings."""

    speed: float = num(1.0, gt=0.0, lt=1000.0, unit="-")  # playback speed factor

    def __post_init__(self) -> None:
        check(self)


REPLAY_FLAGS = (Flag("--speed", "speed", "playback speed factor"),)


def add_record_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="the MCAP file to write")
    parser.add_argument("--rig", default=DEFAULT_RIG, help="rig to record (keys cocarry/<rig>/**)")
    parser.add_argument("--foxglove", action="store_true",
                        help="write the form Foxglove opens: JSON messages with JSON Schemas, the robot's, the "
                             "beam's and the leader hand's poses as foxglove.FrameTransforms on /tf, log time = "
                             "simulation time (protocol/README.md)")
    add_flags(parser, RecordCfg(), RECORD_FLAGS)
    parser.add_argument("--quiet", action="store_true", help="no running count on stderr")
    add_zenoh_args(parser)


class _Status:
    """A running count on stderr: one updating line on a terminal, a line every 5 s otherwise."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self._last = 0.0

    def show(self, text: str, now: float, force: bool = False) -> None:
        if self.quiet:
            return
        if self.tty and (force or now - self._last >= 0.25):
            print(f"\r{text}\033[K", end="", file=sys.stderr, flush=True)
            self._last = now
        elif not self.tty and (force or now - self._last >= 5.0):
            print(text, file=sys.stderr, flush=True)
            self._last = now

    def done(self) -> None:
        if self.tty and not self.quiet:
            print(file=sys.stderr)


def run_record(args: argparse.Namespace) -> int:
    keys = RigKeys(args.rig)
    cfg = from_flags(RecordCfg(foxglove=args.foxglove), args, RECORD_FLAGS)
    if cfg.form != FoxgloveCfg() and not cfg.foxglove:
        raise ValueError("--joints-period sets the Foxglove form's transforms: it needs --foxglove")
    if args.out.parent and not args.out.parent.exists():
        raise ValueError(f"{args.out}: directory {str(args.out.parent)!r} does not exist")
    zcfg = zenoh_cfg_from_args(args)
    stop = stop_on_signals()
    inbox: Inbox[tuple[str, bytes, int]] = Inbox(maxlen=2_000_000)
    alive_prefix = keys.key(ALIVE + "/")

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if sample.kind == zenoh.SampleKind.PUT and not key.startswith(alive_prefix):
            inbox.put((key, sample.payload.to_bytes(), time.time_ns()))

    status = _Status(args.quiet)
    session = open_session(zcfg)  # first: with no router to reach, no empty recording is left behind
    with open(args.out, "wb") as f:
        sink: McapSink | FoxgloveSink
        if cfg.foxglove:
            from tools.foxglove import FoxgloveSink

            sink = FoxgloveSink(f, args.rig, cfg.form, chunk_size=cfg.chunk_kib * 1024)
        else:
            sink = McapSink(f, args.rig, chunk_size=cfg.chunk_kib * 1024)
        sink.flush()
        sub = session.declare_subscriber(keys.all, on_sample)
        asker = ModelAsker(session, keys, inbox.put)
        asker.start()
        print(f"record: recording {keys.all} into {args.out} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        t0 = last_flush = time.monotonic()
        first = True
        try:
            while not stop.is_set():
                stop.wait(0.02)
                items = inbox.drain()
                if first and items:  # said before writing: the Foxglove form loads the robot's frames then
                    first = False
                    print(f"record: first message received ({items[0][0]})", file=sys.stderr, flush=True)
                for key, payload, log_ns in items:
                    sink.write(key, payload, log_ns)
                    if key == keys.sim_state:
                        asker.saw_state(payload)
                now = time.monotonic()
                if now - last_flush >= cfg.flush_interval:
                    sink.flush()
                    last_flush = now
                status.show(f"record: {sink.count} messages on {len(sink.per_key)} keys, "
                            f"{f.tell() / 2**20:.1f} MiB, {now - t0:.0f} s", now)
                if cfg.duration and now - t0 >= cfg.duration:
                    break
        finally:
            sub.undeclare()
            for key, payload, log_ns in inbox.drain():
                sink.write(key, payload, log_ns)
            sink.close()
            close_session(session)
        status.done()
    dropped = f", {inbox.dropped} DROPPED (queue full)" if inbox.dropped else ""
    print(f"record: wrote {sink.count} messages on {len(sink.per_key)} channels{sink.notes()} to {args.out}{dropped}",
          file=sys.stderr, flush=True)
    return 1 if inbox.dropped else 0


# -- cocarry replay -------------------------------------------------------------------------------


def add_replay_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="an MCAP file written by `cocarry record`")
    parser.add_argument("--rig", default=None,
                        help="rig to publish on (default: the rig it was recorded on)")
    add_flags(parser, ReplayCfg(), REPLAY_FLAGS)
    parser.add_argument("--force", action="store_true",
                        help="replay even into a rig whose simulator is alive")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_zenoh_args(parser)


def replay_schedule(messages: list[Recorded], speed: float) -> list[float]:
    """The wall-clock offset [s] after the start at which each message is republished."""
    if not messages:
        return []
    t0 = messages[0].log_time
    return [max(0.0, (m.log_time - t0) / 1e9 / speed) for m in messages]


def _retarget(key: str, rig: str) -> str | None:
    parts = split_key(key)
    return None if parts is None else RigKeys(rig).key(parts[1])


def replay_rig(asked: str | None, recorded: str, user: str | None) -> str:
    """The rig a replay publishes onto: `--rig`, else the one it was recorded on. As the secured
    rig's `replay` role (`services.security`), only a rig named `replay...`, `replay` by default:
    the router drops that role's puts on any other rig, where they would drive a live robot.
    ValueError naming `--rig` otherwise."""
    if user == REPLAY_ROLE:
        rig = asked or REPLAY_RIG
        if not rig.startswith(REPLAY_RIG):
            raise ValueError(f"--rig {rig}: the {REPLAY_ROLE!r} role may publish only onto rigs whose name starts "
                             f"with {REPLAY_RIG!r} (e.g. --rig {REPLAY_RIG}); the router drops its puts elsewhere")
    else:
        rig = asked or recorded
    RigKeys(rig)
    return rig


class ModelAnswerer:
    """Answers `sim/model` on the replay rig from the recording's `sim/model` replies (see the
    module's docstring): the one in force at the replayed time (the first one until then), with
    the replay rig's name and the last replayed state's time. A recording without one gets an
    error reply that says so; a query with parameters or a payload, the simulator's refusal."""

    SERVICE = "replay"  # ErrorReport.service of its refusals

    def __init__(self, rig: str, messages: list[Recorded]) -> None:
        self.rig = rig
        self.models: dict[int, SimModel] = {}  # id(message) -> its decoded model
        for m in messages:
            parts = split_key(m.key)
            if parts is not None and parts[1] == SIM_MODEL:
                try:
                    self.models[id(m)] = decode(m.key, SimModel, m.payload)
                except ProtocolError:
                    continue
        first = next(iter(self.models.values()), None)
        self.current: SimModel | None = None if first is None else msgspec.structs.replace(first, rig=rig)
        self.t = 0.0 if first is None else first.t  # [s] the simulation time the replay has reached
        self.answered = 0

    def reached(self, msg: Recorded) -> bool:
        """Take note of a message the replay has reached; True for a `sim/model` reply (which is
        answered, not republished)."""
        parts = split_key(msg.key)
        suffix = None if parts is None else parts[1]
        if suffix == SIM_STATE:
            self.t = msg.publish_time / 1e9
        elif suffix == SIM_MODEL:
            model = self.models.get(id(msg))
            if model is not None:  # one the protocol refuses is left out
                self.current = msgspec.structs.replace(model, rig=self.rig)
            return True
        return False

    def answer(self, query: zenoh.Query) -> None:
        try:
            check_query(query, (), payload=False)
            if self.current is None:
                raise ValueError("the recording holds no sim/model reply (it was recorded before `cocarry record` "
                                 "asked for one), so the replay cannot tell a client about the robot")
        except ValueError as exc:
            reply_error(query, self.SERVICE, str(exc), self.t)
            return
        reply(query, msgspec.structs.replace(self.current, t=self.t))
        self.answered += 1


def run_replay(args: argparse.Namespace) -> int:
    cfg = from_flags(ReplayCfg(), args, REPLAY_FLAGS)
    if not args.recording.is_file():
        raise ValueError(f"{args.recording}: no such file")
    messages = sorted(read_messages(args.recording), key=lambda m: m.log_time)
    if not messages:
        raise ValueError(f"{args.recording}: no messages recorded")
    recorded = split_key(messages[0].key)
    if recorded is None:
        raise ValueError(f"{args.recording}: {messages[0].key!r} is not a cocarry key")
    zcfg = zenoh_cfg_from_args(args)
    rig = replay_rig(args.rig, recorded[0], zcfg.user())
    session = open_session(zcfg)
    try:
        client = RigClient(rig, session=session)
        try:
            up = client.alive(timeout=1.0)
        except QueryFailed:
            up = set()
        if "sim" in up and not args.force:
            raise ValueError(f"rig '{rig}' has a live simulator: replaying would mix the recording with "
                             "live messages; stop it, replay into another --rig, or pass --force")
        stop = stop_on_signals()
        model = ModelAnswerer(rig, messages)
        # with --force onto a live simulator, that simulator answers sim/model
        queryable = None if "sim" in up else session.declare_queryable(RigKeys(rig).sim_model, model.answer)
        if model.current is None:
            print(f"replay: {args.recording} holds no sim/model reply: a web UI on rig '{rig}' cannot draw the robot",
                  file=sys.stderr, flush=True)
        pubs: dict[str, zenoh.Publisher] = {}
        schedule = replay_schedule(messages, cfg.speed)
        status = _Status(args.quiet)
        span = schedule[-1]
        print(f"replay: {len(messages)} messages over {span:.1f} s from {args.recording} onto rig '{rig}'",
              file=sys.stderr, flush=True)
        start = time.monotonic()
        sent = 0
        for msg, offset in zip(messages, schedule, strict=True):
            key = _retarget(msg.key, rig)
            if key is None:
                continue
            delay = start + offset - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
            if stop.is_set():
                break
            if model.reached(msg):
                continue
            pub = pubs.get(key)
            if pub is None:
                pub = pubs[key] = session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            pub.put(msg.payload)
            sent += 1
            status.show(f"replay: {sent}/{len(messages)} messages, {offset:.1f}/{span:.1f} s", time.monotonic())
        status.done()
        for pub in pubs.values():
            pub.undeclare()
        if queryable is not None:
            queryable.undeclare()
        print(f"replay: published {sent} messages on {len(pubs)} keys, answered {model.answered} sim/model "
              "queries", file=sys.stderr, flush=True)
        return 0
    finally:
        close_session(session)
