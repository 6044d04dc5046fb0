"""``rtamp plan``: ask the running planner for a plan to a goal, and show it.

Exit status: 0 with a plan, 1 when the planner answers with a failure, 2 for a
goal that is not a fact (usage), 3 when no answer comes within ``--timeout``.
"""

from __future__ import annotations

import re
import sys
import threading
import time
import uuid
from typing import Annotated

import typer

from cli.access import OPERATOR
from cli.console import NO_STACK, Table, fail, out
from cli.options import DEFAULT_ROUTER, Robot, Router, join
from common import codec
from common.bus import Bus
from common.messages import Fact, Health, Plan, PlanFailure, PlanRequest, Step
from common.topics import PLAN, PLAN_FAILURE, PLAN_REQUEST, health_topic

__all__ = ["parse_fact", "register", "request_plan"]

READY_WAIT_S = 5.0
"""Longest wait for the planner to be ready before the request goes out (the twin's world comes every
second)."""

_FACT = re.compile(r"^\s*(?:(not)\s+)?([A-Za-z_][\w-]*)\s*(?:\(([^()]*)\))?\s*$")
_EXAMPLE = "write predicate(arg, ...), such as on(bottle, coaster) or 'not on(bottle, table)'"


def parse_fact(text: str) -> Fact:
    """``on(bottle, coaster)`` -> ``Fact("on", ("bottle", "coaster"))``; a leading ``not`` negates it."""
    match = _FACT.match(text)
    if match is None:
        raise typer.BadParameter(f"{text!r} is not a fact; {_EXAMPLE}", param_hint="GOAL")
    negated, predicate, inside = match.groups()
    args = tuple(a.strip() for a in inside.split(",")) if inside and inside.strip() else ()
    if not all(args):
        raise typer.BadParameter(f"{text!r} has an empty argument; {_EXAMPLE}", param_hint="GOAL")
    return Fact(predicate, args, value=negated is None)


def wait_planner_ready(bus: Bus, timeout: float) -> None:
    """Wait, up to ``timeout``, until the planner's health says ready: a stack that has just come up has
    a planner that has not heard the twin's world yet, and would refuse the request for that alone. A
    planner still not ready then is asked anyway: its answer says why it cannot plan."""
    deadline = time.monotonic() + timeout
    key = health_topic("planner").key(bus.robot)
    while time.monotonic() < deadline:
        if any(isinstance(h, Health) and h.state == "ready" for _, h in bus.query(key, timeout=0.5)):
            return
        time.sleep(0.1)


def request_plan(
    bus: Bus, goal: list[Fact], *, scene: str = "", timeout: float = 30.0
) -> Plan | PlanFailure | None:
    """Publish a :class:`PlanRequest` and wait for the answer with its ``request_id`` (None: none came)."""
    request_id = f"{bus.service}-{uuid.uuid4().hex[:12]}"
    answers: list[Plan | PlanFailure] = []
    answered = threading.Event()

    def on_answer(msg: Plan | PlanFailure) -> None:
        if msg.request_id == request_id and not answered.is_set():
            answers.append(msg)
            answered.set()

    bus.subscribe(PLAN, on_answer)
    bus.subscribe(PLAN_FAILURE, on_answer)
    requests = bus.publisher(PLAN_REQUEST)
    requests.publish(PlanRequest(header=requests.header(0), request_id=request_id, goal=goal, scene=scene))
    return answers[0] if answered.wait(timeout) else None


def _step_s(step: Step) -> float:
    """A step's duration in seconds: its own, or its trajectory's length."""
    if step.duration_ns:
        return step.duration_ns / 1e9
    if step.trajectory is not None and step.trajectory.points:
        return step.trajectory.points[-1].t_ns / 1e9
    return 0.0


def _table(plan: Plan) -> Table:
    """One row per step; the action's columns are filled on its first step only."""
    table = Table("action", "operator", "step", "kind", "arm", "duration (s)")
    for action in plan.actions:
        operator = f"{action.name}({', '.join(action.args.values())})"
        for i, step in enumerate(action.steps or [None]):
            first = (action.id, operator) if i == 0 else ("", "")
            if step is None:
                table.add_row(*first, "-", "-", "-", "-")
                continue
            table.add_row(*first, step.id, step.kind, step.arm or "-", f"{_step_s(step):.2f}")
    return table


def _show_plan(plan: Plan) -> None:
    steps = [s for a in plan.actions for s in a.steps]
    total = sum(_step_s(s) for s in steps)
    goal = ", ".join(map(str, plan.goal))
    out.print(
        f"{plan.plan_id} (revision {plan.revision}) for [{goal}]: "
        f"{len(plan.actions)} actions, {len(steps)} steps, {total:.2f} s"
    )
    if plan.actions:
        out.print(_table(plan))


def _show_failure(failure: PlanFailure) -> None:
    where = ", ".join(
        f"{name} {value}"
        for name, value in (("action", failure.failed_action), ("step", failure.failed_step))
        if value
    )
    print(f"no plan ({failure.layer} layer): {failure.reason}", file=sys.stderr)
    if where:
        print(f"failed at {where}", file=sys.stderr)


def plan(
    goal: Annotated[list[str], typer.Argument(help="goal facts, such as 'on(bottle, coaster)'")],
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
    scene: Annotated[str, typer.Option(help="refuse unless the twin runs this scene")] = "",
    timeout: Annotated[float, typer.Option(help="seconds to wait for the planner's answer")] = 30.0,
    as_json: Annotated[bool, typer.Option("--json", help="print the answer as JSON")] = False,
) -> None:
    """Ask the planner for a plan from the twin's observed state to GOAL, and print its actions and steps."""
    facts = [parse_fact(text) for text in goal]
    with join(router, robot, OPERATOR) as bus:
        wait_planner_ready(bus, min(timeout, READY_WAIT_S))
        answer = request_plan(bus, facts, scene=scene, timeout=timeout)
        alive = ("planner" in {service for _, service in bus.alive(robot)}) if answer is None else True
    if answer is None:
        hint = "" if alive else f"; no planner is alive for robot {robot!r} on {router}"
        raise fail(f"no answer from the planner within {timeout:g} s{hint}", NO_STACK)
    if as_json:
        sys.stdout.write(codec.encode_json(answer).decode() + "\n")
    elif isinstance(answer, Plan):
        _show_plan(answer)
    if isinstance(answer, PlanFailure):
        if not as_json:
            _show_failure(answer)
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command()(plan)
