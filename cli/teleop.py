"""``rtamp teleop resume|skip|abort``: answer the operator request the executor is waiting on.

The pending request is found by asking the executor (a query on
``executor/operator_request``); the answer goes out on ``operator/answer``, and
the command waits until the executor has acted on it (the request is no longer
pending), then prints what it did: its plan and step events meanwhile and its
health.

Exit status: 0 when the executor acted on the answer; 1 when nothing is
pending, or ``--request`` names another request than the pending one; 3 when
no executor answers, or it did not act within ``--timeout``.
"""

from __future__ import annotations

import contextlib
import getpass
import threading
import time
from typing import Annotated, Literal

import typer

from cli.access import OPERATOR
from cli.console import NO_STACK, fail
from cli.options import DEFAULT_ROUTER, Robot, Router, join
from common.bus import Bus
from common.messages import Health, OperatorAnswer, OperatorRequest, PlanEvent, StepEvent
from common.topics import OPERATOR_ANSWER, OPERATOR_REQUEST, PLAN_EVENT, STEP_EVENT, health_topic

__all__ = ["register"]

NOTHING_PENDING = 1
_POLL_S = 0.1
_SETTLE_S = 0.3
"""After the request clears, how long events of the executor's reaction to it are still collected."""

Decision = Literal["resume", "skip", "abort"]

teleop_app = typer.Typer(
    help="Answer the executor's operator request (after teleop.error or an unanswered replan).",
    no_args_is_help=True,
)

RequestId = Annotated[
    str, typer.Option("--request", help="answer only if this request is the pending one (default: it is)")
]
Operator = Annotated[
    str, typer.Option("--operator", help="who answers, recorded with the answer (default: the login name)")
]
Timeout = Annotated[float, typer.Option(help="seconds to wait for the executor to answer and to act")]


def _pending(bus: Bus, robot: str, timeout: float) -> OperatorRequest | None:
    """The executor's answer to the query: its pending request (empty ``request_id``: none), or None."""
    replies = bus.query(OPERATOR_REQUEST.key(robot), timeout=timeout)
    return next((msg for _, msg in replies if isinstance(msg, OperatorRequest)), None)


def _where(msg: OperatorRequest) -> str:
    named = (("plan", msg.plan_id), ("action", msg.action_id), ("step", msg.step_id))
    return ", ".join(f"{name} {value}" for name, value in named if value) or "no plan"


def _find(bus: Bus, robot: str, router: str, request_id: str, timeout: float) -> OperatorRequest:
    """The pending request to answer, or exit with why there is none."""
    pending = _pending(bus, robot, min(timeout, 2.0))
    if pending is None:
        alive = "executor" in {service for _, service in bus.alive(robot)}
        why = "its token is alive but it did not answer" if alive else "none is alive"
        raise fail(f"no executor answers for robot {robot!r} on {router} ({why})", NO_STACK)
    if not pending.request_id:
        raise fail(f"nothing is pending: the executor asks no operator ({_where(pending)})", NOTHING_PENDING)
    if request_id and request_id != pending.request_id:
        raise fail(
            f"request {request_id!r} is not pending; the pending one is {pending.request_id!r}: "
            f"{pending.what_failed}",
            NOTHING_PENDING,
        )
    return pending


class _Events:
    """Plan and step events the executor publishes while the command waits."""

    def __init__(self, bus: Bus) -> None:
        self._lock = threading.Lock()
        self._seen: list[PlanEvent | StepEvent] = []
        bus.subscribe(PLAN_EVENT, self._add)
        bus.subscribe(STEP_EVENT, self._add)

    def _add(self, msg: PlanEvent | StepEvent) -> None:
        with self._lock:
            self._seen.append(msg)

    def taken(self) -> list[PlanEvent | StepEvent]:
        with self._lock:
            return list(self._seen)


def _describe(event: PlanEvent | StepEvent) -> str:
    reason = f": {event.reason}" if event.reason else ""
    if isinstance(event, PlanEvent):
        return f"plan {event.plan_id} (revision {event.revision}) {event.event}{reason}"
    return f"step {event.step_id} of action {event.action_id} {event.event}{reason}"


def _acted(bus: Bus, robot: str, request_id: str, timeout: float) -> OperatorRequest | None:
    """Wait until the executor no longer has ``request_id`` pending (it acted on the answer); its reply
    then (where it is, or the next request), or None if it still has it after ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pending = _pending(bus, robot, 1.0)
        if pending is not None and pending.request_id != request_id:
            return pending
        time.sleep(_POLL_S)
    return None


def _health(bus: Bus, robot: str) -> str:
    replies = bus.query(health_topic("executor").key(robot), timeout=1.0)
    health = next((msg for _, msg in replies if isinstance(msg, Health)), None)
    if health is None:
        return "no health answer"
    return f"{health.state}: {health.reason}" if health.reason else health.state


def _login() -> str:
    with contextlib.suppress(OSError, KeyError):
        return getpass.getuser()
    return ""


def _answer(
    decision: Decision, router: str, robot: str, request_id: str, operator: str, timeout: float
) -> None:
    operator = operator or _login()
    with join(router, robot, OPERATOR) as bus:
        pending = _find(bus, robot, router, request_id, timeout)
        tried = f"; tried {', '.join(pending.tried)}" if pending.tried else ""
        print(f"pending {pending.request_id}: {pending.what_failed} ({_where(pending)}{tried})")
        events = _Events(bus)
        answers = bus.publisher(OPERATOR_ANSWER)
        answers.publish(
            OperatorAnswer(answers.header(pending.header.stamp_ns), pending.request_id, decision, operator)
        )
        print(f"answered {decision} as {operator or 'an anonymous operator'}")
        after = _acted(bus, robot, pending.request_id, timeout)
        if after is None:
            raise fail(f"the executor did not act on the answer within {timeout:g} s", NO_STACK)
        time.sleep(_SETTLE_S)
        for event in events.taken():
            print(_describe(event))
        if after.request_id:
            print(f"the executor asks again: {after.request_id}: {after.what_failed}")
        print(f"executor: {_health(bus, robot)} ({_where(after)})")


@teleop_app.command("resume")
def resume(
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
    request: RequestId = "",
    operator: Operator = "",
    timeout: Timeout = 10.0,
) -> None:
    """Continue the paused step from where the arms are held."""
    _answer("resume", router, robot, request, operator, timeout)


@teleop_app.command("skip")
def skip(
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
    request: RequestId = "",
    operator: Operator = "",
    timeout: Timeout = 10.0,
) -> None:
    """Drop the rest of the current action; the next action joins from where the arms are."""
    _answer("skip", router, robot, request, operator, timeout)


@teleop_app.command("abort")
def abort(
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
    request: RequestId = "",
    operator: Operator = "",
    timeout: Timeout = 10.0,
) -> None:
    """Abort the plan; the arms hold where they are."""
    _answer("abort", router, robot, request, operator, timeout)


def register(app: typer.Typer) -> None:
    app.add_typer(teleop_app, name="teleop")
