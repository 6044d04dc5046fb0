"""The planner on the bus: plan requests answered from the twin's latest view of the world.

Zenoh callbacks keep the newest observed state and world description and
queue the requests; the thread that calls :meth:`PlannerService.run` solves
them one at a time, in arrival order, with the
:class:`~services.planner.hybrid.HybridPlanner` built in ``setup()`` (so
``ready`` means the planner can plan). With ``clocked`` (a lockstep twin waits
for the planner's tick-acks) observed states and world descriptions join the
requests' queue instead: a request is solved from the state that came before
it, and each tick is acked once everything before it is answered, so sim time
stands still while the planner works and a seeded run repeats whatever the
machine's load. The world description is the twin's periodic one, so a
restarted planner needs to ask nobody for it.

Plan requests come from the operator (``operator/plan_request``) and from the
executor (``executor/plan_request``: in ``between_steps`` mode it asks for a
new plan when an action's preconditions fail); both are answered the same way,
with a :class:`~common.messages.Plan` on ``planner/plan`` or a
:class:`~common.messages.PlanFailure` on ``planner/plan_failure``, echoing the
request's ``request_id``. Reaction requests (``reactivity/reaction``) for the
planner's policies (``geom.adapt``, ``geom.replan``, ``symb.replan``; the
executor handles the others) join the same queue and are answered by
:class:`~services.planner.policies.Policies` with a
:class:`~common.messages.PlanUpdate` on ``planner/update`` and a
``PolicyResult`` (``applied``) on ``planner/policy_result``, or a
``PolicyResult`` (``not_applicable``, reason) alone. The service holds the
latest revision of the last ``max_plans`` plans it published or continued
(:class:`PlanStore`), so it continues the plan the executor runs without
growing with every plan; a request for an unknown, evicted or old revision of
a plan is not applicable, saying which.

A request this service cannot take (no twin heard, another robot, another
scene) fails in layer ``input`` before the planner runs; the planner's own
errors map to the layer that raised them (:func:`failure_of`). Anything else
that goes wrong while answering is a fault of the planner: the request is still
answered (layer ``internal``, or ``not_applicable`` with ``internal error: ...``
for a reaction) naming the exception, the traceback goes to the log, and the
health turns ``degraded`` naming the request.

The queue is bounded: at most ``max_queued`` requests wait, and one more is
answered at once (``input`` failure, or ``not_applicable``: "the planner is
busy"), counted in health's ``rejected``. A free-running planner answers a
request that waited longer than ``max_wait_s`` "expired" instead of planning
from a world that has moved on (a clocked one never does: sim time stands
still while it works, so nothing ages), and any planner one whose world is
past the request's own ``deadline_ns`` (sim time). A flood of requests therefore costs a
bounded queue and a bounded wait, and the planner is idle again once it stops.
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
import time
import uuid
from collections import OrderedDict
from typing import Annotated, Literal, NamedTuple

import msgspec

from common.bus import Bus
from common.config import ServiceConfig
from common.messages import (
    PLANNER_POLICIES,
    Header,
    ObservedState,
    Plan,
    PlanFailure,
    PlanRequest,
    PolicyResult,
    ReactionRequest,
    TickAck,
    WorldDescription,
)
from common.messages.plan import FailureLayer
from common.plans import spliced
from common.runtime import Service, State
from common.topics import (
    EXECUTOR_PLAN_REQUEST,
    OBSERVED,
    PLAN,
    PLAN_FAILURE,
    PLAN_REQUEST,
    PLAN_UPDATE,
    POLICY_RESULT,
    REACTION,
    WORLD,
    tick_ack_topic,
)
from services.planner.errors import (
    GeometryError,
    GroundingError,
    MalformedFactError,
    MalformedGoalError,
    MalformedObjectError,
    NoSymbolicPlanError,
    NotApplicableError,
    PlannerError,
)
from services.planner.hybrid import HybridPlanner
from services.planner.policies import Policies

__all__ = ["Failure", "PlanStore", "PlannerConfig", "PlannerService", "failure_of"]

log = logging.getLogger(__name__)

FORGOTTEN_IDS = 1024
"""How many evicted plan ids the store remembers, so a request for one says it was evicted, not unknown."""
_PLACEHOLDER = Header(robot="", seq=0, stamp_ns=0)
"""The header handed to the planner; the published plan gets the plan publisher's next one."""


class PlannerConfig(ServiceConfig, kw_only=True, forbid_unknown_fields=True):
    """Which robot model to plan for, the seed of the sampling planner, and the time limits.

    ``budget_s`` bounds the motion planner's search per request (wall time);
    ``twin_timeout_s`` is how long (wall time) the twin may be silent before
    requests are refused instead of planned from an old state; ``max_plans``
    is how many plans (the latest revision of each) are held for reactions;
    ``max_queued`` how many requests may wait, ``max_wait_s`` (wall time, free
    running only) how long one may wait before it is answered expired.
    ``clocked``: a lockstep twin waits for this planner's tick-acks (it lists it
    in its ``clocked``): observed states and world descriptions are then taken in
    order with the requests, a request is solved from the state that came before
    it, and each tick is acked once everything before it is answered. Otherwise
    a request is solved from the newest state heard, and no tick is acked.
    """

    model: str = "openarm"
    clocked: bool = False
    seed: int = 1
    budget_s: Annotated[float, msgspec.Meta(gt=0, le=600)] = 5.0
    twin_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=3600)] = 3.0
    max_plans: Annotated[int, msgspec.Meta(ge=1, le=100_000)] = 64
    max_queued: Annotated[int, msgspec.Meta(ge=1, le=10_000)] = 16
    max_wait_s: Annotated[float, msgspec.Meta(gt=0, le=3600)] = 10.0


class Failure(NamedTuple):
    """Where a planner error puts a :class:`PlanFailure`: its layer and what failed in it."""

    layer: FailureLayer
    failed_action: str = ""
    failed_step: str = ""


def failure_of(error: Exception) -> Failure:
    """The layer (and failed action and step) of an error raised while planning.

    Malformed goals, facts and world objects are the input's fault (``input``); no action
    sequence is ``symbolic``; a step that cannot be grounded names its action
    and step (``geometric``); a domain that cannot state the problem is
    ``symbolic``. Anything else is a fault of the planner itself (``internal``).
    """
    if isinstance(error, (MalformedGoalError, MalformedFactError, MalformedObjectError)):
        return Failure("input")
    if isinstance(error, NoSymbolicPlanError):
        return Failure("symbolic")
    if isinstance(error, GroundingError):
        return Failure("geometric", error.action, error.step)
    if isinstance(error, GeometryError):
        return Failure("geometric")
    if isinstance(error, PlannerError):
        return Failure("symbolic")
    return Failure("internal")


class PlanStore:
    """The latest revision of the ``capacity`` plans used last, by ``plan_id``; the least recent goes first.

    A reaction continues only the revision the executor runs (an older one is
    refused), so older revisions are not kept. Publishing a plan or an update,
    and every request for a held plan, count as a use. The ids of the last
    :data:`FORGOTTEN_IDS` evicted plans are remembered, so a request for one
    says it was evicted rather than unknown.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._plans: OrderedDict[str, Plan] = OrderedDict()
        self._evicted: OrderedDict[str, None] = OrderedDict()

    def __len__(self) -> int:
        return len(self._plans)

    def keep(self, plan: Plan) -> None:
        """Hold ``plan`` as its plan's latest revision, evicting the least recently used beyond capacity."""
        self._plans[plan.plan_id] = plan
        self._plans.move_to_end(plan.plan_id)
        self._evicted.pop(plan.plan_id, None)
        while len(self._plans) > self.capacity:
            gone, _ = self._plans.popitem(last=False)
            self._evicted[gone] = None
        while len(self._evicted) > FORGOTTEN_IDS:
            self._evicted.popitem(last=False)

    def latest(self, plan_id: str, revision: int) -> Plan:
        """The held plan ``plan_id`` if ``revision`` is its latest; NotApplicableError saying why not."""
        plan = self._plans.get(plan_id)
        if plan is None:
            raise NotApplicableError(self._missing(plan_id))
        self._plans.move_to_end(plan_id)
        if revision != plan.revision:
            raise NotApplicableError(
                f"plan {plan_id!r} is at revision {plan.revision}, "
                f"the request is for revision {revision} (an old one)"
            )
        return plan

    def _missing(self, plan_id: str) -> str:
        if plan_id in self._evicted:
            return f"plan {plan_id!r} is no longer held (the planner keeps the last {self.capacity} plans)"
        recent = list(reversed(self._plans))[:3]
        held = ", ".join(recent) + (f" and {len(self._plans) - 3} more" if len(self._plans) > 3 else "")
        return f"unknown plan {plan_id!r}; plans held, most recently used first: {held or 'none yet'}"


class _Waiting(NamedTuple):
    """A request in the queue and when it arrived (``time.monotonic()``)."""

    request: PlanRequest | ReactionRequest
    at: float


class _Heard(NamedTuple):
    """The newest message of one twin topic and when it arrived (``time.monotonic()``)."""

    msg: msgspec.Struct
    at: float


class PlannerService(Service[PlannerConfig]):
    """Answers plan requests with plans or failures; degraded until the twin's world is known."""

    name = "planner"
    Config = PlannerConfig

    def __init__(self, config: PlannerConfig, bus: Bus) -> None:
        super().__init__(config, bus)
        self._inbox: queue.SimpleQueue[_Heard | _Waiting] = queue.SimpleQueue()
        self._waiting = 0
        self._waiting_lock = threading.Lock()
        self.held = PlanStore(config.max_plans)
        self._observed: _Heard | None = None
        self._world: _Heard | None = None
        self._twin_heard_at: float | None = None
        """When the callback last received an observed state (the run thread may be busy solving)."""
        self._fault = ""

    def setup(self) -> None:
        cfg = self.config
        self._plans = self.bus.publisher(PLAN)
        self._failures = self.bus.publisher(PLAN_FAILURE)
        self._updates = self.bus.publisher(PLAN_UPDATE)
        self._results = self.bus.publisher(POLICY_RESULT)
        self._acks = self.bus.publisher(tick_ack_topic(self.name))
        self.bus.subscribe(OBSERVED, self._on_observed)
        self.bus.subscribe(WORLD, self._on_world)
        started = time.perf_counter()
        self.planner = HybridPlanner(cfg.model, seed=cfg.seed, budget_s=cfg.budget_s)
        self.policies = Policies(self.planner)
        log.info("hybrid planner for %s built in %.2f s", cfg.model, time.perf_counter() - started)
        for topic in (PLAN_REQUEST, EXECUTOR_PLAN_REQUEST):
            self.bus.subscribe(topic, functools.partial(self._queue, key=topic.key(cfg.robot)))
        self.bus.subscribe(REACTION, self._on_reaction)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                item = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if isinstance(item, _Heard):
                self._take(item)
            else:
                with self._waiting_lock:
                    self._waiting -= 1
                self._handle_waited(item)

    def _queue(self, request: PlanRequest | ReactionRequest, key: str) -> None:
        """Queue a request, or answer it at once when ``max_queued`` already wait (zenoh's thread)."""
        with self._waiting_lock:
            full = self._waiting >= self.config.max_queued
            if not full:
                self._waiting += 1
        if not full:
            self._inbox.put(_Waiting(request, time.monotonic()))
            return
        self.bus.stats.reject(key, "queue full")
        limit = self.config.max_queued
        self._refuse(request, f"the planner is busy: {limit} requests wait already (max_queued); ask later")

    def _handle_waited(self, waiting: _Waiting) -> None:
        """Answer a request from the queue, or say it expired: its world is past its deadline, or it
        waited too long (free running)."""
        waited, limit = time.monotonic() - waiting.at, self.config.max_wait_s
        deadline_ns = getattr(waiting.request, "deadline_ns", 0)
        now_ns = self._observed.msg.header.stamp_ns if self._observed else 0
        if deadline_ns and now_ns > deadline_ns:
            past = f"past the request's deadline {deadline_ns / 1e9:.3f} s"
            self._refuse(waiting.request, f"expired: the world is at {now_ns / 1e9:.3f} s, {past}")
        elif not self.config.clocked and waited > limit:
            why = f"expired: it waited {waited:.1f} s for the planner (max_wait_s {limit:g})"
            self._refuse(waiting.request, why)
        else:
            self.handle(waiting.request)

    def _refuse(self, request: PlanRequest | ReactionRequest, why: str) -> None:
        if isinstance(request, ReactionRequest):
            self._result(request, "not_applicable", why, self._observed)
        else:
            self._fail(request, Failure("input"), why, self._observed)

    def _take(self, heard: _Heard) -> None:
        """(Clocked) the newest observed state or world; an observed state's tick is acknowledged,
        since every request that came before it has been answered. A tick the twin re-sends while it
        waits is acknowledged again."""
        if isinstance(heard.msg, WorldDescription):
            self._world = heard
            return
        self._observed = heard
        stamp = heard.msg.header.stamp_ns
        self._acks.publish(TickAck(header=self._acks.header(stamp), service=self.name, stamp_ns=stamp))

    def handle(self, request: PlanRequest | ReactionRequest) -> None:
        """Answer one request; whatever goes wrong, it is answered (see :meth:`_internal_error`)."""
        try:
            if isinstance(request, ReactionRequest):
                self._react(request)
            else:
                self._answer(request)
        except Exception as error:  # every request is answered, whatever went wrong
            self._internal_error(request, error)

    def condition(self) -> tuple[State, str]:
        if self._fault:
            return "degraded", self._fault
        if self._world is None:
            return "degraded", f"no world description from the twin yet ({WORLD.key(self.config.robot)})"
        silence = self._twin_silence()
        if silence:
            return "degraded", silence
        return "ready", ""

    def _on_observed(self, msg: ObservedState) -> None:
        self._twin_heard_at = time.monotonic()
        self._heard(_Heard(msg, self._twin_heard_at))

    def _on_world(self, msg: WorldDescription) -> None:
        self._heard(_Heard(msg, time.monotonic()))

    def _heard(self, heard: _Heard) -> None:
        if self.config.clocked:
            self._inbox.put(heard)
        elif isinstance(heard.msg, WorldDescription):
            self._world = heard
        else:
            self._observed = heard

    def _on_reaction(self, msg: ReactionRequest) -> None:
        """Queue the reactions the planner answers; the executor handles the other policies."""
        if msg.policy in PLANNER_POLICIES:
            self._queue(msg, REACTION.key(self.config.robot))

    def _answer(self, request: PlanRequest) -> None:
        started = time.perf_counter()
        observed, world = self._observed, self._world
        refusal = self._refusal(request, observed, world)
        if refusal:
            self._fail(request, Failure("input"), refusal, observed)
            return
        try:
            plan = self.planner.plan(
                observed.msg,
                world.msg,
                list(request.goal),
                header=_PLACEHOLDER,
                plan_id=f"plan-{uuid.uuid4().hex[:12]}",
                request_id=request.request_id,
            )
        except PlannerError as error:
            self._fail(request, failure_of(error), str(error), observed)
            return
        self.held.keep(plan)
        stamp = observed.msg.header.stamp_ns
        self._plans.publish(msgspec.structs.replace(plan, header=self._plans.header(stamp)))
        steps = sum(len(a.steps) for a in plan.actions)
        elapsed = time.perf_counter() - started
        log.info(
            "%s: %s with %d actions, %d steps in %.3f s",
            request.request_id,
            plan.plan_id,
            len(plan.actions),
            steps,
            elapsed,
        )

    def _react(self, request: ReactionRequest) -> None:
        """Answer a reaction with an update and ``applied``, or ``not_applicable`` with the reason."""
        started = time.perf_counter()
        observed, world = self._observed, self._world
        try:
            plan = self.held.latest(request.plan_id, request.revision)
            refusal = self._reaction_refusal(request, observed, world)
            if refusal:
                raise NotApplicableError(refusal)
            update = self.policies.answer(request, plan, observed.msg, world.msg)
        except PlannerError as error:
            self._result(request, "not_applicable", str(error), observed)
            return
        self.held.keep(spliced(plan, update))
        stamp = observed.msg.header.stamp_ns
        self._updates.publish(msgspec.structs.replace(update, header=self._updates.header(stamp)))
        self._result(request, "applied", "", observed)
        log.info(
            "%s: %s %s revision %d -> %d from %s in %.3f s",
            request.request_id,
            request.policy,
            plan.plan_id,
            update.base_revision,
            update.revision,
            update.from_step,
            time.perf_counter() - started,
        )

    def _reaction_refusal(
        self, request: ReactionRequest, observed: _Heard | None, world: _Heard | None
    ) -> str:
        """Why the reaction cannot be computed from what the twin has said, or ``""``."""
        robot = self.config.robot
        if request.header.robot != robot:
            return f"the request is for robot {request.header.robot!r}, this planner plans for {robot!r}"
        if observed is None or world is None:
            return "the twin has not been heard yet: no observed state or world description"
        return self._twin_silence()

    def _result(
        self,
        request: ReactionRequest,
        status: Literal["applied", "not_applicable"],
        reason: str,
        observed: _Heard | None,
    ) -> None:
        stamp = observed.msg.header.stamp_ns if observed else 0
        if status != "applied":
            log.info("%s: %s not applicable: %s", request.request_id, request.policy, reason)
        header = self._results.header(stamp)
        self._results.publish(PolicyResult(header, request.request_id, request.policy, status, reason))

    def _internal_error(self, request: PlanRequest | ReactionRequest, error: Exception) -> None:
        """Answer a request the planner failed on unexpectedly, log the traceback and degrade the health.

        A plan request fails in layer ``internal``, a reaction is
        ``not_applicable``; both reasons name the exception's type and message.
        """
        kind = "reaction" if isinstance(request, ReactionRequest) else "plan request"
        what = f"{type(error).__name__}: {error}"
        log.error("%s %r crashed", kind, request.request_id, exc_info=error)
        self._fault = f"{kind} {request.request_id!r} crashed: {what}"
        reason = f"internal error: {what} (the planner's log has the traceback)"
        if isinstance(request, ReactionRequest):
            self._result(request, "not_applicable", reason, self._observed)
        else:
            self._fail(request, Failure("internal"), reason, self._observed)

    def _fail(self, request: PlanRequest, failure: Failure, reason: str, observed: _Heard | None) -> None:
        stamp = observed.msg.header.stamp_ns if observed else 0
        log.info("%s: %s failure: %s", request.request_id, failure.layer, reason)
        self._failures.publish(
            PlanFailure(
                header=self._failures.header(stamp),
                request_id=request.request_id,
                layer=failure.layer,
                reason=reason,
                failed_action=failure.failed_action,
                failed_step=failure.failed_step,
            )
        )

    def _refusal(self, request: PlanRequest, observed: _Heard | None, world: _Heard | None) -> str:
        """Why ``request`` cannot be planned with what the twin has said, or ``""`` when it can."""
        robot = self.config.robot
        if not request.request_id:
            return "the request has an empty request_id; give every request a unique one to match its answer"
        if request.header.robot != robot:
            sender = request.header.robot
            return f"the request is for robot {sender!r} (its header), this planner plans for robot {robot!r}"
        if observed is None or world is None:
            unheard = [t.key(robot) for t, heard in ((OBSERVED, observed), (WORLD, world)) if heard is None]
            unheard_keys = " and ".join(unheard)
            return f"the twin has not been heard yet: nothing on {unheard_keys} since the planner started"
        return self._twin_silence() or self._world_mismatch(request, world.msg)

    def _world_mismatch(self, request: PlanRequest, world: WorldDescription) -> str:
        """Why the twin's world is not the one ``request`` or this planner is for, or ``""``."""
        model = self.config.model
        if world.robot != model:
            return (
                f"the twin simulates robot model {world.robot!r}, this planner was built for "
                f"{model!r} (start it with --set model={world.robot})"
            )
        if request.scene and request.scene != world.scene:
            return f"the request is for scene {request.scene!r}, the twin runs scene {world.scene!r}"
        return ""

    def _twin_silence(self) -> str:
        """A reason when the twin's observed state is older than ``twin_timeout_s``, else ``""``."""
        if self._twin_heard_at is None:
            return ""
        silent_s = time.monotonic() - self._twin_heard_at
        if silent_s <= self.config.twin_timeout_s:
            return ""
        return (
            f"the twin has been silent for {silent_s:.1f} s (no observed state on "
            f"{OBSERVED.key(self.config.robot)}); plans are not made from a state that old"
        )
