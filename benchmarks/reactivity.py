"""Reactivity benchmarks: batched monitors against a py_trees tree of the same checks; the bus end to end.

*Per sample*: the domain engine (``services.reactivity.engine``) handles the
same observed states as a py_trees tree whose leaves are the equivalent
condition checks (estop, object in hand, free objects where the plan put
them, each debounced in sim time), ticked once per sample. The leaves read the
messages from a plain shared object rather than a py_trees blackboard, which
only favours the baseline. Instances: 1 estop + 1 in-hand + (n - 2) object
localisation monitors; observation noise (1 mm) keeps every check below its
tolerance, so each sample is a full evaluation.

*End to end*: the reactivity process on a private router, 100 active
monitors, observed states published at ``rate_hz`` of wall time; every fifth
sample moves one object out of tolerance, and the time from publishing it to
receiving the reaction request is measured (debounce and selection window
set to 0, so the figure is the service's latency, not a configured wait).
After each request the bench answers "applied", which re-arms the monitor.
"""

from __future__ import annotations

import math
import os
import random
import statistics
import sys
import tempfile
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import msgspec
import py_trees
import yaml

from common.bus import Bus, BusConfig
from common.messages import (
    ExpectedState,
    Fact,
    Header,
    InHand,
    ObservedState,
    PlanUpdateResult,
    Pose,
    Quat,
    ReactionRequest,
    Vec3,
)
from common.procs import PYTHON, Proc, private_router, wait_for
from common.topics import EXPECTED, OBSERVED, REACTION, UPDATE_RESULT, tick_ack_topic
from services.reactivity.engine import Engine, EngineConfig
from services.reactivity.library import BUILTIN_DIR, load_library

__all__ = ["run"]

PERIOD_NS = 2_000_000
HAND = (0.3, 0.0, 0.1)
GRASP = (0.0, 0.0, 0.05)
TOLERANCE_M = 0.03  # object_localization and in_hand defaults, action "pick"
DEBOUNCE_NS = 60_000_000
NOISE_M = 0.001


def _pose(x: float, y: float, z: float) -> Pose:
    return Pose(position=Vec3(x, y, z), orientation=Quat(1.0, 0.0, 0.0, 0.0))


def _header(t_ns: int) -> Header:
    return Header(robot="sim", seq=0, stamp_ns=t_ns)


def _free(n: int) -> list[str]:
    return [f"obj{i}" for i in range(max(n - 2, 0))]


def scene(n: int) -> ExpectedState:
    """A pick with ``container`` in the right hand and ``n - 2`` free objects on a grid."""
    objects = {
        name: _pose(0.2 + 0.01 * (i % 30), -0.3 + 0.01 * (i // 30), 0.0) for i, name in enumerate(_free(n))
    }
    return ExpectedState(
        header=_header(0),
        plan_id="bench",
        action_id="a1",
        action_name="pick",
        step_id="s1",
        objects=objects,
        in_hand={"container": InHand("right", _pose(*GRASP))},
        facts=[Fact("bound", ("container", "right"))],
    )


def samples(exp: ExpectedState, count: int, seed: int = 1) -> list[ObservedState]:
    """Noisy observations of the scene (within tolerance), one per control period."""
    rng = random.Random(seed)
    facts = [Fact("on", (name, "table")) for name in exp.objects] + [Fact("bound", ("container", "right"))]

    def noisy(p: Pose) -> Pose:
        q = p.position
        return _pose(q.x + rng.gauss(0, NOISE_M), q.y + rng.gauss(0, NOISE_M), q.z + rng.gauss(0, NOISE_M))

    out = []
    for i in range(count):
        objects = {name: noisy(p) for name, p in exp.objects.items()}
        objects["container"] = noisy(_pose(HAND[0] + GRASP[0], HAND[1] + GRASP[1], HAND[2] + GRASP[2]))
        out.append(
            ObservedState(
                header=_header(i * PERIOD_NS),
                objects=objects,
                end_effectors={"right": _pose(*HAND)},
                facts=facts,
            )
        )
    return out


# -- the baseline: the same checks as py_trees behaviours -------------------------------------


class _Now:
    """What the leaves read each tick: the current observed state and the plan's expectation."""

    obs: ObservedState
    exp: ExpectedState


class _Check(py_trees.behaviour.Behaviour, ABC):
    """A debounced condition leaf: FAILURE once its assumption has been broken for the debounce."""

    def __init__(self, name: str, now: _Now) -> None:
        super().__init__(name)
        self.now = now
        self.since = -1

    @abstractmethod
    def broken(self) -> bool:
        """Whether the checked assumption is violated on the current sample; each leaf says how."""

    def update(self) -> py_trees.common.Status:
        t = self.now.obs.header.stamp_ns
        if not self.broken():
            self.since = -1
            return py_trees.common.Status.SUCCESS
        if self.since < 0:
            self.since = t
        fired = t - self.since >= DEBOUNCE_NS
        return py_trees.common.Status.FAILURE if fired else py_trees.common.Status.SUCCESS


def _angle(a: Quat, b: Quat) -> float:
    dot = abs(a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z)
    return 2.0 * math.acos(min(1.0, dot))


class _ObjectAt(_Check):
    def __init__(self, obj: str, now: _Now) -> None:
        super().__init__(f"object_localization({obj})", now)
        self.obj = obj

    def broken(self) -> bool:
        seen, want = self.now.obs.objects[self.obj], self.now.exp.objects[self.obj]
        p, q = seen.position, want.position
        far = math.dist((p.x, p.y, p.z), (q.x, q.y, q.z)) > TOLERANCE_M
        return far or _angle(seen.orientation, want.orientation) > 0.5


class _InHand(_Check):
    def __init__(self, now: _Now) -> None:
        super().__init__("in_hand(container, right)", now)

    def broken(self) -> bool:
        obj, hand = self.now.obs.objects["container"], self.now.obs.end_effectors["right"]
        grasp = self.now.exp.in_hand["container"].transform.position
        w, x, y, z = (hand.orientation.w, -hand.orientation.x, -hand.orientation.y, -hand.orientation.z)
        v = (
            obj.position.x - hand.position.x,
            obj.position.y - hand.position.y,
            obj.position.z - hand.position.z,
        )
        tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
        rel = (
            v[0] + w * tx + y * tz - z * ty,
            v[1] + w * ty + z * tx - x * tz,
            v[2] + w * tz + x * ty - y * tx,
        )
        return math.dist(rel, (grasp.x, grasp.y, grasp.z)) > TOLERANCE_M


class _EStop(_Check):
    def __init__(self, now: _Now) -> None:
        super().__init__("estop", now)

    def broken(self) -> bool:
        return self.now.obs.estop


def _tree(n: int, now: _Now) -> py_trees.behaviour.Behaviour:
    leaves: list[py_trees.behaviour.Behaviour] = [_EStop(now), _InHand(now)]
    leaves += [_ObjectAt(obj, now) for obj in _free(n)]
    policy = py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=False)
    return py_trees.composites.Parallel("monitors", policy=policy, children=leaves)


# -- per-sample timing ------------------------------------------------------------------------


def _percentiles(values: list[float]) -> dict[str, float]:
    p50, p99, _ = _ms_percentiles(values)
    return {"p50_us": p50, "p99_us": p99}


def _time_engine(exp: ExpectedState, observed: list[ObservedState], n: int) -> list[float]:
    engine = Engine(load_library([BUILTIN_DIR]), EngineConfig())
    engine.handle(exp)
    engine.handle(observed[0])
    active = sum(len(b) for b in engine.banks.values())
    if active != n:
        raise RuntimeError(f"the bench scene has {active} active monitors, not {n}")
    times = []
    for obs in observed:
        start = time.perf_counter_ns()
        out = engine.handle(obs)
        times.append((time.perf_counter_ns() - start) / 1e3)
        if out:
            raise RuntimeError(f"noise within tolerance triggered a reaction: {out[0]}")
    return times


def _time_py_trees(exp: ExpectedState, observed: list[ObservedState], n: int) -> list[float]:
    now = _Now()
    now.exp = exp
    tree = _tree(n, now)
    times = []
    for obs in observed:
        now.obs = obs
        start = time.perf_counter_ns()
        tree.tick_once()
        times.append((time.perf_counter_ns() - start) / 1e3)
        if tree.status != py_trees.common.Status.SUCCESS:
            raise RuntimeError("noise within tolerance failed a py_trees check")
    return times


def _per_sample(n: int, count: int) -> dict[str, Any]:
    exp = scene(n)
    observed = samples(exp, count + 50)
    ours = _time_engine(exp, observed, n)[50:]
    base = _time_py_trees(exp, observed, n)[50:]
    a, b = _percentiles(ours), _percentiles(base)
    return {
        "monitors": n,
        "samples": count,
        "p50_us": a["p50_us"],
        "p50_baseline_us": b["p50_us"],
        "p50_speedup": round(b["p50_us"] / a["p50_us"], 2),
        "p99_us": a["p99_us"],
        "p99_baseline_us": b["p99_us"],
        "p99_speedup": round(b["p99_us"] / a["p99_us"], 2),
    }


# -- end to end over the bus ------------------------------------------------------------------


def _bench_library(work: Path) -> Path:
    """The shipped pose RTs and the estop with debounce 0, so latency is the service's own."""
    out = work / "rts"
    out.mkdir()
    for name in ("in_hand", "object_localization", "estop"):
        data = yaml.safe_load((BUILTIN_DIR / f"{name}.yaml").read_text())
        data["parameters"]["default"]["debounce_s"] = 0.0
        (out / f"{name}.yaml").write_text(yaml.safe_dump(data))
    return out


@contextmanager
def _reactivity(work: Path) -> Iterator[tuple[Bus, str]]:
    with private_router(work) as router:
        args = [PYTHON, "-m", "services.reactivity", "--router", router, "--set", "builtin_library=false"]
        args += ["--set", f"library=['{_bench_library(work)}']", "--set", "selection_window_s=0"]
        # A deviation here is an object put 5 cm off for one sample (5 m/s): the request must not wait
        # for it to settle, which is what a flung object's reaction does.
        args += ["--set", "settle_s=0"]
        with Proc(args, work / "reactivity.log"), Bus(BusConfig(router=router), "sim", "bench") as bus:
            wait_for(lambda: ("sim", "reactivity") in bus.alive(), timeout=15)
            time.sleep(0.3)
            yield bus, router


def _ms_percentiles(values: list[float]) -> tuple[float, float, float]:
    ordered = sorted(values) or [float("nan")]
    return (
        statistics.median(ordered),
        ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))],
        ordered[-1],
    )


def _end_to_end(count: int, rate_hz: float, monitors: int = 100) -> dict[str, Any]:
    """Deviation published -> request received; nominal sample published -> tick-ack received as the
    baseline (the same transport and wake-ups, without a reaction)."""
    exp = scene(monitors)
    victims = _free(monitors)
    sent: dict[int, float] = {}
    got: dict[int, float] = {}
    acked: dict[int, float] = {}
    requests: list[ReactionRequest] = []
    arrived = threading.Event()

    def on_request(req: ReactionRequest) -> None:
        got[req.header.stamp_ns] = time.perf_counter()
        requests.append(req)
        arrived.set()

    deviating: set[int] = set()
    with (
        tempfile.TemporaryDirectory(prefix="rtamp-bench-rx-") as tmp,
        _reactivity(Path(tmp)) as (bus, _router),
    ):
        bus.subscribe(REACTION, on_request)
        bus.subscribe(
            tick_ack_topic("reactivity"), lambda ack: acked.setdefault(ack.stamp_ns, time.perf_counter())
        )
        pub, answers = bus.publisher(OBSERVED), bus.publisher(UPDATE_RESULT)
        bus.publisher(EXPECTED).publish(exp)
        time.sleep(0.2)
        due = time.perf_counter()
        for i, obs in enumerate(samples(exp, count)):
            if i % 5 == 4:
                obj = victims[(i // 5) % len(victims)]
                moved = exp.objects[obj].position
                obs = msgspec.structs.replace(
                    obs, objects={**obs.objects, obj: _pose(moved.x + 0.05, moved.y, moved.z)}
                )
                deviating.add(obs.header.stamp_ns)
            due += 1.0 / rate_hz
            time.sleep(max(0.0, due - time.perf_counter()))
            arrived.clear()
            sent[obs.header.stamp_ns] = time.perf_counter()
            pub.publish(obs)
            if i % 5 == 4 and arrived.wait(0.5):
                req = requests[-1]
                answers.publish(
                    PlanUpdateResult(
                        header=answers.header(obs.header.stamp_ns),
                        request_id=req.request_id,
                        plan_id=req.plan_id,
                        revision=req.revision,
                        status="applied",
                    )
                )
        time.sleep(0.2)
    reaction = [(got[s] - sent[s]) * 1e3 for s in deviating if s in got]
    ack = [(acked[s] - t0) * 1e3 for s, t0 in sent.items() if s not in deviating and s in acked]
    p50, p99, worst = _ms_percentiles(reaction)
    ack_p50, ack_p99, _ = _ms_percentiles(ack)
    return {
        "monitors": monitors,
        "rate_hz": rate_hz,
        "deviations": len(deviating),
        "requests": len(reaction),
        "p50_ms": p50,
        "p99_ms": p99,
        "max_ms": worst,
        "target_p99_ms": 10.0,
        "baseline": "nominal sample published -> its tick-ack received, same run",
        "p50_baseline_ms": ack_p50,
        "p99_baseline_ms": ack_p99,
    }


def run(samples_per_size: int = 1000, sizes: tuple[int, ...] = (10, 100, 1000), e2e_samples: int = 500,
        rate_hz: float = 100.0) -> dict[str, Any]:  # fmt: skip
    """Per-sample processing against py_trees at each size, then the bus end to end."""
    sys.setswitchinterval(0.001)
    figures: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
    for n in sizes:
        figures[f"per_sample_{n}"] = {
            "baseline": "py_trees Parallel of the same debounced checks, ticked once per sample",
            **_per_sample(n, samples_per_size if n < 1000 else max(samples_per_size // 3, 100)),
        }
    figures["end_to_end"] = {
        "measure": "deviating observed state published -> reaction request received (wall)",
        **_end_to_end(e2e_samples, rate_hz),
    }
    return figures
