"""Two processes talking through `cocarry router` on an explicit loopback port."""

from __future__ import annotations

import os
import subprocess
import threading
import time

import msgpack

from protocol.codec import encode
from protocol.keys import RigKeys
from protocol.messages import LeaderHand
from protocol.session import ZenohCfg, open_session
from tests.conftest import cocarry, stop


def test_watch_decodes_messages_published_by_another_process_through_the_router(router: str) -> None:
    keys = RigKeys("routertest")
    watcher = cocarry("watch", "--rig", "routertest", "--connect", router, "--duration", "60",
                      stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(watcher.stdout.readline, "")), daemon=True)
    reader.start()
    session = open_session(ZenohCfg(connect=(router,)))
    try:
        pub = session.declare_publisher(keys.leader_hand)
        deadline = time.monotonic() + 30
        good: list[str] = []
        bad: list[str] = []
        while time.monotonic() < deadline and not (good and bad):
            pub.put(encode(LeaderHand(t=1.0, pos=(1.0, 2.0, 3.0), grip=True)))
            pub.put(msgpack.packb({"v": 1, "t": 1.0, "pos": [1.0, 2.0], "grip": True}))
            time.sleep(0.05)
            good = [ln for ln in list(lines) if "[LeaderHand]" in ln]
            bad = [ln for ln in list(lines) if "REFUSED" in ln]
        assert good, f"watch printed no decoded LeaderHand; output: {lines[:5]}"
        assert "pos=[1, 2, 3]" in good[0] and "grip=True" in good[0]
        assert bad and "field 'pos': expected 3 elements, got 2" in bad[0]
    finally:
        assert stop(watcher) == 0
        session.close()


def _listening_addresses(pid: int) -> set[str]:
    """IP addresses of the TCP sockets process `pid` listens on (from /proc, IPv4 and IPv6)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                    addr = bytes.fromhex(cols[1].split(":")[0])
                    ip = ".".join(str(b) for b in addr[::-1]) if len(addr) == 4 else addr.hex()
                    out.add(ip)
    return out


def test_peers_talk_directly_and_listen_on_loopback_only(router: str) -> None:
    """A peer (`cocarry up --service-mode peer`) must not open ports on every interface, which is
    zenoh's default for peers."""
    keys = RigKeys("peertest")
    a = open_session(ZenohCfg(mode="peer", connect=(router,)))
    b = open_session(ZenohCfg(mode="peer", connect=(router,)))
    try:
        got = threading.Event()
        sub = b.declare_subscriber(keys.leader_hand, lambda _s: got.set())
        pub = a.declare_publisher(keys.leader_hand)
        deadline = time.monotonic() + 20
        while not got.is_set() and time.monotonic() < deadline:
            pub.put(encode(LeaderHand(t=1.0, pos=(1.0, 2.0, 3.0), grip=True)))
            got.wait(0.1)
        assert got.is_set()
        addresses = _listening_addresses(os.getpid())
        assert addresses and addresses <= {"127.0.0.1"}, addresses
        sub.undeclare()
    finally:
        a.close()
        b.close()
