"""The planner on the bus: plan requests answered from the twin's latest view of the world.

Zenoh callbacks only keep the newest observed state and world description and
queue plan requests; the thread that calls :meth:`PlannerService.run` solves
the requests one at a time, in arrival order, with the
:class:`~services.planner.hybrid.HybridPlanner` built in ``setup()`` (so
``ready`` means the planner can plan). The world description is the twin's
periodic one, so a restarted planner needs to ask nobody for it.

Every request is answered with a :class:`~common.messages.Plan` on
``planner/plan`` or a :class:`~common.messages.PlanFailure` on
``planner/plan_failure``, both echoing its ``request_id``. A request this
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
from common.messages import Header, ObservedState, PlanFailure, PlanRequest, WorldDescription
from common.runtime import Service, State
from common.topics import OBSERVED, PLAN, PLAN_FAILURE, PLAN_REQUEST, WORLD
from services.planner.errors import (
    GeometryError,
    GroundingError,
    MalformedFactError,
    MalformedGoalError,
    NoSymbolicPlanError,
    PlannerError,
)
from services.planner.hybrid import HybridPlanner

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
        self._inbox: queue.SimpleQueue[PlanRequest] = queue.SimpleQueue()
        self._observed: _Heard | None = None
        self._world: _Heard | None = None
        self._fault = ""

    def setup(self) -> None:
        cfg = self.config
        self._plans = self.bus.publisher(PLAN)
        self._failures = self.bus.publisher(PLAN_FAILURE)
        self.bus.subscribe(OBSERVED, self._on_observed)
        self.bus.subscribe(WORLD, self._on_world)
        started = time.perf_counter()
        self.planner = HybridPlanner(cfg.model, seed=cfg.seed, budget_s=cfg.budget_s)
        log.info("hybrid planner for %s built in %.2f s", cfg.model, time.perf_counter() - started)
        self.bus.subscribe(PLAN_REQUEST, self._inbox.put)

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                request = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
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
