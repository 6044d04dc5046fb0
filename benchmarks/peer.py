"""The far end of the bus benchmarks, a separate process: echoes or counts what it receives.

``raw`` handles bytes exactly as zenoh delivers them (the baseline); ``typed``
goes through the project's bus (decode into the Struct, encode on the way
back), so the difference between the two is what the typed layer costs.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import msgspec
import zenoh

from common.bus import QOS, Bus, BusConfig, encoding_for
from common.messages import ObservedState
from common.topics import ROOT, Topic

__all__ = ["FLOOD", "FLOOD_ROUTER", "PING", "PONG", "SAFETY_PING", "SAFETY_PONG", "peer_name"]

# Command traffic (never dropped: the throughput test counts every message); the raw side's publishers
# are declared with the same class's QoS (raw_publisher), so both sides of each ratio travel alike.
PING = {True: Topic("bench", "ping", ObservedState), False: Topic("bench", "raw_ping", ObservedState)}
PONG = {True: Topic("bench", "pong", ObservedState), False: Topic("bench", "raw_pong", ObservedState)}
FLOOD = Topic("bench", "flood", ObservedState)
FLOOD_ROUTER = ("bus.stuck_close_ms=5000",)
"""The throughput figures are of floods that block on congestion and lose nothing: their routers slow a
publisher down for a reader that falls behind (zenoh's 5 s) instead of cutting the reader as a stack's
router does after :attr:`common.bus.BusConfig.stuck_close_ms`."""
SAFETY_PING = Topic("bench", "safety_ping", ObservedState, "safety")
SAFETY_PONG = Topic("bench", "safety_pong", ObservedState, "safety")
"""Round trips of safety traffic (a reaction's class): the echo peer answers these too."""


def raw_publisher(bus: Bus, topic: Topic) -> zenoh.Publisher:
    """An untyped publisher on ``topic``'s key with the QoS a typed one gets."""
    congestion, priority, express = QOS[topic.traffic]
    return bus.session.declare_publisher(
        topic.key("sim"),
        encoding=encoding_for(topic.type),
        congestion_control=congestion,
        priority=priority,
        express=express,
    )


def peer_name(mode: str, typed: bool) -> str:
    """The liveliness name of a peer, so a typed and a raw peer can run side by side."""
    return f"bench_{mode}_{'typed' if typed else 'raw'}"


def _echo(bus: Bus, typed: bool) -> None:
    if typed:
        bus.subscribe(PING[True], bus.publisher(PONG[True]).publish)
        bus.subscribe(SAFETY_PING, bus.publisher(SAFETY_PONG).publish)
    else:
        pong = raw_publisher(bus, PONG[False])
        bus.subscribe_raw(PING[False].key("sim"), lambda s: pong.put(s.payload))


def _count(bus: Bus, typed: bool, expected: int, done: threading.Event) -> list[float]:
    stamps: list[float] = []

    def on_any(_msg: object) -> None:
        stamps.append(time.perf_counter())
        if len(stamps) == expected:
            done.set()

    if typed:
        bus.subscribe(FLOOD, on_any)
    else:
        bus.subscribe_raw(FLOOD.key("sim"), on_any)
    return stamps


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=["echo", "count", "sink"])
    parser.add_argument("--typed", action="store_true")
    parser.add_argument("--router", required=True)
    parser.add_argument("--credential", default="", help="bus credential file (a router with access control)")
    parser.add_argument("--expected", type=int, default=0)
    parser.add_argument("--idle-s", type=float, default=3.0)
    args = parser.parse_args()
    sys.setswitchinterval(0.001)
    config = BusConfig(router=args.router, credential=args.credential)
    with Bus(config, "sim", peer_name(args.mode, args.typed)) as bus:
        done = threading.Event()
        stamps: list[float] = []
        if args.mode == "echo":
            _echo(bus, args.typed)
        elif args.mode == "sink":  # takes everything, does nothing with it: stopped, it stops reading
            bus.subscribe_raw(f"{ROOT}/sim/**", lambda _s: None)
        else:
            stamps = _count(bus, args.typed, args.expected, done)
        bus.declare_alive()
        if args.mode in ("echo", "sink"):
            signal.signal(signal.SIGTERM, lambda *_: done.set())
            done.wait()
        else:
            while not done.wait(args.idle_s):
                if stamps and time.perf_counter() - stamps[-1] > args.idle_s:
                    break
            span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
            print(msgspec.json.encode({"count": len(stamps), "span_s": span}).decode(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
