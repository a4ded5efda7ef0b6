"""The secured router's access control, role by role and key by key, with zenoh sessions only
(no simulator): a `cocarry router --zenoh-config DIR/router.json5` on a loopback TLS port, the
material from `services.security.ensure`.

The policy is written out here from issue 13, independently of `services.security.ROLES`:
only `sim` publishes `sim/state` and answers `sim/*`; only `controller` publishes
`robot/command` and answers `controller/*`; `ui` and `leader` put `leader/hand` and may query
the simulator and the controller; `observer` puts nothing; `replay` (`cocarry replay`) puts
every key and answers `sim/model`, but only on rigs named `replay...`; every role may engage the e-stop
(`controller/estop`) and read `sim/model`.

A refused message is dropped by the router, so "refused" is seen as an absence. Each absence is
read after a *marker*: an allowed query sent by the same session after the message under test,
and answered by the very session that would have received that message. zenoh delivers one
session's messages in order along one route, so once the marker's reply is in, the message
under test has arrived, or never will. Each test runs on a rig of its own (the rules hold for
every rig), so that nothing one test sent is seen by another.
"""

from __future__ import annotations

import itertools
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from protocol.codec import encode
from protocol.keys import RigKeys
from protocol.session import Unreachable, ZenohCfg, open_session
from services import security
from tests.conftest import cocarry, free_port, stop, wait_port
from tests.integration.test_record import state
from tools.record import McapSink

_rigs = itertools.count()


def fresh_keys() -> RigKeys:
    return RigKeys(f"acl{next(_rigs)}")
ROLES = ("sim", "controller", "ui", "leader", "observer", "replay")
PUT_KEYS = ("sim/state", "robot/command", "leader/hand", "controller/telemetry", "errors/sim",
            "errors/controller", "errors/ui")
SIM_QUERIES = ("sim/model", "sim/reset", "sim/pause")
CONTROLLER_QUERIES = ("controller/mode", "controller/config", "controller/plan", "controller/estop")

MAY_PUT = {
    "sim": {"sim/state", "errors/sim"},
    "controller": {"robot/command", "controller/telemetry", "errors/controller"},
    "ui": {"leader/hand", "errors/ui"},
    "leader": {"leader/hand"},
    "observer": set(),
    "replay": set(),  # on these tests' rigs: only on rigs named replay... (below)
}
MAY_QUERY = {
    "sim": {"sim/model", "controller/estop"},
    "controller": {"sim/model", "controller/estop"},
    "ui": set(SIM_QUERIES) | set(CONTROLLER_QUERIES),
    "leader": set(SIM_QUERIES) | set(CONTROLLER_QUERIES),
    "observer": {"sim/model", "controller/estop"},
    "replay": {"sim/model", "controller/estop"},
}
MAY_TOKEN = {"sim": "alive/sim", "controller": "alive/controller", "ui": "alive/ui"}

REPLY_TIMEOUT = 30.0  # [s] a generous bound for an allowed reply on a loaded machine, never reached otherwise


class Receiver:
    """A session of the role that answers `<prefix>/*` queries, subscribed to every rig: it logs
    the key of every put and query it gets."""

    def __init__(self, session: zenoh.Session, prefix: str) -> None:
        self.session = session
        self.log: list[tuple[str, str]] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber("cocarry/**", lambda s: self._add("put", str(s.key_expr)))
        self.queryable = session.declare_queryable(f"cocarry/*/{prefix}/*", self._answer)

    def _add(self, kind: str, key: str) -> None:
        with self._lock:
            self.log.append((kind, key))

    def _answer(self, query: zenoh.Query) -> None:
        self._add("query", str(query.key_expr))
        query.reply(query.key_expr, b"answered")

    def got(self, kind: str, key: str) -> bool:
        return self.count(kind, key) > 0

    def count(self, kind: str, key: str) -> int:
        with self._lock:
            return self.log.count((kind, key))


class Rig:
    def __init__(self, d: security.SecureDir, endpoint: str) -> None:
        self.dir = d
        self.endpoint = endpoint
        self.sessions: list[zenoh.Session] = []

    def open(self, role: str) -> zenoh.Session:
        s = open_session(ZenohCfg(config_file=self.dir.role_config(role), connect=(self.endpoint,)))
        self.sessions.append(s)
        return s


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    port = free_port()
    d = security.ensure(tmp_path_factory.mktemp("secure"), f"tls/127.0.0.1:{port}")
    router = cocarry("router", "--zenoh-config", str(d.router_config))
    try:
        wait_port(port)
        yield Rig(d, f"tls/127.0.0.1:{port}")
    finally:
        assert stop(router) == 0


@pytest.fixture(scope="module")
def parties(rig: Rig) -> Iterator[tuple[dict[str, zenoh.Session], Receiver, Receiver]]:
    """One acting session per role, and the two receivers (a `sim` and a `controller`)."""
    sim_rx = Receiver(rig.open("sim"), "sim")
    ctl_rx = Receiver(rig.open("controller"), "controller")
    actors = {role: rig.open(role) for role in ROLES}
    try:
        yield actors, sim_rx, ctl_rx
    finally:
        for s in rig.sessions:
            s.close()


def replies(session: zenoh.Session, key: str, timeout: float = REPLY_TIMEOUT) -> list[bytes]:
    """Every queryable's reply, unconsolidated."""
    got = session.get(key, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                      timeout=timeout)
    return sorted(r.ok.payload.to_bytes() for r in got if r.ok is not None)


def marker(session: zenoh.Session, keys: RigKeys, receiver: str) -> None:
    """An allowed query through the router to `receiver`'s session, waited for (a session's own
    queryable answers it too)."""
    assert b"answered" in replies(session, keys.key("sim/model" if receiver == "sim" else "controller/estop"))


@pytest.mark.parametrize(("role", "suffix"), list(itertools.product(ROLES, PUT_KEYS)))
def test_a_role_puts_only_on_its_own_keys(rig: Rig, parties, role: str, suffix: str) -> None:
    """Through a declared publisher, several times: zenoh filters on the writing side, and a
    publisher the router never tells of a subscriber sends its first put only."""
    actors, sim_rx, _ = parties
    keys = fresh_keys()
    pub = actors[role].declare_publisher(keys.key(suffix))
    for _ in range(3):
        pub.put(b"x")
        marker(actors[role], keys, "sim")
    pub.undeclare()
    assert sim_rx.count("put", keys.key(suffix)) == (3 if suffix in MAY_PUT[role] else 0)


@pytest.mark.parametrize(("role", "suffix"), list(itertools.product(ROLES, SIM_QUERIES + CONTROLLER_QUERIES)))
def test_a_role_queries_only_what_it_may(rig: Rig, parties, role: str, suffix: str) -> None:
    actors, sim_rx, ctl_rx = parties
    keys = fresh_keys()
    receiver = sim_rx if suffix.startswith("sim/") else ctl_rx
    allowed = suffix in MAY_QUERY[role]
    got = replies(actors[role], keys.key(suffix), timeout=REPLY_TIMEOUT if allowed else 0.5)
    marker(actors[role], keys, "sim" if receiver is sim_rx else "controller")
    assert receiver.got("query", keys.key(suffix)) == allowed
    assert got == ([b"answered"] if allowed else [])


@pytest.mark.parametrize("role", ROLES)
def test_a_declared_querier_keeps_reaching_the_e_stop(rig: Rig, parties, role: str) -> None:
    """A querier, like a publisher, is filtered on the writing side: it must be told of the
    queryable to send more than its first query."""
    actors, _, ctl_rx = parties
    keys = fresh_keys()
    querier = actors[role].declare_querier(keys.key("controller/estop"), target=zenoh.QueryTarget.ALL,
                                           consolidation=zenoh.ConsolidationMode.NONE, timeout=REPLY_TIMEOUT)
    answers = [[r.ok.payload.to_bytes() for r in querier.get() if r.ok is not None] for _ in range(3)]
    querier.undeclare()
    assert answers == [[b"answered"]] * 3 and ctl_rx.count("query", keys.key("controller/estop")) == 3


@pytest.mark.parametrize("role", ["controller", "ui", "leader", "observer", "replay"])
def test_only_the_sim_answers_sim_queries(rig: Rig, parties, role: str) -> None:
    """An impostor's queryable on `sim/model` is refused: a query reaches the real one only (the
    `replay` role's too, on a rig not named replay...)."""
    actors, _, _ = parties
    keys = fresh_keys()
    impostor = rig.open(role)
    q = impostor.declare_queryable(keys.sim_model, lambda query: query.reply(query.key_expr, b"impostor"))
    marker(impostor, keys, "sim")  # the declaration went first, on the same route
    assert replies(actors["leader"], keys.sim_model) == [b"answered"]
    q.undeclare()


@pytest.mark.parametrize("role", ["sim", "ui", "leader", "observer", "replay"])
def test_only_the_controller_answers_controller_queries(rig: Rig, parties, role: str) -> None:
    actors, _, _ = parties
    keys = fresh_keys()
    impostor = rig.open(role)
    q = impostor.declare_queryable(keys.controller_mode, lambda query: query.reply(query.key_expr, b"impostor"))
    marker(impostor, keys, "sim")
    assert replies(actors["leader"], keys.controller_mode) == [b"answered"]
    q.undeclare()


@pytest.mark.parametrize(("role", "service"), list(itertools.product(ROLES, ("sim", "controller", "ui"))))
def test_a_liveliness_token_is_refused_but_for_the_service_it_names(rig: Rig, parties, role: str,
                                                                    service: str) -> None:
    actors, sim_rx, _ = parties
    keys = fresh_keys()
    token = actors[role].liveliness().declare_token(keys.alive(service))
    marker(actors[role], keys, "sim")  # to the session that asks next, which does not hold the token
    seen = {str(r.ok.key_expr) for r in sim_rx.session.liveliness().get(keys.alive("*"), timeout=REPLY_TIMEOUT)
            if r.ok}
    assert (keys.alive(service) in seen) == (MAY_TOKEN.get(role) == f"alive/{service}")
    token.undeclare()


@pytest.mark.parametrize(("target", "allowed"), [("replay", True), ("replay-7", True), ("default", False),
                                                 ("xreplay", False)])
def test_the_replay_role_puts_every_key_on_replay_rigs_only(rig: Rig, parties, target: str, allowed: bool) -> None:
    actors, sim_rx, _ = parties
    keys = RigKeys(target)
    for suffix in PUT_KEYS:
        pub = actors["replay"].declare_publisher(keys.key(suffix))
        for _ in range(3):
            pub.put(b"x")
            marker(actors["replay"], keys, "sim")
        pub.undeclare()
    assert {s: sim_rx.count("put", keys.key(s)) for s in PUT_KEYS} == {s: 3 if allowed else 0 for s in PUT_KEYS}


@pytest.mark.parametrize(("target", "allowed"), [("replay", True), ("replay-7", True), ("default", False),
                                                 ("xreplay", False)])
def test_the_replay_role_answers_sim_model_on_replay_rigs_only(rig: Rig, parties, target: str,
                                                                allowed: bool) -> None:
    """`cocarry replay` answers `sim/model` from the recording, for a web UI on the replay rig."""
    actors, _, _ = parties
    keys = RigKeys(target)
    replayer = rig.open("replay")
    q = replayer.declare_queryable(keys.sim_model, lambda query: query.reply(query.key_expr, b"recorded"))
    marker(replayer, keys, "sim")  # the declaration went first, on the same route
    assert replies(actors["ui"], keys.sim_model) == sorted([b"answered", *([b"recorded"] if allowed else [])])
    q.undeclare()


def test_cocarry_replay_with_the_replay_role_republishes_onto_a_replay_rig_and_refuses_another(
        rig: Rig, parties, tmp_path: Path) -> None:
    """`cocarry replay` as the `replay` role: onto rig `replay` by default (a recording of rig
    `default`), every message through the router; `--rig default` refused before it publishes."""
    _, sim_rx, _ = parties
    n = 20
    out = tmp_path / "rec.mcap"
    with out.open("wb") as f:
        sink = McapSink(f, "default")
        for k in range(1, n + 1):
            sink.write(RigKeys("default").sim_state, encode(state(k)), k * 10_000_000)
        sink.close()
    role = str(rig.dir.role_config("replay"))
    replayed = RigKeys("replay").sim_state
    before = sim_rx.count("put", replayed), sim_rx.count("put", RigKeys("default").sim_state)
    rp = cocarry("replay", str(out), "--zenoh-config", role, "--connect", rig.endpoint, "--speed", "10",
                 stderr=subprocess.PIPE)
    assert rp.wait(timeout=60) == 0, rp.stderr.read().decode()
    # the replay's own session is closed: wait for its puts (the marker orders one session's only)
    deadline = time.monotonic() + REPLY_TIMEOUT
    while sim_rx.count("put", replayed) - before[0] < n and time.monotonic() < deadline:
        time.sleep(0.05)
    marker(parties[0]["replay"], RigKeys("replay"), "sim")
    assert sim_rx.count("put", replayed) - before[0] == n
    refused = cocarry("replay", str(out), "--zenoh-config", role, "--connect", rig.endpoint, "--rig", "default",
                      stderr=subprocess.PIPE)
    assert refused.wait(timeout=60) == 2
    assert "--rig default: the 'replay' role may publish only onto rigs whose name starts with 'replay'" in (
        refused.stderr.read().decode())
    assert sim_rx.count("put", RigKeys("default").sim_state) == before[1]


def _client(rig: Rig, name: str, **overrides: object) -> ZenohCfg:
    """A client configuration for `rig` written here, to leave out or spoil one element."""
    conf: dict[str, object] = {"ca": str(rig.dir.ca_cert), "user": "leader",
                               "password": security.read_users(rig.dir.users)["leader"]}
    conf.update(overrides)
    tls = f'tls: {{ root_ca_certificate: "{conf["ca"]}" }}' if conf["ca"] else ""
    auth = (f'auth: {{ usrpwd: {{ user: "{conf["user"]}", password: "{conf["password"]}" }} }}'
            if conf["user"] else "")
    path = Path(rig.dir.root) / f"client-{name}.json5"
    path.write_text(f'{{ mode: "client", transport: {{ link: {{ {tls} }}, {auth} }} }}')
    return ZenohCfg(config_file=path, connect=(rig.endpoint,))


@pytest.mark.parametrize("spoilt", [
    pytest.param({"user": None}, id="no-credentials"),
    pytest.param({"password": "not-the-password"}, id="wrong-password"),
    pytest.param({"user": "stranger"}, id="unknown-user"),
    pytest.param({"ca": None}, id="no-certificate-authority"),
])
def test_a_connection_without_valid_credentials_is_refused(rig: Rig, spoilt: dict[str, object]) -> None:
    open_session(_client(rig, "good")).close()  # the same configuration, unspoilt, connects
    with pytest.raises(Unreachable, match="refused this session's certificate authority or credentials"):
        open_session(_client(rig, "spoilt", **spoilt))


def test_plain_tcp_is_refused_on_the_tls_port(rig: Rig) -> None:
    with pytest.raises(Unreachable):
        open_session(ZenohCfg(connect=(rig.endpoint.replace("tls/", "tcp/"),)))
