"""Echo peer of the protocol round-trip benchmark: answers each ping on `<prefix>/pong`.

`typed`: decode the LeaderHand (validation included), build a new one, encode it back;
`raw`: send the same bytes back untouched (bare zenoh, the floor).
"""

from __future__ import annotations

import argparse

import zenoh

from protocol.codec import decode, encode
from protocol.messages import LeaderHand
from protocol.session import ZenohCfg, open_session
from services.runtime import stop_on_signals


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--prefix", required=True)
    p.add_argument("--mode", choices=("client", "peer"), default="client")
    args = p.parse_args()
    session = open_session(ZenohCfg(mode=args.mode, connect=(args.connect,)))
    cc = zenoh.CongestionControl.BLOCK
    pong_typed = session.declare_publisher(f"{args.prefix}/typed/pong", congestion_control=cc, express=True)
    pong_raw = session.declare_publisher(f"{args.prefix}/raw/pong", congestion_control=cc, express=True)
    key = f"{args.prefix}/typed/ping"

    def on_typed(sample: zenoh.Sample) -> None:
        msg = decode(key, LeaderHand, sample.payload.to_bytes())
        pong_typed.put(encode(LeaderHand(t=msg.t, pos=msg.pos, grip=msg.grip)))

    def on_raw(sample: zenoh.Sample) -> None:
        pong_raw.put(sample.payload.to_bytes())

    subs = [session.declare_subscriber(key, on_typed),
            session.declare_subscriber(f"{args.prefix}/raw/ping", on_raw)]
    ready = session.liveliness().declare_token(f"{args.prefix}/ready")
    stop_on_signals().wait()
    ready.undeclare()
    for s in subs:
        s.undeclare()
    session.close()


if __name__ == "__main__":
    main()
