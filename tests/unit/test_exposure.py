"""Listening beyond loopback: refused without `--secure` unless `--insecure` says so (zenoh
endpoints of the router, the services and the tools, and the web UI's HTTP host); what
`cocarry up --secure DIR` starts; a `--zenoh-config` file's mode and endpoints, overridden only
by the flags given. Nothing is started here."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.session import (
    DEFAULT_ROUTER_ENDPOINT,
    ZenohCfg,
    add_zenoh_args,
    is_loopback_endpoint,
    is_loopback_host,
    zenoh_cfg_from_args,
)
from services import launcher, security
from web_ui import app


@pytest.mark.parametrize("endpoint", [
    "tcp/127.0.0.1:7447", "tcp/127.8.9.10:1", "tls/[::1]:7447", "tcp/::1:7447", "udp/localhost:7447",
    "tcp/LOCALHOST:7447", "tcp/127.0.0.1:7447#iface=lo", "tcp/127.0.0.1:0?so_sndbuf=65000",
    "unixsock-stream//tmp/cocarry.sock",
])
def test_loopback_endpoints(endpoint: str) -> None:
    assert is_loopback_endpoint(endpoint)


@pytest.mark.parametrize("endpoint", [
    "tcp/0.0.0.0:7447", "tcp/[::]:0", "tls/192.168.1.20:7447", "tcp/10.0.0.1:7447", "tcp/example.com:7447",
    "tcp/localhost.example.com:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:", "127.0.0.1:7447", "tcp/:7447",
    "tcp/[::ffff:192.168.0.1]:1",
])
def test_endpoints_reachable_from_elsewhere(endpoint: str) -> None:
    assert not is_loopback_endpoint(endpoint)


@given(st.ip_addresses())
def test_a_host_is_loopback_exactly_when_its_address_is(ip) -> None:
    assert is_loopback_host(str(ip)) == ip.is_loopback
    assert is_loopback_host(f"[{ip}]") == ip.is_loopback


@given(st.text())
def test_any_text_is_judged_without_error(text: str) -> None:
    assert isinstance(is_loopback_endpoint(text), bool) and isinstance(is_loopback_host(text), bool)


@given(st.text())
def test_a_secure_listen_endpoint_is_a_tls_host_and_port_or_refused_by_name(text: str) -> None:
    try:
        host, port = security.split_tls_endpoint(text)
    except ValueError as exc:
        assert str(exc).startswith("--listen: ")
    else:
        assert text.startswith("tls/") and 1 <= port <= 65535 and host


@pytest.mark.parametrize("endpoint", ["tls/ho st:7447", "tls/a_b:7447", "tls/[::1:7447", "tls/-x:7447", "tls/:7447"])
def test_a_secure_listen_host_that_no_certificate_could_name_is_refused(endpoint: str) -> None:
    with pytest.raises(ValueError, match="--listen: "):
        security.split_tls_endpoint(endpoint)


def test_a_session_listening_beyond_loopback_is_refused_unless_insecure(caplog) -> None:
    with pytest.raises(ValueError, match=r"--listen: tcp/0\.0\.0\.0:7447 is reachable from other machines.*"
                                         r"--secure DIR.*--insecure"):
        ZenohCfg(mode="router", listen=("tcp/0.0.0.0:7447",))
    ZenohCfg(mode="router", listen=("tcp/127.0.0.1:7447",))
    cfg = ZenohCfg(mode="router", listen=("tcp/0.0.0.0:7447",), insecure=True)
    assert cfg.exposed() == ["tcp/0.0.0.0:7447"]


def parse_zenoh(*argv: str) -> ZenohCfg:
    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    return zenoh_cfg_from_args(parser.parse_args(list(argv)))


def test_every_service_and_tool_refuses_an_open_listen_flag() -> None:
    with pytest.raises(ValueError, match="--listen: tcp/0.0.0.0:9000"):
        parse_zenoh("--mode", "peer", "--listen", "tcp/0.0.0.0:9000")
    assert parse_zenoh("--mode", "peer", "--listen", "tcp/0.0.0.0:9000", "--insecure").listen == ("tcp/0.0.0.0:9000",)


def test_without_a_file_a_client_connects_to_the_default_router() -> None:
    cfg = parse_zenoh()
    assert (cfg.mode, cfg.connect, cfg.listen, cfg.config_file) == ("client", (DEFAULT_ROUTER_ENDPOINT,), (), None)


@pytest.fixture(scope="module")
def secure_dir(tmp_path_factory: pytest.TempPathFactory) -> security.SecureDir:
    return security.ensure(tmp_path_factory.mktemp("secure"), "tls/127.0.0.1:7999")


def test_a_role_file_gives_its_mode_and_endpoint_and_flags_override_them(secure_dir: security.SecureDir) -> None:
    leader = str(secure_dir.role_config("leader"))
    cfg = parse_zenoh("--zenoh-config", leader)
    assert (cfg.mode, cfg.connect) == ("client", ("tls/127.0.0.1:7999",))
    cfg = parse_zenoh("--zenoh-config", leader, "--connect", "tls/127.0.0.1:7001")
    assert cfg.connect == ("tls/127.0.0.1:7001",)
    conf = cfg.to_zenoh()
    assert conf.get_json("connect/endpoints") == '["tls/127.0.0.1:7001"]'
    assert '"user":"leader"' in conf.get_json("transport/auth/usrpwd")


def test_a_peer_from_a_file_without_listen_endpoints_listens_on_loopback(tmp_path: Path) -> None:
    f = tmp_path / "peer.json5"
    f.write_text('{ mode: "peer" }')
    cfg = parse_zenoh("--zenoh-config", str(f))
    assert cfg.mode == "peer" and cfg.exposed() == []
    assert cfg.to_zenoh().get_json("listen/endpoints") == '["tcp/127.0.0.1:0"]'


def test_a_file_listening_beyond_loopback_without_security_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "open.json5"
    f.write_text('{ mode: "router", listen: { endpoints: ["tcp/0.0.0.0:7447"] } }')
    with pytest.raises(ValueError, match="--listen: tcp/0.0.0.0:7447 is reachable"):
        parse_zenoh("--zenoh-config", str(f))


def test_the_secured_router_file_may_listen_on_every_interface_over_tls_only(tmp_path: Path) -> None:
    d = security.ensure(tmp_path / "s", "tls/0.0.0.0:7447")
    args = ["--mode", "router", "--zenoh-config", str(d.router_config)]
    assert parse_zenoh(*args).exposed() == []
    with pytest.raises(ValueError, match="--listen: tcp/0.0.0.0:7448 is not TLS"):
        parse_zenoh(*args, "--listen", "tcp/0.0.0.0:7448")


def test_opening_an_insecure_open_session_warns(caplog) -> None:
    """The warning is logged before zenoh opens anything (the session itself is refused here: an
    unreachable connect endpoint in client mode)."""
    from protocol.session import Unreachable, open_session

    cfg = ZenohCfg(mode="client", connect=("tcp/127.0.0.1:1",), listen=("tcp/0.0.0.0:0",), insecure=True)
    with caplog.at_level(logging.WARNING), pytest.raises(Unreachable):
        open_session(cfg)
    assert "anyone who can reach this port can drive the robot" in caplog.text


# -- the web UI ---------------------------------------------------------------------------------
def run_ui(*argv: str) -> None:
    parser = argparse.ArgumentParser()
    app.add_args(parser)
    app.run(parser.parse_args(list(argv)))


def test_the_ui_binds_beyond_loopback_only_with_insecure(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match=r"--host: '0\.0\.0\.0' is not a loopback address.*--insecure"):
        run_ui("--host", "0.0.0.0")
    started: list[str] = []

    class Started(Exception):
        pass

    def fake_app(cfg, zcfg, log):
        started.append(cfg.host)
        raise Started

    monkeypatch.setattr(app, "App", fake_app)
    with pytest.raises(Started):
        run_ui("--host", "0.0.0.0", "--insecure")
    assert started == ["0.0.0.0"]


# -- cocarry up ---------------------------------------------------------------------------------
def up_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    launcher.add_args(parser)
    return parser.parse_args(list(argv))


def plan(*argv: str) -> dict[str, list[str]]:
    return {c.name: c.argv for c in launcher.plan_children(up_args(*argv))}


def test_up_refuses_an_open_router_or_ui_without_secure_or_insecure() -> None:
    with pytest.raises(ValueError, match="--listen: tcp/0.0.0.0:7447 is reachable"):
        plan("--listen", "tcp/0.0.0.0:7447")
    with pytest.raises(ValueError, match="--ui-host: '0.0.0.0'"):
        launcher.check_ui_host(up_args("--ui-host", "0.0.0.0"))
    launcher.check_ui_host(up_args("--ui-host", "0.0.0.0", "--headless"))
    children = plan("--listen", "tcp/0.0.0.0:7447", "--ui-host", "0.0.0.0", "--insecure")
    assert "--insecure" in children["router"] and "--insecure" in children["ui"]
    assert "--insecure" not in children["sim"] + children["controller"]


def test_up_secure_starts_the_router_with_its_file_and_each_service_as_a_client_with_its_role(tmp_path: Path) -> None:
    d = security.SecureDir(tmp_path.absolute())
    children = plan("--secure", str(tmp_path), "--lockstep", "--rig", "r1")
    assert list(children) == ["router", "sim", "controller", "ui"]
    router = children["router"]
    assert router[router.index("--zenoh-config") + 1] == str(d.router_config)
    for name in ("sim", "controller", "ui"):
        argv = children[name]
        assert argv[argv.index("--zenoh-config") + 1] == str(d.role_config(name))
        assert argv[argv.index("--rig") + 1] == "r1"
        assert "--mode" not in argv and "--connect" not in argv  # the role's file says client, and where
    assert "--lockstep" in children["sim"]
    security.ensure(tmp_path, "tls/0.0.0.0:7447")  # what `cocarry up` does before it starts anything
    ready = launcher.readiness_zenoh(up_args("--secure", str(tmp_path)), "tls/0.0.0.0:7447")
    assert (ready.config_file, ready.connect) == (d.role_config("observer"), ("tls/127.0.0.1:7447",))


@pytest.mark.parametrize(("argv", "words"), [
    (("--listen", "tcp/127.0.0.1:7447"), "--listen: 'tcp/127.0.0.1:7447': a secured rig listens on a tls/HOST:PORT"),
    (("--listen", "tls/127.0.0.1:http"), "has no numeric port"),
    (("--listen", "tls/127.0.0.1:70000"), "port 70000 is out of range"),
    (("--service-mode", "peer"), "--service-mode peer: under --secure the services are clients"),
])
def test_up_secure_refuses_what_would_bypass_it(tmp_path: Path, argv: tuple[str, ...], words: str) -> None:
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace("[", r"\[")):
        plan("--secure", str(tmp_path), *argv)
