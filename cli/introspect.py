"""``rtamp topics`` and ``rtamp echo``: look at a running stack, like the ROS 2 tools."""

from __future__ import annotations

import difflib
import sys
import threading
import time
from collections import Counter
from typing import Annotated

import msgspec
import typer
import yaml
import zenoh

from cli.access import OBSERVER
from cli.console import Table, out
from cli.options import DEFAULT_ROUTER, Robot, Router, join
from common import codec
from common.bus import schema_of
from common.errors import DecodeError
from common.topics import ROOT, TOPICS, robot_pattern

__all__ = ["register", "resolve_key"]

QUIET_S = 3.0
"""How long ``echo`` waits for a first message before it says nothing publishes there, and what does."""


def resolve_key(name: str, robot: str) -> str:
    """Accept a full key (``rt/sim/twin/observed``), a topic id (``twin/observed``) or a pattern."""
    if name.startswith(f"{ROOT}/"):
        return name
    if name in TOPICS:
        return TOPICS[name].key(robot)
    known = ", ".join(sorted(TOPICS))
    raise typer.BadParameter(f"{name!r} is neither a key (rt/...) nor a topic id; topic ids: {known}")


class _Tally:
    """Counts samples and bytes per key, with first and last arrival times."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.count: Counter[str] = Counter()
        self.bytes: Counter[str] = Counter()
        self.types: dict[str, str] = {}
        self.first: dict[str, float] = {}
        self.last: dict[str, float] = {}

    def __call__(self, sample: zenoh.Sample) -> None:
        key, now = str(sample.key_expr), time.monotonic()
        with self.lock:
            self.count[key] += 1
            self.bytes[key] += len(sample.payload)
            self.types[key] = schema_of(sample) or str(sample.encoding)
            self.first.setdefault(key, now)
            self.last[key] = now

    def rows(self, window_s: float) -> list[dict[str, object]]:
        with self.lock:
            return [
                {
                    "key": key,
                    "type": self.types[key],
                    "count": n,
                    "rate_hz": round(self._rate(key, n, window_s), 1),
                    "bytes_per_s": round(self.bytes[key] / window_s),
                }
                for key, n in sorted(self.count.items())
            ]

    def _rate(self, key: str, n: int, window_s: float) -> float:
        span = self.last[key] - self.first[key]
        return (n - 1) / span if n > 1 and span > 0 else n / window_s


def topics(
    router: Router = DEFAULT_ROUTER,
    robot: Annotated[str, typer.Option("--robot", help="robot name, or * for all")] = "*",
    duration: Annotated[float, typer.Option(help="seconds to listen")] = 2.0,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """List the keys that carry traffic, with type, count and rate."""
    tally = _Tally()
    pattern = f"{ROOT}/**" if robot == "*" else robot_pattern(robot)
    with join(router, robot if robot != "*" else "any", OBSERVER) as bus:
        bus.subscribe_raw(pattern, tally)
        time.sleep(duration)
    rows = tally.rows(duration)
    if as_json:
        sys.stdout.write(msgspec.json.encode(rows).decode() + "\n")
        return
    table = Table("key", "type", "count", "rate (Hz)", "B/s", title=f"traffic over {duration:g} s")
    for row in rows:
        table.add_row(*(str(row[c]) for c in ("key", "type", "count", "rate_hz", "bytes_per_s")))
    out.print(table if rows else "no traffic seen")


def _render(key: str, msg: msgspec.Struct, as_json: bool) -> str:
    if as_json:
        return codec.encode_json(msg).decode()
    body = yaml.safe_dump(msgspec.to_builtins(msg), sort_keys=False, default_flow_style=None)
    return f"--- {key} ({type(msg).__name__})\n{body}"


def echo(
    name: Annotated[str, typer.Argument(help="key, topic id (twin/observed) or key pattern")],
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
    count: Annotated[int, typer.Option("--count", "-n", help="stop after N messages (0: never)")] = 0,
    timeout: Annotated[float, typer.Option(help="give up after this many seconds (0: never)")] = 0.0,
    as_json: Annotated[bool, typer.Option("--json", help="one JSON object per line")] = False,
) -> None:
    """Print decoded messages from a key as they arrive."""
    key_expr = resolve_key(name, robot)
    done = threading.Event()
    printed = 0
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        nonlocal printed
        key = str(sample.key_expr)
        try:
            msg = codec.decode_named(sample.payload.to_bytes(), schema_of(sample) or "")
        except DecodeError as err:
            print(f"{key}: {err}", file=sys.stderr, flush=True)
            return
        with lock:
            if done.is_set():
                return
            print(_render(key, msg, as_json), flush=True)
            printed += 1
            if count and printed >= count:
                done.set()

    with join(router, robot, OBSERVER) as bus:
        traffic = _Tally()
        everything = bus.subscribe_raw(f"{ROOT}/**", traffic)  # only for the hint, dropped after it
        bus.subscribe_raw(key_expr, on_sample)
        quiet = min(QUIET_S, timeout) if timeout else QUIET_S
        finished = done.wait(quiet)
        bus.undeclare(everything)
        if not finished and not printed:
            print(_silence(key_expr, quiet, traffic), file=sys.stderr, flush=True)
        if not finished:
            finished = done.wait(timeout - quiet if timeout else None)
    if count and not finished:
        print(f"timed out after {timeout:g} s with {printed} of {count} messages", file=sys.stderr)
        raise typer.Exit(1)


def _silence(key_expr: str, waited_s: float, traffic: _Tally) -> str:
    """``nothing published on KEY in 3 s; ...``: the keys that do carry traffic closest to it."""
    heard = sorted(traffic.count)
    said = f"nothing published on {key_expr} in {waited_s:g} s (still listening)"
    if not heard:
        return f"{said}; nothing at all is published on {ROOT}/**: is the stack up (`rtamp status`)?"
    close = difflib.get_close_matches(key_expr, heard, n=3, cutoff=0.5)
    named = f"closest: {', '.join(close)}" if close else f"for example {', '.join(heard[:3])}"
    return f"{said}; {len(heard)} keys carry traffic, {named} (`rtamp topics` lists them)"


def register(app: typer.Typer) -> None:
    app.command()(topics)
    app.command()(echo)
