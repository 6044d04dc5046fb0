"""The planner on the bus: plan requests answered from the twin's latest view of the world.

Zenoh callbacks only keep the newest observed state and world description and
queue plan requests; the thread that calls :meth:`PlannerService.run` solves
the requests one at a time, in arrival order, with the
:class:`~services.planner.hybrid.HybridPlanner` built in ``setup()`` (so
``ready`` means the planner can plan). The world description is the twin's
periodic one, so a restarted planner needs to ask nobody for it.

Every request is answered with a :class:`~common.messages.Plan` on
``planner/plan`` or a :class:`~common.messages.PlanFailure` on
``planner/plan_failure``, both echoing its ``request_id``. Reaction requests
(``reactivity/reaction``) for the planner's policies (``geom.adapt``,
``geom.replan``, ``symb.replan``; the executor handles the others) join the
same queue and are answered by :class:`~services.planner.policies.Policies`
with a :class:`~common.messages.PlanUpdate` on ``planner/update`` and a
``PolicyResult`` (``applied``) on ``planner/policy_result``, or a
``PolicyResult`` (``not_applicable``, reason) alone. The service keeps every
plan it published by ``plan_id`` and revision, so it continues the plan the
executor runs; a request for an unknown plan or an old revision is not
applicable. A request this
service cannot take (no twin heard, another robot, another scene) fails in
layer ``input`` before the planner runs; the planner's own errors map to the
layer that raised them (:func:`failure_of`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from typing import Annotated, Literal, NamedTuple

import msgspec

from common.bus import Bus
from common.config import ServiceConfig
from common.messages import (
    Header,
    ObservedState,
    Plan,
    PlanFailure,
    PlanRequest,
    PolicyResult,
    ReactionRequest,
    WorldDescription,
)
from common.runtime import Service, State
from common.topics import (
    OBSERVED,
    PLAN,
    PLAN_FAILURE,
    PLAN_REQUEST,
    PLAN_UPDATE,
    POLICY_RESULT,
    REACTION,
    WORLD,
)
from services.planner.errors import (
    GeometryError,
    GroundingError,
    MalformedFactError,
    MalformedGoalError,
    NoSymbolicPlanError,
    NotApplicableError,
    PlannerError,
)
from services.planner.hybrid import HybridPlanner
from services.planner.policies import POLICY_NAMES, Policies, spliced

__all__ = ["Failure", "PlannerConfig", "PlannerService", "failure_of"]

log = logging.getLogger(__name__)

Layer = Literal["input", "symbolic", "geometric"]
_PLACEHOLDER = Header(robot="", seq=0, stamp_ns=0)
"""The header handed to the planner; the published plan gets the plan publisher's next one."""


class PlannerConfig(ServiceConfig, kw_only=True, forbid_unknown_fields=True):
    """Which robot model to plan for, the seed of the sampling planner, and the time limits.

    ``budget_s`` bounds the motion planner's search per request (wall time);
    ``twin_timeout_s`` is how long (wall time) the twin may be silent before
    requests are refused instead of planned from an old state.
    """

    model: str = "openarm"
    seed: int = 1
    budget_s: Annotated[float, msgspec.Meta(gt=0, le=600)] = 5.0
    twin_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=3600)] = 3.0


class Failure(NamedTuple):
    """Where a planner error puts a :class:`PlanFailure`: its layer and what failed in it."""

    layer: Layer
    failed_action: str = ""
    failed_step: str = ""


def failure_of(error: Exception) -> Failure:
    """The layer (and failed action and step) of an error raised while planning.

    Malformed goals and facts are the request's fault (``input``); no action
    sequence is ``symbolic``; a step that cannot be grounded names its action
    and step (``geometric``); a domain that cannot state the problem is
    ``symbolic``. Anything else is a fault of the planner itself, reported as
    ``geometric``: the grounding is where the numeric libraries run.
    """
    if isinstance(error, (MalformedGoalError, MalformedFactError)):
        return Failure("input")
    if isinstance(error, NoSymbolicPlanError):
        return Failure("symbolic")
    if isinstance(error, GroundingError):
        return Failure("geometric", error.action, error.step)
    if isinstance(error, GeometryError):
        return Failure("geometric")
    if isinstance(error, PlannerError):
        return Failure("symbolic")
    return Failure("geometric")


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
        self._inbox: queue.SimpleQueue[PlanRequest | ReactionRequest] = queue.SimpleQueue()
        self._published: dict[tuple[str, int], Plan] = {}
        self._latest: dict[str, int] = {}
        self._observed: _Heard | None = None
        self._world: _Heard | None = None
        self._fault = ""

    def setup(self) -> None:
        cfg = self.config
        self._plans = self.bus.publisher(PLAN)
        self._failures = self.bus.publisher(PLAN_FAILURE)
        self._updates = self.bus.publisher(PLAN_UPDATE)
        self._results = self.bus.publisher(POLICY_RESULT)
        self.bus.subscribe(OBSERVED, self._on_observed)
        self.bus.subscribe(WORLD, self._on_world)
        started = time.perf_counter()
        self.planner = HybridPlanner(cfg.model, seed=cfg.seed, budget_s=cfg.budget_s)
        self.policies = Policies(self.planner)
        log.info("hybrid planner for %s built in %.2f s", cfg.model, time.perf_counter() - started)
        self.bus.subscribe(PLAN_REQUEST, self._inbox.put)
        self.bus.subscribe(REACTION, self._on_reaction)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                request = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if isinstance(request, ReactionRequest):
                self._react(request)
            else:
                self._answer(request)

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
        self._observed = _Heard(msg, time.monotonic())

    def _on_world(self, msg: WorldDescription) -> None:
        self._world = _Heard(msg, time.monotonic())

    def _on_reaction(self, msg: ReactionRequest) -> None:
        """Queue the reactions the planner answers; the executor handles the other policies."""
        if msg.policy in POLICY_NAMES:
            self._inbox.put(msg)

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
        except Exception as error:  # every request is answered, whatever went wrong
            self._planning_failed(request, error, observed)
            return
        stamp = observed.msg.header.stamp_ns
        self._plans.publish(msgspec.structs.replace(plan, header=self._plans.header(stamp)))
        self._keep(plan)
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
            plan = self._plan_for(request)
            refusal = self._reaction_refusal(request, observed, world)
            if refusal:
                raise NotApplicableError(refusal)
            update = self.policies.answer(request, plan, observed.msg, world.msg)
        except NotApplicableError as error:
            self._result(request, "not_applicable", str(error), observed)
            return
        except Exception as error:  # every request is answered, whatever went wrong
            log.error("reaction %s crashed", request.request_id, exc_info=error)
            self._fault = f"reaction {request.request_id!r} crashed: {error!r}"
            reason = f"internal planner error (see the planner's log): {error!r}"
            self._result(request, "not_applicable", reason, observed)
            return
        stamp = observed.msg.header.stamp_ns
        self._updates.publish(msgspec.structs.replace(update, header=self._updates.header(stamp)))
        self._keep(spliced(plan, update))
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

    def _plan_for(self, request: ReactionRequest) -> Plan:
        """The published plan the request continues; an unknown plan or an old revision is not applicable."""
        latest = self._latest.get(request.plan_id)
        if latest is None:
            known = ", ".join(sorted(self._latest)) or "none yet"
            raise NotApplicableError(f"unknown plan {request.plan_id!r}; plans published: {known}")
        if request.revision != latest:
            raise NotApplicableError(
                f"plan {request.plan_id!r} is at revision {latest}, "
                f"the request is for revision {request.revision} (an old one)"
            )
        return self._published[(request.plan_id, latest)]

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

    def _keep(self, plan: Plan) -> None:
        """Remember a published plan (each revision) so reactions can continue it."""
        self._published[(plan.plan_id, plan.revision)] = plan
        self._latest[plan.plan_id] = plan.revision

    def _planning_failed(self, request: PlanRequest, error: Exception, observed: _Heard) -> None:
        failure = failure_of(error)
        if isinstance(error, PlannerError):
            self._fail(request, failure, str(error), observed)
            return
        log.error("planning %s crashed", request.request_id, exc_info=error)
        self._fault = f"planning request {request.request_id!r} crashed: {error!r}"
        self._fail(request, failure, f"internal planner error (see the planner's log): {error!r}", observed)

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
        observed = self._observed
        if observed is None:
            return ""
        silent_s = time.monotonic() - observed.at
        if silent_s <= self.config.twin_timeout_s:
            return ""
        return (
            f"the twin has been silent for {silent_s:.1f} s (no observed state on "
            f"{OBSERVED.key(self.config.robot)}); plans are not made from a state that old"
        )
