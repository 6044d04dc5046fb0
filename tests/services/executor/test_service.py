"""The executor process with a real twin, planner and reactivity on a private router.

The router and the planner (the slowest to start) serve the whole module; each
test gets a fresh twin (plug scene, noise off, lockstep), reactivity and
executor, so every run starts from the scene's start. The twin clocks the
executor, the reactivity service and the test's gate (which holds the clock at a
tick where the test acts), except in the test that kills the reactivity process:
there it clocks the executor and the gate, so sim time goes on (and shows the
robot holding still) while reactivity is down.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import uuid
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import NamedTuple

import msgspec
import pytest
import yaml

from common.bus import Bus, BusConfig
from common.messages import (
    Action,
    EpisodeRequest,
    ExpectedState,
    Fact,
    Header,
    Health,
    Injection,
    JointTrajectory,
    JointTrajectorySegment,
    ObservedState,
    OperatorRequest,
    Outcome,
    Plan,
    PlanEvent,
    PlanRequest,
    SetEStop,
    Step,
    StepEvent,
    TrajectoryPoint,
)
from common.procs import Proc, private_router, wait_for
from common.robot import load_robot
from common.topics import (
    EPISODE,
    EXPECTED,
    INJECTION,
    JOINT_COMMAND,
    OBSERVED,
    OPERATOR_REQUEST,
    OUTCOME,
    PLAN,
    PLAN_EVENT,
    PLAN_REQUEST,
    STEP_EVENT,
    health_topic,
)
from services.reactivity.library import BUILTIN_DIR
from tests.tick_gate import TickGate
from tests.traffic import Traffic as Watched

RTAMP = str(Path(sys.executable).parent / "rtamp")
UNPLUG = [Fact("disconnected", ("plug",))]
START_S = 60.0
RUN_S = 60.0
PAUSE_RT = {
    "description": "The pause button (the e-stop fact) is not pressed; when it is, ask an operator.",
    "activation": "always",
    "monitoring": {"function": "fact", "state": "observed: not estop"},
    "reaction": {"trigger": ["teleop.error"]},
    "parameters": {"default": {"debounce_s": 0.0}},
}
WATCHED = (PLAN_EVENT, STEP_EVENT, EXPECTED, OBSERVED, JOINT_COMMAND, OPERATOR_REQUEST, OUTCOME)


def _header() -> Header:
    return Header(robot="sim", seq=0, stamp_ns=0)


class Traffic(Watched):
    """Everything the test watches, under the names its tests read."""

    def __init__(self, bus: Bus) -> None:
        super().__init__(bus, WATCHED, RUN_S)
        self.plan_events: list[PlanEvent] = self.got[PlanEvent]
        self.step_events: list[StepEvent] = self.got[StepEvent]
        self.expected: list[ExpectedState] = self.got[ExpectedState]
        self.observed: list[ObservedState] = self.got[ObservedState]
        self.segments: list[JointTrajectorySegment] = self.got[JointTrajectorySegment]
        self.requests: list[OperatorRequest] = self.got[OperatorRequest]
        self.outcomes: list[Outcome] = self.got[Outcome]

    def plan_event(self, event: str, plan_id: str = "") -> PlanEvent:
        def found() -> PlanEvent | None:
            return next(
                (e for e in self.plan_events if e.event == event and plan_id in ("", e.plan_id)), None
            )

        return self.wait(found, what=f"PlanEvent {event!r}")

    def has_started(self, step_id: str) -> bool:
        """(Read on the session's receiving thread, by a gate's predicate: no lock needed there.)"""
        return any(e.step_id == step_id and e.event == "started" for e in self.step_events)


class Module(NamedTuple):
    router: str
    bus: Bus
    log_dir: Path


class Stack(NamedTuple):
    router: str
    bus: Bus
    traffic: Traffic
    gate: TickGate
    procs: dict[str, Proc]
    log_dir: Path

    def start_reactivity(self, *settings: str) -> Proc:
        proc = _start("reactivity", self.router, self.log_dir, *settings)
        self.procs["reactivity"] = proc
        _wait_alive(self.bus, proc, "reactivity")
        return proc


def _start(service: str, router: str, log_dir: Path, *settings: str) -> Proc:
    args = [arg for setting in settings for arg in ("--set", setting)]
    log = log_dir / f"{service}-{uuid.uuid4().hex[:6]}.log"
    return Proc.module(f"services.{service}", "--router", router, *args, log=log)


def _wait_alive(bus: Bus, proc: Proc, service: str) -> None:
    wait_for(lambda: ("sim", service) in bus.alive("sim") or not proc.alive(), timeout=START_S)
    assert proc.alive(), proc.output()


@pytest.fixture(scope="module")
def module(tmp_path_factory) -> Iterator[Module]:
    log_dir = tmp_path_factory.mktemp("executor_stack")
    with private_router(log_dir) as router, Bus(BusConfig(router=router), "sim", "test") as bus:
        planner = _start("planner", router, log_dir)
        try:
            _wait_alive(bus, planner, "planner")
            yield Module(router, bus, log_dir)
        finally:
            planner.stop()


@contextmanager
def stack(
    module: Module, *, clocked: tuple[str, ...] = ("executor", "reactivity"), reactivity: tuple[str, ...] = ()
):
    """A fresh twin, reactivity and executor on the module's router, all alive and ticking; the twin's
    clock also waits on the test's own gate (see ``tests.tick_gate``).

    The test's subscriptions are declared before the processes start, so they miss none of their
    messages, and undeclared at the end, so the module's session does not decode every observed state
    once per earlier test (a starved receiving task let its 1 s lease expire under load: the link
    dropped, and a plan's ``accepted`` with it)."""
    traffic, gate = Traffic(module.bus), TickGate(module.bus)
    seats = ", ".join((*clocked, gate.name))
    twin_settings = ("scene=plug", "noise=false", "clock=lockstep", f"clocked=[{seats}]", "geometry_hz=0")
    with ExitStack() as running:
        running.callback(traffic.close)
        running.callback(gate.close)
        procs = {
            "twin": running.enter_context(_start("twin", module.router, module.log_dir, *twin_settings)),
            "reactivity": _start("reactivity", module.router, module.log_dir, *reactivity),
        }
        running.callback(lambda: procs["reactivity"].stop())  # (restarted in a test, so looked up late)
        procs["executor"] = running.enter_context(_start("executor", module.router, module.log_dir))
        for name, proc in procs.items():
            _wait_alive(module.bus, proc, name)
        traffic.wait(lambda: len(traffic.expected) > 3, "the executor's expected states", START_S)
        yield Stack(module.router, module.bus, traffic, gate, procs, module.log_dir)


def request_plan(s: Stack) -> str:
    request_id = f"test-{uuid.uuid4().hex[:8]}"
    s.bus.publisher(PLAN_REQUEST).publish(PlanRequest(_header(), request_id, UNPLUG, scene="plug"))
    accepted = s.traffic.wait(
        lambda: next((e for e in s.traffic.plan_events if e.request_id == request_id), None),
        what="the executor taking the planner's plan",
    )
    assert accepted.event == "accepted", s.traffic.plan_events
    return accepted.plan_id


def outcome(s: Stack) -> Outcome:
    request_id = f"outcome-{uuid.uuid4().hex[:8]}"
    s.bus.publisher(EPISODE).publish(EpisodeRequest(_header(), request_id, "outcome"))
    return s.traffic.wait(
        lambda: next((o for o in s.traffic.outcomes if o.request_id == request_id), None), what="outcome"
    )


def health(s: Stack) -> Health:
    def answer() -> Health | None:
        replies = s.bus.query(health_topic("executor").key("sim"), timeout=1.0)
        return next((msg for _, msg in replies if isinstance(msg, Health)), None)

    return wait_for(answer, timeout=30)


def inject(s: Stack, fault: msgspec.Struct) -> None:
    s.bus.publisher(INJECTION).publish(Injection(_header(), f"inj-{uuid.uuid4().hex[:8]}", fault))


def test_a_planned_unplug_runs_to_completion_in_reactive_mode(module):
    with stack(module) as s:
        plan_id = request_plan(s)
        s.traffic.plan_event("finished", plan_id)
        done = outcome(s)
    assert done.success and done.measures["plug_disconnected"] == 1.0, done
    steps = [e.step_id for e in s.traffic.step_events if e.event == "finished"]
    assert steps == ["a0.approach", "a0.reach", "a0.close", "a1.pull"]


def _arm_speed(obs: ObservedState, joints: set[str]) -> float:
    return max(abs(v) for n, v in zip(obs.joints.names, obs.joints.velocities, strict=True) if n in joints)


def test_killing_reactivity_holds_the_robot_still_and_its_restart_resumes_the_run(module):
    arm = set(load_robot().arm("right").joints)
    with stack(module, clocked=("executor",)) as s:
        s.gate.hold_when(lambda: s.traffic.has_started("a0.reach"))
        plan_id = request_plan(s)
        s.gate.wait_held(RUN_S)
        s.procs["reactivity"].signal(signal.SIGKILL)
        # The router sees the killed process's link close at once, or at the latest when the transport
        # lease (BusConfig.lease_ms) runs out without keep-alives; sim time is held meanwhile.
        wait_for(lambda: "reactivity is not alive" in health(s).reason, timeout=30)
        assert health(s).state == "degraded"
        s.gate.release()
        held = s.traffic.wait(
            lambda: next((e for e in reversed(s.traffic.expected) if e.holding), None), what="holding"
        ).header.stamp_ns
        settled, half_s = held + 500_000_000, 500_000_000
        s.traffic.wait(lambda: s.traffic.observed[-1].header.stamp_ns > settled + half_s, what="1 s held")
        with s.traffic.cond:
            still = [o for o in s.traffic.observed if settled <= o.header.stamp_ns <= settled + half_s]
            steps = {e.step_id for e in s.traffic.expected if e.header.stamp_ns >= held}
        assert len(still) >= 40 and max(_arm_speed(o, arm) for o in still) < 0.01
        assert steps == {"a0.reach"}, f"no step ended or began while reactivity was down: {steps}"
        s.start_reactivity()
        s.traffic.plan_event("finished", plan_id)
        done = outcome(s)
        assert health(s).state == "ready"
    assert done.success, done


def _pause_library(tmp_path: Path) -> Path:
    rts = tmp_path / "rts"
    rts.mkdir()
    (rts / "disconnect.yaml").write_text((BUILTIN_DIR / "disconnect.yaml").read_text())
    (rts / "pause.yaml").write_text(yaml.safe_dump(PAUSE_RT))
    return rts


def rtamp(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([RTAMP, *args], capture_output=True, text=True, timeout=60, check=False, env=env)


def test_teleop_error_pauses_the_run_and_rtamp_teleop_resume_continues_it(module, tmp_path):
    library = ("builtin_library=false", f"library=['{_pause_library(tmp_path)}']")
    with stack(module, reactivity=library) as s:
        s.gate.hold_when(lambda: s.traffic.has_started("a0.reach"))
        plan_id = request_plan(s)
        s.gate.wait_held(RUN_S)
        inject(s, SetEStop(pressed=True))
        s.gate.release()
        request = s.traffic.wait(lambda: s.traffic.requests and s.traffic.requests[0], what="a request")
        assert request.plan_id == plan_id and request.step_id == "a0.reach", request
        assert "paused" in health(s).reason
        inject(s, SetEStop(pressed=False))
        wrong = rtamp("teleop", "resume", "--router", s.router, "--request", "nobody")
        assert wrong.returncode == 1 and f"the pending one is {request.request_id!r}" in wrong.stderr
        done = rtamp("teleop", "resume", "--router", s.router, "--operator", "tester")
        assert done.returncode == 0, done.stdout + done.stderr
        assert f"pending {request.request_id}" in done.stdout and "answered resume as tester" in done.stdout
        assert f"executor: ready (plan {plan_id}" in done.stdout
        s.traffic.plan_event("finished", plan_id)
        assert outcome(s).success
    assert len(s.traffic.requests) == 1


def _bad_plan() -> Plan:
    joints = [*load_robot().arm("right").joints[:6], "openarm_right_joint9"]
    trajectory = JointTrajectory(joints, [TrajectoryPoint(0, [0.0] * 7), TrajectoryPoint(10**9, [0.1] * 7)])
    step = Step(id="a0.move", kind="transit", arm="right", trajectory=trajectory)
    return Plan(_header(), "plan-bad", 0, UNPLUG, [Action(id="a0", name="move", steps=[step])])


def test_a_plan_naming_an_unknown_joint_is_refused_naming_it_and_nothing_moves(module):
    with stack(module) as s:
        s.bus.publisher(PLAN).publish(_bad_plan())
        refused = s.traffic.plan_event("refused", "plan-bad")
        ticks = len(s.traffic.expected)
        s.traffic.wait(lambda: len(s.traffic.expected) > ticks + 20, what="20 more ticks")
        with s.traffic.cond:
            segments, planned = list(s.traffic.segments), {e.plan_id for e in s.traffic.expected}
    assert "openarm_right_joint9" in refused.reason and "a0.move" in refused.reason, refused.reason
    assert segments == [] and planned == {""}
