"""Executor benchmarks: expected-state rate and jitter, and plan update to first setpoint, over the bus.

One private router per run; for each observe rate (100 Hz and 500 Hz) a
free-running twin process (plug scene, noise off, real time) and an executor
process in ``reactive`` mode whose control period matches. The benchmark
process declares the ``reactivity`` and ``planner`` liveliness tokens itself,
so the executor's fail-safe lets the robot move without their traffic, and
publishes the plan: one long, slow trajectory step of the right arm from
where the twin holds it (so nothing joins at the start and every update is a
small change).

*Rate and jitter*: while that step runs, the arrival times (wall) of the
executor's expected states at the benchmark, beside the arrival times of the
twin's observed states they answer (the baseline: what the executor is fed,
measured in the same run). Jitter is the standard deviation of the gaps.

*Update to setpoint*: plan updates of the running step (its trajectory a
little higher or lower) published one at a time; the time from publishing one
to receiving the first joint trajectory segment after it (every update is
checked ``applied``). The baseline, alternating with it update by update: an
observed state's round trip through an echo process on the same router (two
bus hops, as the update and its segment make, without the executor; the
update's size is reported beside it).
"""

from __future__ import annotations

import itertools
import math
import os
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import msgspec

from benchmarks.bus import _beside, _percentile
from benchmarks.peer import PING, PONG, peer_name
from common.bus import Bus, BusConfig
from common.messages import (
    Action,
    ExpectedState,
    Fact,
    Header,
    JointTrajectory,
    ObservedState,
    Plan,
    PlanEvent,
    PlanUpdate,
    PlanUpdateResult,
    Step,
    TrajectoryPoint,
)
from common.procs import PYTHON, Proc, private_router, wait_for
from common.robot import load_robot
from common.topics import EXPECTED, JOINT_COMMAND, OBSERVED, PLAN, PLAN_EVENT, PLAN_UPDATE, UPDATE_RESULT

__all__ = ["run"]

ARM = "right"
AMPLITUDE_RAD = 0.05
PERIOD_S = 8.0
"""The bench step's slow sine: small and slow, so updates never need a long join."""
POINT_S = 0.25
UPDATE_GAP_S = 0.05
START_S = 60.0


def _header(stamp_ns: int = 0) -> Header:
    return Header(robot="sim", seq=0, stamp_ns=stamp_ns)


def _trajectory(joints: list[str], start: list[float], duration_s: float, gain: float) -> JointTrajectory:
    """``start`` plus a slow ``(1 - cos)`` swing of every joint, a point every ``POINT_S``."""
    points = []
    w, a = 2 * math.pi / PERIOD_S, gain * AMPLITUDE_RAD / 2
    for i in range(round(duration_s / POINT_S) + 1):
        t = i * POINT_S
        swing, rate = a * (1 - math.cos(w * t)), a * w * math.sin(w * t)
        points.append(TrajectoryPoint(round(t * 1e9), [q + swing for q in start], [rate] * len(start)))
    return JointTrajectory(joint_names=joints, points=points)


def _step(joints: list[str], start: list[float], duration_s: float, gain: float = 1.0) -> Step:
    return Step(
        id="a0.swing", kind="transit", arm=ARM, trajectory=_trajectory(joints, start, duration_s, gain)
    )


def _action(step: Step) -> Action:
    return Action(id="a0", name="swing", args={"arm": ARM}, steps=[step])


class _Seen:
    """What the benchmark receives, with arrival times (``perf_counter``), under one lock."""

    def __init__(self, bus: Bus) -> None:
        self.cond = threading.Condition()
        self.observed: list[tuple[int, float]] = []
        self.expected: list[tuple[ExpectedState, float]] = []
        self.segments: list[float] = []
        self.results: dict[str, PlanUpdateResult] = {}
        self.events: list[PlanEvent] = []
        self.pongs = 0
        bus.subscribe(
            OBSERVED, lambda m: self._add(self.observed, (m.header.stamp_ns, time.perf_counter()), m)
        )
        bus.subscribe(EXPECTED, lambda m: self._add(self.expected, (m, time.perf_counter()), m))
        bus.subscribe(JOINT_COMMAND, lambda m: self._add(self.segments, time.perf_counter(), m))
        bus.subscribe(PLAN_EVENT, lambda m: self._add(self.events, m, m))
        bus.subscribe(UPDATE_RESULT, self._result)
        bus.subscribe(PONG[True], self._pong)

    def _add(self, into: list, item: Any, _msg: msgspec.Struct) -> None:
        with self.cond:
            into.append(item)
            self.cond.notify_all()

    def _result(self, msg: PlanUpdateResult) -> None:
        with self.cond:
            self.results[msg.request_id] = msg
            self.cond.notify_all()

    def _pong(self, _msg: ObservedState) -> None:
        with self.cond:
            self.pongs += 1
            self.cond.notify_all()

    def wait(self, predicate: Any, timeout: float, what: str) -> Any:
        with self.cond:
            if not self.cond.wait_for(predicate, timeout):
                raise RuntimeError(f"benchmark: no {what} within {timeout:g} s")
            return predicate()


class _Stack(NamedTuple):
    bus: Bus
    seen: _Seen
    observe_hz: float


@contextmanager
def _stack(router: str, work: Path, observe_hz: float) -> Iterator[_Stack]:
    """A twin and an executor at ``observe_hz``, an echo peer, and the tokens the fail-safe wants."""
    name = f"{observe_hz:g}hz"
    twin = [PYTHON, "-m", "services.twin", "--router", router, "--set", "scene=plug", "--set", "noise=false"]
    twin += ["--set", f"observe_hz={observe_hz:g}", "--set", "geometry_hz=0"]
    executor = [PYTHON, "-m", "services.executor", "--router", router, "--set", "mode=reactive"]
    executor += ["--set", f"control_period_s={1 / observe_hz:g}"]
    echo = [PYTHON, "-m", "benchmarks.peer", "echo", "--typed", "--router", router]
    with ExitStack() as stack:
        bus = stack.enter_context(Bus(BusConfig(router=router), "sim", "bench"))
        for service in ("reactivity", "planner"):
            stack.enter_context(Bus(BusConfig(router=router), "sim", service)).declare_alive()
        seen = _Seen(bus)
        for args, log in ((twin, "twin"), (executor, "executor"), (echo, "echo")):
            stack.enter_context(Proc(args, work / f"{log}-{name}.log"))
        for service in ("twin", "executor", peer_name("echo", True)):
            wait_for(lambda s=service: ("sim", s) in bus.alive("sim"), timeout=START_S)
        seen.wait(lambda: len(seen.expected) > 10, START_S, "expected state from the executor")
        yield _Stack(bus, seen, observe_hz)


def _start_plan(s: _Stack, duration_s: float) -> list[str]:
    """Publish the bench plan from the arm's observed joints; returns its joints."""
    joints = list(load_robot().arm(ARM).joints)
    latest = _latest_observed(s)
    by_name = dict(zip(latest.joints.names, latest.joints.positions, strict=True))
    start = [by_name[j] for j in joints]
    actions = [_action(_step(joints, start, duration_s))]
    plan = Plan(_header(latest.header.stamp_ns), "bench-plan", 0, [Fact("swung", (ARM,))], actions)
    s.bus.publisher(PLAN).publish(plan)
    s.seen.wait(lambda: any(e.event == "accepted" for e in s.seen.events), 5, "PlanEvent accepted")
    s.seen.wait(lambda: any(e.step_id == "a0.swing" for e, _ in s.seen.expected[-5:]), 5, "running step")
    return joints


def _latest_observed(s: _Stack) -> ObservedState:
    """One observed state, read directly (the callback keeps only stamps)."""
    got: list[ObservedState] = []
    sub = s.bus.subscribe(OBSERVED, got.append)
    wait_for(lambda: got, timeout=5, period=0.005)
    sub.undeclare()
    return got[0]


def _rate(s: _Stack, samples: int) -> dict[str, Any]:
    """Expected-state arrival gaps against the observed states' gaps, over the same ``samples`` ticks."""
    with s.seen.cond:
        first_obs = len(s.seen.observed)
    s.seen.wait(
        lambda: len(s.seen.observed) >= first_obs + samples + 1, samples / s.observe_hz * 3 + 10, "samples"
    )
    time.sleep(0.1)
    with s.seen.cond:
        obs = s.seen.observed[first_obs : first_obs + samples + 1]
        stamps = {stamp for stamp, _ in obs}
        exp = [(e.header.stamp_ns, t) for e, t in s.seen.expected if e.header.stamp_ns in stamps]
    moving = sum(1 for e, _ in s.seen.expected if e.header.stamp_ns in stamps and not e.holding)
    return {
        "observe_hz": s.observe_hz,
        "samples": samples,
        "expected_states": len(exp),
        "missing": len(stamps) - len({stamp for stamp, _ in exp}),
        "moving": moving,
        **_beside("rate", "hz", _hz(exp), _hz(obs)),
        **_beside("jitter", "ms", _jitter_ms(exp), _jitter_ms(obs)),
        **_beside("gap_p99", "ms", _gap_p99_ms(exp), _gap_p99_ms(obs)),
        "lag_p50_ms": _lag_ms(obs, exp, 0.5),
        "lag_p99_ms": _lag_ms(obs, exp, 0.99),
    }


def _gaps_ms(arrivals: list[tuple[int, float]]) -> list[float]:
    times = sorted(t for _, t in arrivals)
    return [(b - a) * 1e3 for a, b in itertools.pairwise(times)] or [float("nan")]


def _hz(arrivals: list[tuple[int, float]]) -> float:
    times = sorted(t for _, t in arrivals)
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0


def _jitter_ms(arrivals: list[tuple[int, float]]) -> float:
    gaps = _gaps_ms(arrivals)
    return statistics.pstdev(gaps) if len(gaps) > 1 else float("nan")


def _gap_p99_ms(arrivals: list[tuple[int, float]]) -> float:
    return _percentile(_gaps_ms(arrivals), 0.99)


def _lag_ms(obs: list[tuple[int, float]], exp: list[tuple[int, float]], q: float) -> float:
    """Observed state received -> the expected state of the same tick received, at the benchmark."""
    seen_at = dict(obs)
    lags = [(t - seen_at[stamp]) * 1e3 for stamp, t in exp if stamp in seen_at]
    return _percentile(lags, q) if lags else float("nan")


def _update(s: _Stack, joints: list[str], duration_s: float, revision: int) -> PlanUpdate:
    """The step again, from the arm's observed joints (as geom.adapt continues from the state now)."""
    latest = _latest_observed(s)
    by_name = dict(zip(latest.joints.names, latest.joints.positions, strict=True))
    start = [by_name[j] for j in joints]
    gain = 1.0 if revision % 2 else -1.0
    return PlanUpdate(
        header=_header(latest.header.stamp_ns),
        request_id=f"bench-update-{revision}",
        policy="geom.adapt",
        plan_id="bench-plan",
        base_revision=revision,
        revision=revision + 1,
        from_action="a0",
        from_step="a0.swing",
        actions=[_action(_step(joints, start, duration_s, gain))],
    )


def _updates(s: _Stack, joints: list[str], duration_s: float, count: int) -> dict[str, Any]:
    """Update published -> first segment received, alternating with an observed state's echo round trip."""
    updates, pings = s.bus.publisher(PLAN_UPDATE), s.bus.publisher(PING[True])
    to_setpoint: list[float] = []
    round_trip: list[float] = []
    ping = _latest_observed(s)
    for revision in range(count):
        update = _update(s, joints, duration_s, revision)
        with s.seen.cond:
            before = len(s.seen.segments)
        sent = time.perf_counter()
        updates.publish(update)
        got = s.seen.wait(lambda b=before: len(s.seen.segments) > b and s.seen.segments[b], 2, "segment")
        to_setpoint.append((got - sent) * 1e3)
        result = s.seen.wait(lambda r=update.request_id: s.seen.results.get(r), 2, "update result")
        if result.status != "applied":
            raise RuntimeError(f"benchmark update {update.request_id} was refused: {result.reason}")
        round_trip.append(_echo_ms(s, pings, ping))
        time.sleep(UPDATE_GAP_S)
    return {
        "observe_hz": s.observe_hz,
        "updates": count,
        **_beside("p50", "ms", statistics.median(to_setpoint), statistics.median(round_trip)),
        **_beside("p99", "ms", _percentile(to_setpoint, 0.99), _percentile(round_trip, 0.99)),
        "max_ms": max(to_setpoint),
        "update_bytes": len(msgspec.msgpack.encode(update)),
    }


def _echo_ms(s: _Stack, pings: Any, msg: ObservedState) -> float:
    with s.seen.cond:
        before = s.seen.pongs
    sent = time.perf_counter()
    pings.publish(msg)
    s.seen.wait(lambda: s.seen.pongs > before, 2, "pong from the echo peer")
    return (time.perf_counter() - sent) * 1e3


def run(samples: int = 1000, updates: int = 100, rates: tuple[float, ...] = (100.0, 500.0)) -> dict[str, Any]:
    """Rate and jitter, then update latency, at each observe rate; each figure beside its baseline."""
    sys.setswitchinterval(0.001)
    figures: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
    with tempfile.TemporaryDirectory(prefix="rtamp-bench-ex-") as tmp, private_router(Path(tmp)) as router:
        for hz in rates:
            duration_s = samples / hz + updates * (UPDATE_GAP_S + 0.05) + 20
            with _stack(router, Path(tmp), hz) as s:
                joints = _start_plan(s, duration_s)
                figures[f"expected_{hz:g}hz"] = {
                    "baseline": "the twin's observed states at the benchmark, same ticks",
                    **_rate(s, samples),
                }
                figures[f"update_{hz:g}hz"] = {
                    "measure": "plan update published -> first joint trajectory segment received (wall)",
                    "baseline": "an observed state's round trip through an echo process, alternating",
                    **_updates(s, joints, duration_s, updates),
                }
    return figures
