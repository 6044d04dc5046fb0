"""The stack's inputs under fuzzing: every key a process subscribes to gets ``per_key`` bad payloads,
sent with the credential of that key's publisher (the worst case: a component of the stack gone wrong;
an outsider is not even admitted), then the stack must be back to normal.

The payloads, in turn: random bytes; a valid message of the key's type cut short; a valid message of
another topic's type (half of them naming their own type, half the key's); and the key's type with one
field broken (a float made NaN, a bounded number put out of its bounds, anything else given a value of
the wrong type). None of them is a message a handler may see, so each subscriber must count each one it
received as rejected. Figures:

- ``crashes``: processes that exited or were restarted meanwhile (their pid changed), must be 0;
- ``rejected`` beside ``expected``: the rejects the services' health counts on the fuzzed keys, and
  what each subscriber was sent (state streams may drop under congestion, so at most that many);
- ``ready_after_s``: from the last payload until every service's health is ready again (a detector
  without a model stays degraded saying so) and the executor holds nothing;
- ``planner_answer_s``: from the last payload until a plan request is answered, the planner's queue
  drained.

Targets: 0 crashes, every reject counted, ready and the planner answering within 5 s.
"""

from __future__ import annotations

import math
import random
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import msgspec.inspect as mi
import zenoh
from rich.console import Console

from cli.access import Grant, grants
from cli.graph import load
from cli.stack import DEFAULT_BUDGET_S, bring_up
from cli.supervise import StackDir, stop
from cli.watchdog import watched
from common import codec
from common.bus import Bus, BusConfig, encoding_for
from common.errors import DecodeError
from common.messages import Health, Plan, PlanRequest
from common.procs import free_port, wait_for
from common.topics import PLAN, PLAN_FAILURE, PLAN_REQUEST, TOPICS, health_pattern, topic_by_key
from services.twin.scenes import scene_goal

__all__ = ["TARGET_S", "payloads", "run"]

TARGET_S = 5.0
ROBOT = "sim"
SCENE = "pour"
_QUIET = Console(quiet=True)


def example(type_: Any) -> msgspec.Struct:
    """A valid instance of a wire type: every required field at its smallest valid value."""
    return msgspec.convert(_value(mi.type_info(type_)), type_)


def _value(t: mi.Type) -> Any:
    match t:
        case mi.StructType():
            fields = {f.name: _value(f.type) for f in t.fields if f.required}
            return {t.tag_field: t.tag, **fields} if t.tag_field else fields
        case mi.IntType():
            return t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else 0)
        case mi.FloatType():
            return t.ge if t.ge is not None else (t.gt + 1.0 if t.gt is not None else 0.0)
        case mi.StrType():
            return "x" * max(t.min_length or 1, 1)
        case mi.LiteralType():
            return t.values[0]
        case mi.UnionType():
            return _value(next(x for x in t.types if not isinstance(x, mi.NoneType)))
        case mi.Metadata():
            return _value(t.type)
        case mi.BoolType():
            return False
        case mi.DictType():
            return {}
        case _:
            return []


def _broken(value: Any, rng: random.Random) -> Any:
    """``value`` (builtins of a valid message) with one leaf broken so no decoder may take it."""
    paths = list(_leaves(value, ()))
    path, leaf = paths[rng.randrange(len(paths))]
    if isinstance(leaf, float):
        bad: Any = math.nan
    elif isinstance(leaf, int) and not isinstance(leaf, bool) and rng.random() < 0.5:
        bad = -1 if leaf == 0 else -leaf
    else:
        bad = {"not": "this"} if isinstance(leaf, str) else "not this"
    return _replaced(value, path, bad)


def _leaves(value: Any, path: tuple) -> Iterator[tuple[tuple, Any]]:
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _leaves(item, (*path, key))
    elif isinstance(value, list) and value:
        for index, item in enumerate(value):
            yield from _leaves(item, (*path, index))
    else:
        yield path, value


def _replaced(value: Any, path: tuple, new: Any) -> Any:
    if not path:
        return new
    head, *rest = path
    copy = dict(value) if isinstance(value, dict) else list(value)
    copy[head] = _replaced(value[head], tuple(rest), new)
    return copy


def payloads(type_: Any, rng: random.Random, n: int) -> Iterator[tuple[str, bytes, str]]:
    """``n`` bad payloads for a key carrying ``type_``: ``(kind, bytes, type name the encoding says)``;
    each one checked not to decode as ``type_`` (a broken field the type happens to allow is broken
    again elsewhere)."""
    valid = codec.encode(example(type_))
    others = sorted({t.type for t in TOPICS.values()} - {type_}, key=lambda t: t.__name__)
    # another type's message named as this one's decodes as this one where its fields are a superset
    # (unknown fields are ignored): those are sent naming their own type only
    encoded = {t: codec.encode(example(t)) for t in others}
    foreign = [t for t in others if not _decodes(encoded[t], type_)]
    builtins = msgspec.to_builtins(example(type_))
    for i in range(n):
        kind = i % 4
        if kind == 0:
            yield "random", rng.randbytes(rng.randrange(0, 300)), type_.__name__
        elif kind == 1:
            yield "truncated", valid[: rng.randrange(0, len(valid))], type_.__name__
        elif kind == 2:
            named_as_this = i % 8 == 6 and foreign
            pool = foreign if named_as_this else others
            other = pool[rng.randrange(len(pool))]
            said = type_.__name__ if named_as_this else other.__name__
            yield "wrong type", encoded[other], said
        else:
            yield "broken field", _broken_payload(builtins, type_, rng), type_.__name__


def _decodes(payload: bytes, type_: Any) -> bool:
    try:
        codec.decode(payload, type_)
    except DecodeError:
        return False
    return True


def _broken_payload(builtins: Any, type_: Any, rng: random.Random) -> bytes:
    while True:
        payload = msgspec.msgpack.encode(_broken(builtins, rng))
        if not _decodes(payload, type_):
            return payload


def _fuzzed_keys(granted: list[Grant]) -> dict[str, str]:
    """Every key a process subscribes to (the recorder's everything aside), and who publishes it."""
    owner = {key: g.identity for g in granted for key in g.puts}
    subscribed = {key for g in granted if g.token for key in g.subscribes if "*" not in key}
    return {key: owner[key] for key in sorted(subscribed) if key in owner}


def _bus(stack: StackDir, router: str, identity: str) -> Bus:
    config = BusConfig(router=router, credential=str(stack.credentials / identity), connect_timeout_ms=10000)
    return Bus(config, ROBOT, identity)


def _health(observer: Bus) -> dict[str, Health]:
    replies = observer.query(health_pattern(ROBOT), timeout=1.0)
    return {msg.service: msg for _key, msg in replies if isinstance(msg, Health)}


def _normal(health: dict[str, Health], services: list[str]) -> bool:
    """Every service ready; a detector with no model may stay degraded saying so."""
    if set(health) < set(services):
        return False
    detector = health.get("detector")
    no_model = detector is not None and detector.state == "degraded" and "no model" in detector.reason
    return all(h.state == "ready" or (name == "detector" and no_model) for name, h in health.items())


def _pids(stack: StackDir) -> dict[str, int]:
    return {info["name"]: info["pid"] for info in stack.processes() if info["statename"] == "RUNNING"}


def _plan_answered(operator: Bus, observer: Bus, deadline_s: float) -> float:
    """Ask for a plan until one comes (a busy or expired answer is asked again); when it came
    (monotonic): the planner's queue has drained by then."""
    answers: dict[str, Any] = {}
    subs = [
        observer.subscribe(t, lambda m: answers.setdefault(m.request_id, m)) for t in (PLAN, PLAN_FAILURE)
    ]
    pub = operator.publisher(PLAN_REQUEST)
    goal = list(scene_goal(SCENE))
    try:
        for attempt in range(10_000):
            request_id = f"fuzz-after-{attempt}"
            pub.publish(PlanRequest(header=pub.header(0), request_id=request_id, goal=goal))
            wait_for(lambda: request_id in answers, timeout=deadline_s)  # noqa: B023 - waited on at once
            if isinstance(answers[request_id], Plan):
                return time.monotonic()
            time.sleep(0.05)
        raise TimeoutError("the planner answered every request busy or expired")
    finally:
        for sub in subs:
            observer.undeclare(sub)


def _send(stack: StackDir, router: str, keys: dict[str, str], per_key: int, seed: int) -> None:
    """Put ``per_key`` payloads on each key, key after key, each with its owner's credential."""
    rng = random.Random(seed)
    sessions: dict[str, Bus] = {}
    try:
        for key, owner in keys.items():
            bus = sessions.get(owner) or sessions.setdefault(owner, _bus(stack, router, owner))
            topic = topic_by_key(key)
            pubs: dict[str, Any] = {}
            for _kind, payload, said in payloads(topic.type, rng, per_key):
                pub = pubs.get(said)
                if pub is None:
                    pub = pubs[said] = bus.session.declare_publisher(
                        key,
                        encoding=encoding_for_name(said),
                        congestion_control=zenoh.CongestionControl.BLOCK,
                    )
                pub.put(payload)
            for pub in pubs.values():
                pub.undeclare()
    finally:
        for bus in sessions.values():
            bus.close()


def encoding_for_name(name: str) -> Any:
    """The encoding of a message type by its name (the codec's registry)."""
    return encoding_for(codec.message_type(name))


def run(*, per_key: int = 10_000, seed: int = 0) -> dict[str, dict[str, Any]]:
    """Bring a stack up, fuzz every subscribed key, and measure how it comes back."""
    with tempfile.TemporaryDirectory(prefix="rtamp-fuzz-") as tmp:
        run_dir, router = Path(tmp), f"tcp/127.0.0.1:{free_port()}"
        settings = {"twin": [f"scene={SCENE}"]}
        state, _ = bring_up(
            run_dir, router=router, settings=settings, timeout=DEFAULT_BUDGET_S, console=_QUIET
        )
        stack = StackDir(run_dir)
        with watched(run_dir, lambda: stop(stack)):  # a bench killed meanwhile leaves no stack behind
            services = list(state.processes)
            granted = grants(load(), ROBOT)
            keys = _fuzzed_keys(granted)
            with _bus(stack, router, "observer") as observer, _bus(stack, router, "operator") as operator:
                wait_for(lambda: _normal(_health(observer), services), timeout=60)
                before, counted = _pids(stack), _health(observer)
                began = time.monotonic()
                _send(stack, router, keys, per_key, seed)
                ended = time.monotonic()
                planned_at = _plan_answered(operator, observer, 120)
                wait_for(lambda: _normal(_health(observer), services), timeout=120)
                ready_after = time.monotonic() - ended
                health = _health(observer)
                crashes = sorted(n for n, pid in before.items() if _pids(stack).get(n) != pid)
    expected, rejected = _tally(granted, keys, per_key, counted, health)
    return {
        "fuzz": {
            "keys": len(keys),
            "per_key": per_key,
            "payloads": per_key * len(keys),
            "send_s": round(ended - began, 2),
            "crashes": len(crashes),
            "crashed": ", ".join(crashes) or "-",
            "rejected": rejected,
            "expected": expected,
            "ready_after_s": round(ready_after, 3),
            "planner_answer_s": round(planned_at - ended, 3),
            "target_s": TARGET_S,
        },
    }


def _tally(
    granted: list[Grant],
    keys: dict[str, str],
    per_key: int,
    before: dict[str, Health],
    after: dict[str, Health],
) -> tuple[int, int]:
    """What the subscribers were sent on the fuzzed keys, and how many of those they counted rejected
    meanwhile."""
    by_name = {g.identity: g for g in granted}
    expected = rejected = 0
    for name, h in after.items():
        grant = by_name.get(name)
        if grant is None:
            continue
        for key in keys:
            if name == "twin" and key.endswith("/tick_ack"):
                continue  # the twin subscribes to the acks only in lockstep; this stack runs free
            if key in grant.subscribes or any("*" in s for s in grant.subscribes):
                expected += per_key
                was = before[name].rejected.get(key, {}) if name in before else {}
                rejected += sum(h.rejected.get(key, {}).values()) - sum(was.values())
    return expected, rejected
