"""The executor service loop: the bus in front of :class:`~services.executor.runner.Runner`.

Zenoh calls each subscription back on its own thread; the callbacks only
queue the decoded messages (and liveliness changes of the peers the fail-safe
watches), and one thread (the one that calls :meth:`ExecutorService.run`)
feeds them to the runner in arrival order and publishes what it returns, each
on its type's topic, so the domain needs no locks. Observed states are the
exception: the queue holds a place for the newest one, so an executor that
falls behind a free-running twin skips to the world as it is now instead of
working through a backlog (its command lease counts from the state it
handles; a lockstep twin waits for each tick's ack, so there none is skipped). After each observed state
it publishes that tick's commands and expected state and *then* its tick-ack
(stamped with the state's sim time), so in lockstep the twin never advances
past a tick whose commands are not out yet.

At start the reactivity service and the planner count as not alive; the
liveliness subscription (with history) then reports the tokens present and
every change after, so the runner never trusts a monitor nobody has seen. (A
liveliness query made right after the session opens can miss tokens that are
there, so the subscription's history is the initial set.) The runner's status is copied after
every message for the health thread and the queryable that serves the pending
operator request (zenoh threads that must not touch the runner).
"""

from __future__ import annotations

import logging
import queue
import threading
from typing import NamedTuple

import msgspec

from common.bus import Bus, Publisher
from common.config import ServiceConfig
from common.messages import (
    Header,
    ObservedState,
    OperatorRequest,
    PlanEvent,
    PlanRequest,
    PlanUpdateResult,
    StepEvent,
    TickAck,
)
from common.robot import Kinematics, load_robot
from common.runtime import Service, State
from common.topics import (
    COMMAND_LEASE,
    COMMAND_RESULT,
    EXECUTOR_PLAN_REQUEST,
    EXPECTED,
    GRIPPER_COMMAND,
    JOINT_COMMAND,
    MONITOR_COMMAND,
    OBSERVED,
    OPERATOR_ANSWER,
    OPERATOR_PLAN,
    OPERATOR_REQUEST,
    PLAN,
    PLAN_EVENT,
    PLAN_FAILURE,
    PLAN_UPDATE,
    POLICY_RESULT,
    REACTION,
    REACTION_EVENT,
    STEP_EVENT,
    UPDATE_RESULT,
    VERDICT,
    WORLD,
    tick_ack_topic,
)
from services.executor.runner import Runner, RunnerConfig, RunnerStatus

__all__ = ["GATING", "NOTHING_PENDING", "WATCHED", "ExecutorConfig", "ExecutorService"]

log = logging.getLogger(__name__)

INPUTS = (
    PLAN,
    PLAN_FAILURE,
    PLAN_UPDATE,
    OBSERVED,
    WORLD,
    COMMAND_RESULT,
    REACTION,
    REACTION_EVENT,
    POLICY_RESULT,
    OPERATOR_ANSWER,
    OPERATOR_PLAN,
    VERDICT,
)
OUTPUTS = (
    EXPECTED,
    STEP_EVENT,
    PLAN_EVENT,
    JOINT_COMMAND,
    GRIPPER_COMMAND,
    COMMAND_LEASE,
    MONITOR_COMMAND,
    UPDATE_RESULT,
    OPERATOR_REQUEST,
    EXECUTOR_PLAN_REQUEST,
)
WATCHED = ("reactivity", "twin", "planner")
"""The peers whose liveliness the fail-safe follows."""
GATING = ("reactivity", "planner")
"""The peers that count as not alive until their token is seen. The twin needs no such start: nothing is
commanded before its first observed state, and its token's loss (and return) is reported like the others'."""
NOTHING_PENDING = ""
"""The ``request_id`` of the queryable's answer when no operator request is pending."""
_HELD = frozenset({"holding", "halted", "paused", "failed"})
"""Runner states in which the robot is held for a reason a person should see in the health."""


def _runner_fields() -> list[tuple[str, object, object]]:
    """RunnerConfig's fields (its ``robot`` is the service's own), so they are written in one place."""
    fields = []
    for f in msgspec.structs.fields(RunnerConfig):
        if f.name == "robot":
            continue
        default = (
            f.default
            if f.default is not msgspec.NODEFAULT
            else msgspec.field(default_factory=f.default_factory)
        )
        fields.append((f.name, f.type, default))
    return fields


_ExecutionFields = msgspec.defstruct(
    "_ExecutionFields", _runner_fields(), bases=(ServiceConfig,), kw_only=True, forbid_unknown_fields=True
)


class ExecutorConfig(_ExecutionFields, kw_only=True, forbid_unknown_fields=True):
    """The runner's settings (mode, join rate, timeouts, tolerances; see ``RunnerConfig``), flat beside
    the common service fields so ``--set mode=open_loop`` works, and the robot model whose kinematics
    give the commanded end-effector poses."""

    model: str = "openarm"

    def __post_init__(self) -> None:
        self.runner()  # the runner's own checks, so a bad value is a config error naming the field

    def runner(self) -> RunnerConfig:
        """The :class:`RunnerConfig` these settings make, for this service's robot."""
        return RunnerConfig(**{name: getattr(self, name) for name in RunnerConfig.__struct_fields__})


class _Peer(NamedTuple):
    """A liveliness change of a watched peer, queued like a message so the runner sees it in order."""

    service: str
    alive: bool


class _Newest:
    """The newest observed state, taken by the worker when it gets to it: an executor that falls behind
    a free-running twin handles the world as it is now, not a backlog of old samples (its lease is
    counted from what it handles). A lockstep twin sends the next tick only after this one's ack, so
    there every tick is handled."""

    def __init__(self, inbox: queue.SimpleQueue) -> None:
        self._inbox = inbox
        self._lock = threading.Lock()
        self._state: ObservedState | None = None

    def put(self, msg: ObservedState) -> None:
        with self._lock:
            waiting, self._state = self._state is not None, msg
        if not waiting:
            self._inbox.put(self)

    def take(self) -> ObservedState:
        with self._lock:
            state, self._state = self._state, None
        return state


class ExecutorService(Service[ExecutorConfig]):
    """Runs plans in sim time; degraded while the robot is held for a fail-safe, a halt, an operator,
    a failure, or after a message whose handling failed."""

    name = "executor"
    Config = ExecutorConfig

    def __init__(self, config: ExecutorConfig, bus: Bus) -> None:
        super().__init__(config, bus)
        self._inbox: queue.SimpleQueue[msgspec.Struct | _Peer | _Newest] = queue.SimpleQueue()
        self._observed = _Newest(self._inbox)
        self._last_tick = -1
        self._failure = ""

    def setup(self) -> None:
        cfg = self.config
        self.runner = Runner(cfg.runner(), Kinematics(load_robot(cfg.model)))
        self._status: RunnerStatus = self.runner.status
        pubs = [self.bus.publisher(t) for t in OUTPUTS]
        self._publishers: dict[type, Publisher] = {p.topic.type: p for p in pubs}
        self._acks = self.bus.publisher(tick_ack_topic(self.name))
        for service in GATING:
            self._inbox.put(_Peer(service, False))
        self.bus.watch_alive(self._on_token, robot=cfg.robot)
        for topic in INPUTS:
            self.bus.subscribe(topic, self._observed.put if topic is OBSERVED else self._inbox.put)
        self.bus.serve(OPERATOR_REQUEST.key(cfg.robot), self._pending_request)
        log.info("mode %s, watching the liveliness of %s", cfg.mode, ", ".join(WATCHED))

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                item = self._inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            self._process(item)

    def condition(self) -> tuple[State, str]:
        if self._failure:
            return "degraded", self._failure
        status = self._status
        if status.state in _HELD:
            return "degraded", status.why or status.state
        return "ready", ""

    def _on_token(self, _robot: str, service: str, alive: bool) -> None:
        if service in WATCHED:
            self._inbox.put(_Peer(service, alive))

    def _process(self, item: msgspec.Struct | _Peer | _Newest) -> None:
        if isinstance(item, _Newest):
            item = item.take()
        if isinstance(item, ObservedState) and item.header.stamp_ns == self._last_tick:
            self._ack(item.header.stamp_ns)  # re-sent by a waiting lockstep twin: handled once
            return
        try:
            if isinstance(item, _Peer):
                log.info("%s is %s", item.service, "alive" if item.alive else "not alive")
                out = self.runner.on_peer(item.service, item.alive)
            else:
                out = self.runner.handle(item)
            self._publish(out)
        except Exception as err:  # one bad message must not stop execution or the lockstep
            log.exception("handling %s failed", type(item).__name__)
            self._failure = f"handling a {type(item).__name__} failed: {err!r}"
        self._status = self.runner.status
        if isinstance(item, ObservedState):
            self._last_tick = item.header.stamp_ns
            self._ack(self._last_tick)

    def _ack(self, stamp: int) -> None:
        self._acks.publish(TickAck(header=self._acks.header(stamp), service=self.name, stamp_ns=stamp))

    def _publish(self, out: list[msgspec.Struct]) -> None:
        for msg in out:
            pub = self._publishers[type(msg)]
            pub.publish(msgspec.structs.replace(msg, header=pub.header(msg.header.stamp_ns)))
            _log_output(msg)

    def _pending_request(self) -> OperatorRequest:
        """The pending operator request, or one with an empty id saying where the executor is."""
        status = self._status
        if status.operator_request is not None:
            return status.operator_request
        return OperatorRequest(
            header=Header(robot=self.config.robot, seq=0, stamp_ns=0),
            request_id=NOTHING_PENDING,
            what_failed="",
            plan_id=status.plan_id,
            action_id=status.action_id,
            step_id=status.step_id,
        )


def _log_output(msg: msgspec.Struct) -> None:
    """Plan events, failed steps and operator requests are what a person reading the log looks for."""
    match msg:
        case PlanEvent(event=event, plan_id=plan_id, revision=revision, reason=reason):
            log.info("plan %s (revision %d) %s%s", plan_id, revision, event, f": {reason}" if reason else "")
        case StepEvent(event="failed", step_id=step_id, reason=reason):
            log.warning("step %s failed: %s", step_id, reason)
        case OperatorRequest(request_id=request_id, what_failed=what):
            log.warning("operator request %s: %s", request_id, what)
        case PlanUpdateResult(status="refused", request_id=request_id, reason=reason):
            log.info("update for %s refused: %s", request_id, reason)
        case PlanRequest(request_id=request_id):
            log.info("asked the planner for a new plan (%s)", request_id)
