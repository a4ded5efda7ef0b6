"""Two processes talking through `cocarry router` on an explicit loopback port."""

from __future__ import annotations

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
