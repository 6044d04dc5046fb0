"""Bus benchmarks: the typed layer against raw zenoh bytes, measured in the same run.

Each figure is printed beside its baseline with a ``*_ratio`` field, because
these machines are noisy and only a ratio measured in one run means anything.
Every measurement runs through a private router, between separate processes.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import sys
import tempfile
import threading
import time
import timeit
from pathlib import Path
from typing import Any

import msgspec
from mcap.reader import make_reader

from benchmarks.access import sides
from benchmarks.payloads import observed_state
from benchmarks.peer import FLOOD, FLOOD_ROUTER, PING, PONG, peer_name, raw_publisher
from common import codec
from common.bus import Bus, BusConfig
from common.errors import RtampError
from common.messages import ObservedState
from common.procs import PYTHON, Proc, private_router, wait_for
from common.topics import OBSERVED, Topic

__all__ = ["run"]


def _wait_alive(bus: Bus, service: str) -> None:
    wait_for(lambda: ("sim", service) in bus.alive("sim"), timeout=15)


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def _peer(router: str, work: Path, mode: str, typed: bool, *extra: str) -> Proc:
    args = [PYTHON, "-m", "benchmarks.peer", mode, "--router", router, *extra]
    return Proc(args + (["--typed"] if typed else []), work / f"{peer_name(mode, typed)}.log")


def _round_trips(
    sends: dict[str, tuple[Any, threading.Event]], rounds: int, *, warmup: int = 100, min_s: float = 0.0
) -> dict[str, dict[str, float]]:
    """Round trips in microseconds of each variant (a send and the event its pong sets), alternating
    variant by variant within each round: that puts them all under the same momentary load, which on a
    noisy machine matters more than any other precaution. The first ``warmup`` rounds are not counted;
    the counted ones go on for at least ``min_s``."""
    samples: dict[str, list[float]] = {name: [] for name in sends}
    began, i = time.monotonic(), 0
    while i < rounds + warmup or time.monotonic() - began < min_s:
        for name, (send, got) in sends.items():
            got.clear()
            start = time.perf_counter()
            send()
            if not got.wait(10.0):
                raise RtampError(f"no answer to round trip {i} ({name}) within 10 s: the bus stalled")
            if i >= warmup:
                samples[name].append((time.perf_counter() - start) * 1e6)
        i += 1
    return {
        n: {"p50_us": statistics.median(s), "p99_us": _percentile(s, 0.99), "max_us": max(s)}
        for n, s in samples.items()
    }


def typed_sends(bus: Bus, pairs: dict[str, tuple[Topic, Topic]]) -> dict[str, tuple[Any, threading.Event]]:
    """For :func:`_round_trips`: per name, a send of an observed state on its ping topic, and the event
    its echo on the pong topic sets."""
    msg, sends = observed_state(0), {}
    for name, (ping_topic, pong_topic) in pairs.items():
        got = threading.Event()
        bus.subscribe(pong_topic, lambda _m, got=got: got.set())
        ping = bus.publisher(ping_topic)
        sends[name] = (lambda ping=ping: ping.publish(msg), got)
    return sends


def _latency(bus: Bus, router: str, work: Path, rounds: int) -> dict[str, dict[str, float]]:
    """Round trips ping -> peer -> pong, raw and typed, through one router."""
    peers = [_peer(router, work, "echo", typed) for typed in (False, True)]
    try:
        for typed in (False, True):
            _wait_alive(bus, peer_name("echo", typed))
        msg = observed_state(0)
        payload = codec.encode(msg)
        typed_ping = bus.publisher(PING[True])
        raw_ping = raw_publisher(bus, PING[False])
        got = {"typed": threading.Event(), "raw": threading.Event()}
        bus.subscribe(PONG[True], lambda _m: got["typed"].set())
        bus.subscribe_raw(PONG[False].key("sim"), lambda _s: got["raw"].set())
        sends = {
            "raw": (lambda: raw_ping.put(payload), got["raw"]),
            "typed": (lambda: typed_ping.publish(msg), got["typed"]),
        }
        return _round_trips(sends, rounds)
    finally:
        for peer in peers:
            peer.stop()


def _throughput(bus: Bus, router: str, work: Path, typed: bool, count: int) -> dict[str, float]:
    """One-way messages per second received by the peer, publisher sending flat out.

    Both variants block on congestion rather than drop, so both deliver every
    message and the rates compare like with like.
    """
    peer = _peer(router, work, "count", typed, "--expected", str(count))
    return _flood(bus, peer, typed, count)


def _flood(bus: Bus, peer: Proc, typed: bool, count: int) -> dict[str, float]:
    """Send ``count`` observed states to a counting peer as fast as possible; its rate and losses."""
    msgs = [observed_state(i) for i in range(count)]
    try:
        _wait_alive(bus, peer_name("count", typed))
        if typed:
            pub = bus.publisher(FLOOD)
            for m in msgs:
                pub.publish(m)
        else:
            raw = raw_publisher(bus, FLOOD)
            for payload in [codec.encode(m) for m in msgs]:
                raw.put(payload)
        peer.popen.wait(60)
        result = json.loads(peer.output().strip().splitlines()[-1])
    finally:
        peer.stop()
    rate = result["count"] / result["span_s"] if result["span_s"] else 0.0
    return {"msgs_per_s": rate, "received": result["count"], "lost": count - result["count"]}


def _access(work: Path, rounds: int, count: int) -> dict[str, dict[str, float]]:
    """Typed round trips alternating between a router enforcing access control and one admitting
    everyone, then a typed flood through each: ``{"open"|"acl": {p50_us, p99_us, msgs_per_s, lost}}``."""
    with sides(work) as both:
        peers = [side.peer(work / name, "echo") for name, side in both.items()]
        try:
            sends = {}
            for name, side in both.items():
                _wait_alive(side.bus, peer_name("echo", True))
                sends |= typed_sends(side.bus, {name: (PING[True], PONG[True])})
            figures = _round_trips(sends, rounds)
        finally:
            for peer in peers:
                peer.stop()
        for name, side in both.items():
            counter = side.peer(work / name, "count", "--expected", str(count))
            figures[name].update(_flood(side.bus, counter, True, count))
    return figures


def _recorder(bus: Bus, router: str, work: Path, count: int) -> dict[str, float]:
    """Messages per second the recorder writes to MCAP, and how many it lost (must be 0): the twin's
    observed state, on its own key (the recorder takes only what the topic catalogue names)."""
    out = work / "recordings"
    args = [PYTHON, "-m", "services.recorder", "--router", router]
    args += ["--set", f"directory={out}", "--set", "file=bench.mcap"]
    with Proc(args, work / "recorder.log") as rec:
        _wait_alive(bus, "recorder")
        # blocking on congestion, as commands do: the figure is the recorder's, not a state stream's drops
        pub = raw_publisher(bus, OBSERVED._replace(traffic="command"))
        for payload in [codec.encode(observed_state(i)) for i in range(count)]:
            pub.put(payload)
        time.sleep(1.5)
        rec.signal(signal.SIGTERM)
        rec.popen.wait(30)
    with open(out / "bench.mcap", "rb") as f:
        key = OBSERVED.key("sim")
        times = [m.log_time for _s, ch, m in make_reader(f).iter_messages() if ch.topic == key]
    span_s = (times[-1] - times[0]) / 1e9 if len(times) > 1 else 0.0
    return {
        "msgs_per_s": len(times) / span_s if span_s else 0.0,
        "recorded": len(times),
        "lost": count - len(times),
    }


def _codec() -> dict[str, float]:
    """Per-message encode/decode cost of the typed codec against untyped msgspec."""
    msg = observed_state(1)
    raw = codec.encode(msg)
    plain = msgspec.to_builtins(msg)
    n = 20000

    def per_call(fn: Any) -> float:
        return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6

    return {
        "encode_us": per_call(lambda: codec.encode(msg)),
        "encode_baseline_us": per_call(lambda: msgspec.msgpack.encode(plain)),
        "decode_us": per_call(lambda: codec.decode(raw, ObservedState)),
        "decode_baseline_us": per_call(lambda: msgspec.msgpack.decode(raw)),
        "bytes": len(raw),
    }


def _beside(name: str, unit: str, value: float, baseline: float) -> dict[str, float]:
    """A figure beside its baseline: ``<name>_<unit>``, ``<name>_baseline_<unit>``, ``<name>_ratio``."""
    ratio = round(value / baseline, 3) if baseline else float("nan")
    return {f"{name}_{unit}": value, f"{name}_baseline_{unit}": baseline, f"{name}_ratio": ratio}


def run(rounds: int = 2000, flood: int = 50000, recorded: int = 40000) -> dict[str, Any]:
    """Run every bus benchmark once; figures beside baselines, with ratios."""
    sys.setswitchinterval(0.001)
    with tempfile.TemporaryDirectory(prefix="rtamp-bench-") as tmp:
        work = Path(tmp)
        with (
            private_router(work, settings=FLOOD_ROUTER) as router,
            Bus(BusConfig(router=router), "sim", "bench") as bus,
        ):
            latency = _latency(bus, router, work, rounds)
            raw = _throughput(bus, router, work, False, flood)
            typed = _throughput(bus, router, work, True, flood)
            rec = _recorder(bus, router, work, recorded)
        acl = _access(work, rounds, flood)
        cost = _codec()
    return {
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
        "latency": {
            "baseline": "raw zenoh bytes, same processes and router, alternating round by round",
            **_beside("p50", "us", latency["typed"]["p50_us"], latency["raw"]["p50_us"]),
            **_beside("p99", "us", latency["typed"]["p99_us"], latency["raw"]["p99_us"]),
            "target_ratio": 1.5,
        },
        "throughput": {
            "baseline": "raw zenoh bytes of the same size, one way, blocking on congestion",
            **_beside("rate", "msgs_per_s", typed["msgs_per_s"], raw["msgs_per_s"]),
            "lost": typed["lost"],
            "baseline_lost": raw["lost"],
            "message_bytes": cost["bytes"],
            "target_msgs_per_s": 50000,
        },
        "recorder": {
            "baseline": "raw zenoh one-way rate of the throughput test",
            **_beside("rate", "msgs_per_s", rec["msgs_per_s"], raw["msgs_per_s"]),
            "recorded": rec["recorded"],
            "lost": rec["lost"],
            "target_msgs_per_s": 20000,
        },
        "access": {
            "baseline": "a router without access control, same typed round trips (alternating round by "
            "round) and flood; the other enforces the stack's rules",
            **_beside("p50", "us", acl["acl"]["p50_us"], acl["open"]["p50_us"]),
            **_beside("p99", "us", acl["acl"]["p99_us"], acl["open"]["p99_us"]),
            **_beside("rate", "msgs_per_s", acl["acl"]["msgs_per_s"], acl["open"]["msgs_per_s"]),
            "lost": acl["acl"]["lost"],
            "baseline_lost": acl["open"]["lost"],
            "target_p50_ratio": 1.1,
            "target_rate_ratio": 0.8,
        },
        "codec": {
            "baseline": "untyped msgspec msgpack of the same message",
            **_beside("encode", "us", cost["encode_us"], cost["encode_baseline_us"]),
            **_beside("decode", "us", cost["decode_us"], cost["decode_baseline_us"]),
        },
    }
