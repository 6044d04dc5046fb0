"""The detector process on a private router: its health with no model, a refused one and a good one; a
verdict for each finished execution of a real plan run by a real twin and executor in lockstep; and the
issue's test, an RT using ``learned_failure`` that triggers when the bottle drops during the carry.

The model is trained in the test, in seconds: a tiny Detect Model (``test_judge.TINY``) on windows of
the carry of the coaster scene's pick-and-place, recorded by the collector's own recorder (noise off):
a clean carry is success, a carry after the bottle left the hand (the collector's drop fault at three
instants) is failure. The stack (twin, executor, reactivity with only that RT, detector) is shared by
the module; each run resets the twin's episode first.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

import msgspec
import numpy as np
import pytest
import yaml

from cli.detector.collect.episode import Episode, Recorder
from cli.detector.collect.faults import Fault
from common.bus import Bus, BusConfig
from common.messages import (
    DetectorVerdict,
    EpisodeRequest,
    ExpectedState,
    Header,
    Health,
    Injection,
    MonitorStatus,
    Outcome,
    Plan,
    PlanEvent,
    ReactionRequest,
    StepEvent,
)
from common.procs import Proc, private_router, wait_for
from common.topics import (
    EPISODE,
    EXPECTED,
    INJECTION,
    MONITOR_STATUS,
    OUTCOME,
    PLAN,
    PLAN_EVENT,
    REACTION,
    STEP_EVENT,
    VERDICT,
    health_topic,
)
from services.detector.checkpoint import Checkpoint, save_checkpoint
from services.detector.config import DETECT_LABELS, DetectModelConfig, SupervisedConfig
from services.detector.inputs import execution_inputs
from services.detector.training import train_supervised
from services.detector.windows import sliding_windows
from tests.services.detector.test_judge import (
    DETECT_FEATURES,
    FEATURES,
    LABELS,
    TASK,
    TINY,
    drop,
    new_recorder,
    tiny_model,
)
from tests.tick_gate import TickGate
from tests.traffic import Traffic as Watched

START_S = 60.0
RUN_S = 90.0
RT_NAME = "carry_drop"
CARRY_RT = {
    "description": "The detector does not judge the carry of a place failing.",
    "activation": "action(place)",
    "monitoring": {"function": "learned_failure", "state": "verdict(place, transport)"},
    "reaction": {"trigger": ["teleop.error"]},
    "parameters": {"default": {"threshold": 0.5}},
}
FELL_S = 0.1
"""After the drop fires, the bottle is out of the hand within this long: windows ending later are failures."""


def _header() -> Header:
    return Header(robot="sim", seq=0, stamp_ns=0)


WATCHED = (VERDICT, REACTION, PLAN_EVENT, STEP_EVENT, EXPECTED, OUTCOME, MONITOR_STATUS)


class Traffic(Watched):
    """What the test watches: every message of its topics, per type."""

    def __init__(self, bus: Bus) -> None:
        super().__init__(bus, WATCHED, RUN_S)

    def of(self, kind: type, predicate: Callable[[msgspec.Struct], bool] = lambda m: True) -> list:
        with self.cond:
            return [m for m in self.got[kind] if predicate(m)]

    def after(self, kind: type, mark: int) -> list:
        """The messages of ``kind`` after the first ``mark`` of them."""
        with self.cond:
            return self.got[kind][mark:]

    def first(self, kind: type, predicate: Callable[[msgspec.Struct], bool], what: str, mark: int = 0):
        """Wait for the first message of ``kind`` (after the first ``mark``) that ``predicate`` accepts."""
        return self.wait(lambda: next((m for m in self.got[kind][mark:] if predicate(m)), None), what)


class Stack(NamedTuple):
    router: str
    bus: Bus
    traffic: Traffic
    gate: TickGate
    plan: Plan
    version: str


def _start(service: str, router: str, log_dir: Path, *settings: str, robot: str = "sim") -> Proc:
    args = [arg for setting in settings for arg in ("--set", setting)]
    log = log_dir / f"{service}-{robot}-{uuid.uuid4().hex[:6]}.log"
    return Proc.module(f"services.{service}", "--router", router, "--robot", robot, *args, log=log)


def _wait_alive(bus: Bus, proc: Proc, service: str, robot: str = "sim") -> None:
    wait_for(lambda: (robot, service) in bus.alive(robot) or not proc.alive(), timeout=START_S)
    assert proc.alive(), proc.output()


def health(bus: Bus, robot: str = "sim") -> Health:
    def answer() -> Health | None:
        replies = bus.query(health_topic("detector").key(robot), timeout=1.0)
        return next((msg for _, msg in replies if isinstance(msg, Health) and msg.state != "starting"), None)

    return wait_for(answer, timeout=30)


def carry_windows(episode: Episode, fired_ns: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Every window of the carry (its transport execution with its execution inputs, cut as training cuts
    them) with its label: 1 before the drop (or without one), 0 once the bottle is out of the hand."""
    (carry,) = [e for e in episode.executions if e.label == "transport"]
    inputs = execution_inputs(episode.features[carry.start : carry.stop], FEATURES)
    x, ends = sliding_windows(inputs, TINY["window"], 1)
    t = episode.t_ns[carry.start + ends]
    if fired_ns is None:
        return x, np.ones(len(x), dtype=np.int64)
    before, after = t < fired_ns, t >= fired_ns + FELL_S * 1e9
    return x[before | after], after[before | after].astype(np.int64) ^ 1


def train_drop_detector(recorder: Recorder, path: Path) -> str:
    """The tiny Detect Model of the module docstring, saved as ``path``/detect.pt; its version."""
    clean = recorder.record(recorder.prepare(TASK, plan_id="train-clean"))
    parts = [carry_windows(clean, None)]
    for fraction in (0.2, 0.5, 0.8):
        plan = recorder.prepare(TASK, plan_id=f"train-drop-{fraction}")
        episode = recorder.record(plan, fault=Fault("drop", 1, "transport", "a1.carry", *drop(fraction)))
        fired = episode.meta["fault"]["fired"]
        assert fired["applied"], fired
        parts.append(carry_windows(episode, round(fired["at_s"] * 1e9)))
    x, y = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    assert 0.2 < y.mean() < 0.8, "both classes are there"
    config = DetectModelConfig(n_features=len(DETECT_FEATURES), **TINY)
    trained = train_supervised(
        config,
        x,
        y,
        SupervisedConfig(steps=150, batch_size=32, lr=3e-3),
        features=list(DETECT_FEATURES),
        labels=list(DETECT_LABELS),
        save_to=path / "detect.pt",
    )
    assert trained.checkpoint.metrics["train_accuracy"] > 0.95, trained.checkpoint.metrics
    return trained.checkpoint.version


@pytest.fixture(scope="module")
def recorder() -> Recorder:
    return new_recorder()


@pytest.fixture(scope="module")
def module(tmp_path_factory) -> Iterator[tuple[str, Bus, Path]]:
    log_dir = tmp_path_factory.mktemp("detector_stack")
    with private_router(log_dir) as router, Bus(BusConfig(router=router), "sim", "test") as bus:
        yield router, bus, log_dir


@pytest.fixture(scope="module")
def stack(module, recorder) -> Iterator[Stack]:
    """Twin (coaster, noise off, lockstep clocking executor, reactivity, detector and the test's gate),
    executor, reactivity (the carry RT only) and a detector on the model trained meanwhile."""
    router, bus, log_dir = module
    rts = log_dir / "rts"
    rts.mkdir()
    (rts / f"{RT_NAME}.yaml").write_text(yaml.safe_dump(CARRY_RT))
    traffic = Traffic(bus)  # subscribed before the processes start, so it misses none of their messages
    gate = TickGate(bus)
    clocked = f"clocked=[executor, reactivity, detector, {gate.name}]"
    twin = ("scene=coaster", "noise=false", "clock=lockstep", clocked)
    procs = {
        "twin": _start("twin", router, log_dir, *twin, "geometry_hz=0"),
        "executor": _start("executor", router, log_dir),
        "reactivity": _start("reactivity", router, log_dir, "builtin_library=false", f"library=['{rts}']"),
    }
    try:
        model_dir = log_dir / "model"
        version = train_drop_detector(recorder, model_dir)
        plan = recorder.prepare(TASK, plan_id="plan")
        procs["detector"] = _start("detector", router, log_dir, f"model_dir={model_dir}")
        for name, proc in procs.items():
            _wait_alive(bus, proc, name)
        yield Stack(router, bus, traffic, gate, plan, version)
    finally:
        for proc in procs.values():
            proc.stop()
        gate.close()
        traffic.close()


def run(s: Stack, plan_id: str, on_carry: Callable[[], None] = lambda: None) -> tuple[int, int]:
    """Reset the twin's episode, run the plan as ``plan_id`` from its start (``on_carry`` at the tick the
    carry starts, the twin's clock held meanwhile); the index of this run's first verdict and first
    reaction request."""
    request_id = f"reset-{uuid.uuid4().hex[:8]}"
    s.bus.publisher(EPISODE).publish(EpisodeRequest(_header(), request_id, "reset"))
    s.traffic.first(Outcome, lambda o: o.request_id == request_id, "the twin's reset")
    seen = len(s.traffic.of(ExpectedState))
    s.traffic.wait(lambda: len(s.traffic.got[ExpectedState]) > seen + 10, "the executor in the new episode")
    marks = len(s.traffic.of(DetectorVerdict)), len(s.traffic.of(ReactionRequest))
    events, seen = s.traffic.got[StepEvent], len(s.traffic.of(StepEvent))
    # (read on the session's receiving thread, which fills it; from this run's events on)
    s.gate.hold_when(lambda: any(e.plan_id == plan_id and e.step_id == "a1.carry" for e in events[seen:]))
    s.bus.publisher(PLAN).publish(msgspec.structs.replace(s.plan, plan_id=plan_id))
    s.gate.wait_held(RUN_S)
    try:
        on_carry()
    finally:
        s.gate.release()
    return marks


def test_without_a_model_or_with_a_refused_one_the_service_stays_up_degraded(module, tmp_path):
    router, bus, log_dir = module
    refused = tmp_path / "refused"
    renamed = tuple("object.seen" if f == "object.present" else f for f in DETECT_FEATURES)
    model = tiny_model(0)
    save_checkpoint(
        refused / "detect.pt", Checkpoint(model.config, renamed, DETECT_LABELS, model.state_dict())
    )
    procs = {
        "none": _start("detector", router, log_dir, f"model_dir={tmp_path / 'none'}", robot="none"),
        "refused": _start("detector", router, log_dir, f"model_dir={refused}", robot="refused"),
    }
    try:
        for robot, proc in procs.items():
            _wait_alive(bus, proc, "detector", robot)
        none, bad = health(bus, "none"), health(bus, "refused")
    finally:
        for proc in procs.values():
            proc.stop()
    assert none.state == "degraded"
    assert none.reason == f"no model: {tmp_path / 'none'} missing (run `rtamp detector train --quick`)"
    assert bad.state == "degraded" and bad.reason.startswith("model refused: ")
    assert "missing ['object.present']" in bad.reason and "not expected ['object.seen']" in bad.reason
    assert "object.present" in procs["refused"].output(), "the refusal is logged"


def test_with_a_model_the_service_is_ready_and_names_its_version(stack):
    ready = health(stack.bus)
    assert ready.state == "ready" and f"model {stack.version} (" in ready.reason
    assert "source executions: fine-tuned for none, the other labels by detect.pt" in ready.reason


def test_a_clean_run_gets_one_final_verdict_per_execution_and_no_reaction(stack):
    first, reactions = run(stack, "clean")
    stack.traffic.first(PlanEvent, lambda e: e.plan_id == "clean" and e.event == "finished", "the plan's end")
    stack.traffic.first(DetectorVerdict, lambda v: v.label == "place" and v.final, "the place judged", first)
    verdicts = stack.traffic.after(DetectorVerdict, first)
    final = [v for v in verdicts if v.final]
    assert [(v.action_id, v.label) for v in final] == list(zip(["a0", "a0", "a1", "a1"], LABELS, strict=True))
    assert all(v.plan_id == "clean" and v.available and v.model == stack.version for v in verdicts)
    live = [v for v in verdicts if not v.final]
    assert {v.label for v in live} == set(LABELS) and len(live) > 40, "every 0.1 s of an 8 s plan"
    carry = [v for v in verdicts if v.label == "transport"]
    assert max(v.failure for v in carry) < 0.5, "a clean carry is judged a success"
    assert stack.traffic.after(ReactionRequest, reactions) == []
    status = stack.traffic.of(MonitorStatus, lambda m: any(i.rt == RT_NAME for i in m.monitors))
    readings = [i.value for m in status for i in m.monitors if i.rt == RT_NAME]
    assert any(np.isfinite(readings)), "the RT's monitor read the detector's verdicts"


def test_an_rt_using_learned_failure_triggers_when_the_bottle_drops_during_the_carry(stack):
    def drop_it() -> None:
        offset = drop(0.0)[1]
        stack.bus.publisher(INJECTION).publish(Injection(_header(), f"drop-{uuid.uuid4().hex[:6]}", offset))

    _, reactions = run(stack, "dropped", drop_it)
    request = stack.traffic.first(ReactionRequest, lambda r: True, "a reaction to the drop", reactions)
    (trigger,) = request.triggers
    assert (request.plan_id, request.action_id, request.policy) == ("dropped", "a1", "teleop.error")
    assert trigger.rt == RT_NAME and trigger.value > 0.5 and "place transport so far" in trigger.detail
    carry = [
        v for v in stack.traffic.of(DetectorVerdict) if v.plan_id == "dropped" and v.label == "transport"
    ]
    assert any(v.failure > 0.5 for v in carry)
