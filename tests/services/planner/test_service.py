"""The planner process on a private router beside a real twin: plans, failures by layer, health.

One router, twin (coaster scene, noise off) and planner (holding at most
:data:`MAX_PLANS` plans) serve the module's tests, which leave the scene as
they found it; the planner alone, with no twin, gets its own router. Faults of
the planner itself are injected into a planner service run in the test's
process, fed the twin's view of a real scene by the test.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import msgspec
import pytest

from common.bus import Bus, BusConfig
from common.messages import (
    Fact,
    Header,
    Health,
    Injection,
    InjectionResult,
    MoveObject,
    ObservedState,
    Plan,
    PlanFailure,
    PlanRequest,
    PlanUpdate,
    PolicyResult,
    Pose,
    ReactionRequest,
    SetNoise,
    Vec3,
    WorldDescription,
)
from common.procs import Proc, private_router, wait_for
from common.topics import (
    EXECUTOR_PLAN_REQUEST,
    INJECTION,
    INJECTION_RESULT,
    OBSERVED,
    PLAN,
    PLAN_FAILURE,
    PLAN_REQUEST,
    PLAN_UPDATE,
    POLICY_RESULT,
    REACTION,
    WORLD,
    health_topic,
    tick_ack_topic,
)
from services.planner.errors import (
    DomainError,
    GroundingError,
    MalformedGoalError,
    NoPathError,
    NoSymbolicPlanError,
    NotApplicableError,
    UnknownObjectError,
)
from services.planner.service import Failure, PlannerConfig, PlannerService, PlanStore, failure_of
from services.twin.scenes import scene_goal
from services.twin.sim import Sim

ON_COASTER = list(scene_goal("coaster"))
FAR = Pose(position=Vec3(0.70, 0.55, -0.332))
"""A place on the table no arm of the OpenArm reaches."""
ANSWER_S = 30.0
START_S = 40.0
MAX_PLANS = 2
"""How many plans the stack's planner holds: small, so a test sees one evicted."""


class Answers:
    """Every answer of one topic seen (Plan and PlanFailure by default), by request id."""

    def __init__(self, bus: Bus, topics=(PLAN, PLAN_FAILURE)) -> None:
        self._by_id: dict[str, msgspec.Struct] = {}
        self._lock = threading.Lock()
        for topic in topics:
            bus.subscribe(topic, self._add)

    def _add(self, msg: msgspec.Struct) -> None:
        with self._lock:
            self._by_id[msg.request_id] = msg

    def get(self, request_id: str) -> msgspec.Struct | None:
        with self._lock:
            return self._by_id.get(request_id)

    def wait(self, request_id: str, timeout: float = ANSWER_S) -> msgspec.Struct:
        return wait_for(lambda: self.get(request_id), timeout=timeout)


class Stack(NamedTuple):
    router: str
    bus: Bus
    answers: Answers
    twin: Proc
    planner: Proc


def start_twin(router: str, log_dir: Path) -> Proc:
    args = ("--router", router, "--set", "scene=coaster", "--set", "noise=false")
    return Proc.module("services.twin", *args, log=log_dir / "twin.log")


def start_planner(router: str, log_dir: Path, *settings: str) -> Proc:
    args = [arg for setting in settings for arg in ("--set", setting)]
    return Proc.module("services.planner", "--router", router, *args, log=log_dir / "planner.log")


def health(bus: Bus) -> Health | None:
    replies = bus.query(health_topic("planner").key("sim"), timeout=1.0)
    return replies[0][1] if replies else None


def wait_alive(bus: Bus, proc: Proc, service: str) -> None:
    wait_for(lambda: ("sim", service) in bus.alive() or not proc.alive(), timeout=START_S)
    assert proc.alive(), proc.output()


def ask(
    bus: Bus, request_id: str, goal: list[Fact], *, scene: str = "", robot: str = "sim", topic=PLAN_REQUEST
) -> float:
    """Publish a plan request (the operator's by default); returns the (monotonic) time it went out."""
    header = Header(robot=robot, seq=0, stamp_ns=0)
    bus.publisher(topic).publish(PlanRequest(header, request_id, goal, scene))
    return time.monotonic()


@contextlib.contextmanager
def planning_stack(log_dir: Path) -> Iterator[Stack]:
    """Router, twin and planner, with the planner ready (it has the twin's world)."""
    with private_router(log_dir) as router, Bus(BusConfig(router=router), "sim", "test") as bus:
        answers = Answers(bus)
        twin, planner = start_twin(router, log_dir), start_planner(router, log_dir, f"max_plans={MAX_PLANS}")
        try:
            wait_alive(bus, twin, "twin")
            wait_alive(bus, planner, "planner")
            wait_for(lambda: (h := health(bus)) is not None and h.state == "ready", timeout=30)
            # past the twin's first state (sim time 0), so a plan's stamp shows it came from an observed one
            stamps: list[int] = []
            bus.subscribe(OBSERVED, lambda msg: stamps.append(msg.header.stamp_ns))
            wait_for(lambda: stamps and stamps[-1] > 0, timeout=30)
            yield Stack(router, bus, answers, twin, planner)
        finally:
            codes = planner.stop(), twin.stop()
        assert codes == (0, 0), planner.output() + twin.output()


@pytest.fixture(scope="module")
def stack(tmp_path_factory) -> Iterator[Stack]:
    with planning_stack(tmp_path_factory.mktemp("planner_stack")) as running:
        yield running


def test_the_planner_is_ready_once_the_twins_world_has_arrived(stack):
    state = health(stack.bus)
    assert state.state == "ready" and state.reason == ""


def test_a_plan_request_is_answered_with_a_plan_of_pick_and_place_steps(stack, record_property):
    sent = ask(stack.bus, "r-plan", ON_COASTER)
    plan = stack.answers.wait("r-plan")
    record_property("request_to_plan_s", round(time.monotonic() - sent, 3))
    assert isinstance(plan, Plan), plan
    assert plan.request_id == "r-plan" and plan.revision == 0 and plan.plan_id
    assert plan.goal == ON_COASTER
    assert [a.name for a in plan.actions] == ["pick", "place"]
    assert all(action.steps for action in plan.actions)
    assert plan.header.robot == "sim" and plan.header.stamp_ns > 0, "stamped with the observed sim time"


def test_the_executors_plan_request_is_answered_like_the_operators(stack):
    ask(stack.bus, "r-executor", ON_COASTER, topic=EXECUTOR_PLAN_REQUEST)
    ask(stack.bus, "r-executor-ceiling", [Fact("on", ("bottle", "ceiling"))], topic=EXECUTOR_PLAN_REQUEST)
    plan, failure = stack.answers.wait("r-executor"), stack.answers.wait("r-executor-ceiling")
    assert isinstance(plan, Plan) and [a.name for a in plan.actions] == ["pick", "place"], plan
    assert isinstance(failure, PlanFailure) and failure.layer == "input" and "'ceiling'" in failure.reason


def reaction(request_id: str, policy: str, plan_id: str, revision: int, step: str = "") -> ReactionRequest:
    """A reaction request at the plan's first action (and ``step``), as the reactivity service sends it."""
    return ReactionRequest(Header("sim", 0, 0), request_id, policy, plan_id, revision, "a0", step)


def react(bus: Bus, request_id: str, policy: str, plan_id: str, revision: int, step: str = "") -> None:
    """Publish a reaction request at the plan's first action (and ``step``), like the reactivity service."""
    bus.publisher(REACTION).publish(reaction(request_id, policy, plan_id, revision, step))


def test_a_reaction_to_a_published_plan_gets_a_plan_update_and_an_applied_result(stack):
    updates, results = Answers(stack.bus, [PLAN_UPDATE]), Answers(stack.bus, [POLICY_RESULT])
    ask(stack.bus, "r-react", ON_COASTER)
    plan = stack.answers.wait("r-react")
    react(stack.bus, "x-replan", "geom.replan", plan.plan_id, 0, "a0.approach")
    result, update = results.wait("x-replan"), updates.wait("x-replan")
    assert isinstance(result, PolicyResult) and (result.status, result.reason) == ("applied", "")
    assert isinstance(update, PlanUpdate) and update.policy == "geom.replan"
    assert (update.plan_id, update.base_revision, update.revision) == (plan.plan_id, 0, 1)
    assert (update.from_action, update.from_step) == ("a0", "a0.approach")
    assert [a.name for a in update.actions] == ["pick", "place"]
    react(stack.bus, "x-old", "geom.replan", plan.plan_id, 0)
    react(stack.bus, "x-halt", "exec.halt", plan.plan_id, 1)
    react(stack.bus, "x-unknown", "symb.replan", "plan-nobody", 0)
    old, unknown = results.wait("x-old"), results.wait("x-unknown")
    assert old.status == "not_applicable" and "is at revision 1" in old.reason and "revision 0" in old.reason
    assert unknown.status == "not_applicable" and "unknown plan 'plan-nobody'" in unknown.reason
    assert results.get("x-halt") is None and updates.get("x-old") is None, "the executor handles exec.halt"


def test_the_planner_holds_the_plans_used_last_and_says_when_a_reaction_names_an_evicted_one(stack):
    results = Answers(stack.bus, [POLICY_RESULT])
    for k in (1, 2):
        ask(stack.bus, f"r-held-{k}", ON_COASTER)
    first, second = stack.answers.wait("r-held-1"), stack.answers.wait("r-held-2")
    react(stack.bus, "x-held-1", "geom.replan", first.plan_id, 0, "a0.approach")
    assert results.wait("x-held-1").status == "applied", "the first plan is now the one used last"
    ask(stack.bus, "r-held-3", ON_COASTER)
    third = stack.answers.wait("r-held-3")
    for request_id, plan in (("x-gone", second), ("x-first", first), ("x-third", third)):
        react(stack.bus, request_id, "geom.replan", plan.plan_id, 9)
    gone, kept_first, kept_third = (results.wait(r) for r in ("x-gone", "x-first", "x-third"))
    assert gone.status == "not_applicable"
    limit = f"plan {second.plan_id!r} is no longer held (the planner keeps the last {MAX_PLANS} plans)"
    assert gone.reason == limit
    assert "is at revision 1" in kept_first.reason and "is at revision 0" in kept_third.reason


def test_the_plan_store_evicts_the_plan_used_least_recently_and_remembers_that_it_did():
    store = PlanStore(2)
    plans = {name: Plan(Header("sim", 0, 0), name, 0, ON_COASTER, []) for name in ("p1", "p2", "p3")}
    store.keep(plans["p1"])
    store.keep(plans["p2"])
    assert store.latest("p1", 0) is plans["p1"], "a use: p2 is now the least recent"
    store.keep(plans["p3"])
    assert len(store) == 2 and store.latest("p3", 0) is plans["p3"]
    with pytest.raises(NotApplicableError, match=r"'p2' is no longer held \(the planner keeps the last 2"):
        store.latest("p2", 0)
    with pytest.raises(NotApplicableError, match=r"plan 'p9'; plans held, most recently used first: p3, p1$"):
        store.latest("p9", 0)
    store.keep(msgspec.structs.replace(plans["p1"], revision=1))
    with pytest.raises(NotApplicableError, match=r"'p1' is at revision 1, the request is for revision 0"):
        store.latest("p1", 0)


def test_a_goal_naming_an_unknown_object_fails_in_the_input_layer_naming_it(stack):
    ask(stack.bus, "r-ceiling", [Fact("on", ("bottle", "ceiling"))])
    failure = stack.answers.wait("r-ceiling")
    assert isinstance(failure, PlanFailure), failure
    assert failure.layer == "input"
    assert "'ceiling'" in failure.reason and "coaster" in failure.reason


def test_requests_for_another_scene_or_robot_or_without_an_id_fail_in_the_input_layer(stack):
    ask(stack.bus, "r-scene", ON_COASTER, scene="pour")
    ask(stack.bus, "r-robot", ON_COASTER, robot="other")
    ask(stack.bus, "", ON_COASTER)
    scene, robot, no_id = (stack.answers.wait(r) for r in ("r-scene", "r-robot", ""))
    assert scene.layer == robot.layer == no_id.layer == "input"
    assert "scene 'pour'" in scene.reason and "'coaster'" in scene.reason
    assert "robot 'other'" in robot.reason and "'sim'" in robot.reason
    assert "empty request_id" in no_id.reason


def test_a_malformed_request_payload_is_counted_and_the_planner_keeps_answering(stack):
    before = health(stack.bus).counters["decode_errors"]
    raw = stack.bus.publisher(PLAN_REQUEST)
    raw.put_raw(msgspec.msgpack.encode({"request_id": 5, "goal": "on(bottle, coaster)"}))
    raw.put_raw(b"\xc1 not msgpack")
    wait_for(lambda: health(stack.bus).counters["decode_errors"] >= before + 2, timeout=30)
    ask(stack.bus, "r-after", [Fact("on", ("bottle", "ceiling"))])
    assert stack.answers.wait("r-after").layer == "input"
    assert stack.planner.alive()


@pytest.fixture
def coaster_out_of_reach(stack) -> Iterator[None]:
    """Move the coaster where no arm reaches it, and wait for the twin to describe it there; put it back."""
    worlds: list[WorldDescription] = []
    results: list[InjectionResult] = []
    stack.bus.subscribe(WORLD, worlds.append)
    stack.bus.subscribe(INJECTION_RESULT, results.append)
    observed: list[ObservedState] = []
    stack.bus.subscribe(OBSERVED, observed.append)
    wait_for(lambda: worlds, timeout=30)
    home = next(o.pose for o in worlds[-1].objects if o.name == "coaster")
    injections = stack.bus.publisher(INJECTION)

    def move(pose: Pose, request_id: str) -> None:
        injections.publish(Injection(Header("sim", 0, 0), request_id, MoveObject("coaster", pose=pose)))
        wait_for(lambda: any(r.request_id == request_id for r in results), timeout=30)
        assert next(r for r in results if r.request_id == request_id).status == "applied"
        wait_for(lambda: abs(_coaster_x(worlds[-1]) - pose.position.x) < 0.01, timeout=30)
        # the planner plans from the observed poses: wait until they show it there too
        wait_for(lambda: abs(observed[-1].objects["coaster"].position.x - pose.position.x) < 0.01, timeout=30)

    move(FAR, "far")
    yield
    move(home, "home")


def _coaster_x(world: WorldDescription) -> float:
    return next(o.pose.position.x for o in world.objects if o.name == "coaster")


def test_a_coaster_no_arm_reaches_fails_in_the_symbolic_layer_saying_so(stack, coaster_out_of_reach):
    ask(stack.bus, "r-far", ON_COASTER)
    failure = stack.answers.wait("r-far")
    assert isinstance(failure, PlanFailure), failure
    assert failure.layer == "symbolic"
    assert "no arm reaches coaster" in failure.reason
    assert failure.failed_action == failure.failed_step == ""


def test_without_a_twin_the_planner_is_degraded_and_refuses_requests_saying_so(bus, router, tmp_path):
    answers = Answers(bus)
    planner = start_planner(router, tmp_path)
    try:
        wait_alive(bus, planner, "planner")
        state = health(bus)
        assert state.state == "degraded"
        assert "no world description from the twin yet" in state.reason
        ask(bus, "r-alone", ON_COASTER)
        failure = answers.wait("r-alone")
        assert failure.layer == "input"
        assert "the twin has not been heard yet" in failure.reason and "rt/sim/twin/world" in failure.reason
    finally:
        assert planner.stop() == 0, planner.output()


def test_when_the_twin_falls_silent_the_planner_degrades_and_refuses_to_plan_from_the_old_state(
    bus, router, tmp_path
):
    answers = Answers(bus)
    twin, planner = start_twin(router, tmp_path), start_planner(router, tmp_path, "twin_timeout_s=1.0")
    try:
        wait_alive(bus, twin, "twin")
        wait_alive(bus, planner, "planner")
        wait_for(lambda: health(bus).state == "ready", timeout=30)
        assert twin.stop() == 0
        wait_for(lambda: "the twin has been silent for" in health(bus).reason, timeout=30)
        assert health(bus).state == "degraded"
        ask(bus, "r-silent", ON_COASTER)
        failure = answers.wait("r-silent")
        assert failure.layer == "input" and "the twin has been silent for" in failure.reason
    finally:
        twin.stop()
        assert planner.stop() == 0, planner.output()


def test_planner_errors_map_to_the_layer_that_raised_them():
    grounding = GroundingError("pick(right, bottle, table)", "a0.approach", NoPathError("no path in 5 s"))
    assert failure_of(grounding) == Failure("geometric", "pick(right, bottle, table)", "a0.approach")
    assert failure_of(UnknownObjectError("goal names 'ceiling'")) == Failure("input")
    assert failure_of(MalformedGoalError("the goal is empty")) == Failure("input")
    assert failure_of(NoSymbolicPlanError("no plan", [], [], [])) == Failure("symbolic")
    assert failure_of(DomainError("object of unknown type")) == Failure("symbolic")
    assert failure_of(RuntimeError("a bug")) == Failure("internal")


@pytest.fixture
def planner_here(router, bus) -> Iterator[PlannerService]:
    """A planner service running in this process on the test's router, fed the coaster scene's start
    (the twin's observed state and world, published by the test), so a fault can be injected into it;
    clocked, as a lockstep twin runs it (the module's other planner runs free beside a free twin)."""
    with running_here(router, bus, clocked=True) as service:
        yield service


@contextlib.contextmanager
def running_here(router: str, bus: Bus, **settings) -> Iterator[PlannerService]:
    config = PlannerConfig(bus=BusConfig(router=router), twin_timeout_s=600.0, **settings)
    sim = Sim("coaster", 0)
    sim.inject(SetNoise())
    header = Header("sim", 0, sim.time_ns)
    with Bus(config.bus, "sim", "planner") as service_bus:
        service = PlannerService(config, service_bus)
        service.setup()
        stop = threading.Event()
        thread = threading.Thread(target=service.run, args=(stop,), name="planner-under-test")
        thread.start()
        try:
            observed, world = bus.publisher(OBSERVED), bus.publisher(WORLD)
            wait_for(lambda: _published(observed, world, sim, header) and service.condition()[0] == "ready")
            yield service
        finally:
            stop.set()
            thread.join(timeout=ANSWER_S)
            service.shutdown()


def _published(observed, world, sim: Sim, header: Header) -> bool:
    observed.publish(sim.observe(header))
    world.publish(sim.world(header))
    return True


def _crash(*_args, **_kwargs):
    raise RuntimeError("injected: the collision library failed")


def test_an_unexpected_error_inside_the_planner_still_answers_the_request_naming_it(
    planner_here, bus, monkeypatch, caplog
):
    answers, results = Answers(bus), Answers(bus, [POLICY_RESULT])
    ask(bus, "r-fine", ON_COASTER)
    plan = answers.wait("r-fine")
    assert isinstance(plan, Plan), plan
    monkeypatch.setattr(planner_here.planner, "grounding", _crash)  # plans and policies both ground
    with caplog.at_level(logging.ERROR, logger="services.planner.service"):
        ask(bus, "r-crash", ON_COASTER)
        failure = answers.wait("r-crash")
        bus.publisher(REACTION).publish(reaction("x-crash", "geom.replan", plan.plan_id, 0, "a0.approach"))
        result = results.wait("x-crash")
    assert isinstance(failure, PlanFailure) and failure.layer == "internal"
    assert failure.reason.startswith("internal error: RuntimeError: injected: the collision library failed")
    assert (result.status, result.policy) == ("not_applicable", "geom.replan")
    assert result.reason.startswith("internal error: RuntimeError: injected: the collision library failed")
    crashes = [r.getMessage() for r in caplog.records if r.exc_info and "crashed" in r.getMessage()]
    assert crashes == ["plan request 'r-crash' crashed", "reaction 'x-crash' crashed"], "with tracebacks"
    state, reason = planner_here.condition()
    assert state == "degraded" and "'x-crash' crashed: RuntimeError" in reason
    ask(bus, "r-after-crash", [Fact("on", ("bottle", "ceiling"))])
    assert answers.wait("r-after-crash").layer == "input", "the planner keeps answering"


def test_each_observed_tick_is_acked_once_every_request_before_it_is_answered(planner_here, bus):
    """What a lockstep twin that clocks the planner relies on: a tick that came after a request is
    acked only after the plan went out, so sim time stands still while the planner plans."""
    seen: list[tuple[str, int]] = []
    bus.subscribe(tick_ack_topic("planner"), lambda ack: seen.append(("ack", ack.stamp_ns)))
    bus.subscribe(PLAN, lambda plan: seen.append(("plan", plan.header.stamp_ns)))
    sim = Sim("coaster", 0)
    sim.inject(SetNoise())
    observed = bus.publisher(OBSERVED)
    before, after = (sim.observe(Header("sim", 0, t)) for t in (7_000_000_000, 7_010_000_000))
    observed.publish(before)
    ask(bus, "r-held", ON_COASTER)
    observed.publish(after)
    wait_for(lambda: ("ack", after.header.stamp_ns) in seen, timeout=ANSWER_S)
    ours = [s for s in seen if s[1] in (before.header.stamp_ns, after.header.stamp_ns)]
    assert ours == [
        ("ack", before.header.stamp_ns),
        ("plan", before.header.stamp_ns),
        ("ack", after.header.stamp_ns),
    ]


def _blocked_planning(service: PlannerService, monkeypatch) -> threading.Event:
    """Make the service's planner wait on the returned event before each plan: a planner that is slow."""
    go, plan = threading.Event(), service.planner.plan

    def slow(*args, **kwargs):
        go.wait(timeout=60)
        return plan(*args, **kwargs)

    monkeypatch.setattr(service.planner, "plan", slow)
    return go


def test_a_flood_of_requests_gets_a_bounded_queue_the_rest_answered_busy_at_once_and_counted(
    router, bus, monkeypatch
):
    answers = Answers(bus)
    with running_here(router, bus, clocked=True, max_queued=4) as service:
        go = _blocked_planning(service, monkeypatch)
        for i in range(12):
            ask(bus, f"r-flood-{i}", ON_COASTER)
        wait_for(lambda: len(_flood_answers(answers)) >= 7, timeout=ANSWER_S)
        busy = "the planner is busy: 4 requests wait"
        assert all(isinstance(a, PlanFailure) and busy in a.reason for a in _flood_answers(answers))
        go.set()
        for i in range(12):
            answers.wait(f"r-flood-{i}")
        planned = [i for i in range(12) if isinstance(answers.get(f"r-flood-{i}"), Plan)]
        assert 4 <= len(planned) <= 5, planned  # the one being planned, and the four that waited
        rejected = service.bus.stats.rejected()[PLAN_REQUEST.key("sim")]
        assert rejected == {"queue full": 12 - len(planned)}


def _flood_answers(answers: Answers) -> list[msgspec.Struct]:
    return [a for i in range(12) if (a := answers.get(f"r-flood-{i}")) is not None]


def test_a_free_running_planner_answers_a_request_that_waited_too_long_expired(router, bus, monkeypatch):
    answers = Answers(bus)
    with running_here(router, bus, max_wait_s=0.5) as service:
        go = _blocked_planning(service, monkeypatch)
        ask(bus, "r-first", ON_COASTER)
        ask(bus, "r-waits", ON_COASTER)
        time.sleep(1.0)  # the second request waits longer than max_wait_s behind the first
        go.set()
        assert isinstance(answers.wait("r-first"), Plan)
        expired = answers.wait("r-waits")
    assert isinstance(expired, PlanFailure) and expired.layer == "input"
    assert expired.reason.startswith("expired: it waited") and "max_wait_s 0.5" in expired.reason


def test_a_request_whose_world_is_past_its_deadline_is_answered_expired_and_one_in_time_is_planned(
    planner_here, bus
):
    """Sim time, so it holds in lockstep too: the observed state the planner has when it takes the
    request is 5 s; a deadline of 4 s is past, one of 6 s is not."""
    answers = Answers(bus)
    sim = Sim("coaster", 0)
    sim.inject(SetNoise())
    bus.publisher(OBSERVED).publish(sim.observe(Header("sim", 0, 5_000_000_000)))
    requests = bus.publisher(PLAN_REQUEST)
    for request_id, deadline_s in (("r-late", 4), ("r-in-time", 6)):
        header = Header(robot="sim", seq=0, stamp_ns=5_000_000_000)
        requests.publish(PlanRequest(header, request_id, ON_COASTER, deadline_ns=deadline_s * 1_000_000_000))
    late = answers.wait("r-late")
    assert isinstance(late, PlanFailure) and late.layer == "input"
    assert late.reason == "expired: the world is at 5.000 s, past the request's deadline 4.000 s"
    assert isinstance(answers.wait("r-in-time"), Plan)
