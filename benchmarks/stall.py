"""A subscriber that stops reading must not delay anyone else (``rtamp bench stall``).

A peer subscribes to every key and is then stopped (SIGSTOP: alive, its socket no longer read, as a
process whose network is cut), while the driver keeps a load of command-class traffic going that the
stopped peer would take (32 KiB samples at ``load_hz``, blocking on congestion, as commands do).
Between the driver and an echo peer, round trips of command and of safety traffic (a reaction's
class) are measured from the moment the peer is stopped, for ``STOPPED_S`` at least, beside the same
round trips before it was, in the same run (alternating command and safety round by round); the
slowest one (``max``) shows a stall that p99 would hide.

Targets: command round trips' p99 with the stopped peer at most 2x undisturbed; a safety round trip
(a reaction there and its answer back) at most 10 ms at p99.
"""

from __future__ import annotations

import signal
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from benchmarks.bus import _beside, _peer, _round_trips, _wait_alive, typed_sends
from benchmarks.peer import PING, PONG, SAFETY_PING, SAFETY_PONG, peer_name, raw_publisher
from common.bus import Bus, BusConfig
from common.procs import private_router
from common.topics import Topic

__all__ = ["run"]

LOAD = Topic("bench", "load", bytes, "command")
LOAD_BYTES = 32 * 1024
STOPPED_S = 3.0
"""How long the round trips are measured from the moment the peer is stopped: past its link's lease
(1 s), so the figures take in its buffers filling, the router's queue toward it filling, and the link
being closed."""


PAIRS = {"command": (PING[True], PONG[True]), "safety": (SAFETY_PING, SAFETY_PONG)}


def _load(bus: Bus, hz: float, stop: threading.Event) -> None:
    pub = raw_publisher(bus, LOAD)
    payload = bytes(LOAD_BYTES)
    period = 1.0 / hz
    next_at = time.monotonic()
    while not stop.is_set():
        pub.put(payload)
        next_at += period
        stop.wait(max(0.0, next_at - time.monotonic()))


def run(rounds: int = 1500, load_hz: float = 200.0, stuck_close_ms: int | None = None) -> dict[str, Any]:
    """The figures with the stack's router settings, or with ``stuck_close_ms`` instead of its
    :attr:`~common.bus.BusConfig.stuck_close_ms` (zenoh's own 5000 fails: no answer for seconds)."""
    settings = () if stuck_close_ms is None else (f"bus.stuck_close_ms={stuck_close_ms}",)
    with tempfile.TemporaryDirectory(prefix="rtamp-stall-") as tmp:
        work = Path(tmp)
        with (
            private_router(work, settings=settings) as router,
            Bus(BusConfig(router=router), "sim", "bench") as bus,
        ):
            echo, sink = _peer(router, work, "echo", True), _peer(router, work, "sink", True)
            stop = threading.Event()
            loader = threading.Thread(target=_load, args=(bus, load_hz, stop), name="load", daemon=True)
            try:
                for mode in ("echo", "sink"):
                    _wait_alive(bus, peer_name(mode, True))
                sends = typed_sends(bus, PAIRS)
                loader.start()
                before = _round_trips(sends, rounds)
                sink.signal(signal.SIGSTOP)
                try:
                    stalled = _round_trips(sends, rounds, warmup=0, min_s=STOPPED_S)
                finally:
                    sink.signal(signal.SIGCONT)
            finally:
                stop.set()
                if loader.is_alive():
                    loader.join(timeout=5)
                echo.stop()
                sink.stop()
    return {
        "stall": {
            "baseline": "the same round trips before the subscriber of everything was stopped",
            **_beside("p50", "us", stalled["command"]["p50_us"], before["command"]["p50_us"]),
            **_beside("p99", "us", stalled["command"]["p99_us"], before["command"]["p99_us"]),
            **_beside("safety_p99", "us", stalled["safety"]["p99_us"], before["safety"]["p99_us"]),
            **_beside("max", "us", stalled["command"]["max_us"], before["command"]["max_us"]),
            **_beside("safety_max", "us", stalled["safety"]["max_us"], before["safety"]["max_us"]),
            "target_p99_ratio": 2.0,
            "target_safety_p99_us": 10_000,
            "load_msgs_per_s": load_hz,
            "load_bytes": LOAD_BYTES,
        }
    }
