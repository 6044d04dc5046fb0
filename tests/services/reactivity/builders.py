"""Real messages for the reactivity tests: a pouring scene, and the ways it goes wrong.

The right hand is at (0.3, 0, 0.1) holding ``container`` 5 cm above
it; ``target`` stands on the table at (0.45, 0.1, 0). Sim time advances 10 ms a
sample (100 Hz).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import msgspec

from common.messages import (
    ExpectedState,
    Fact,
    Header,
    InHand,
    MonitorCommand,
    ObservedState,
    PlanUpdateResult,
    PolicyResult,
    Pose,
    ReactionRequest,
    StepEvent,
    Vec3,
)
from common.messages.reactivity import ReactionEvent
from services.reactivity.engine import Engine, EngineConfig
from services.reactivity.library import BUILTIN_DIR, load_library

MS = 1_000_000
PERIOD_NS = 10 * MS
HAND = Vec3(0.3, 0.0, 0.1)
GRASP = Vec3(0.0, 0.0, 0.05)
TARGET = Vec3(0.45, 0.1, 0.0)


def header(t_ns: int = 0) -> Header:
    return Header(robot="sim", seq=0, stamp_ns=t_ns)


def at(p: Vec3, dx: float = 0.0, dy: float = 0.0) -> Pose:
    return Pose(position=Vec3(p.x + dx, p.y + dy, p.z))


def expected(
    action: str = "pour",
    args: dict[str, str] | None = None,
    *,
    bound: bool = True,
    step: str = "s1",
    plan: str = "p1",
    revision: int = 0,
    facts: Iterable[Fact] = (),
    commanded_ee: dict[str, Pose] | None = None,
) -> ExpectedState:
    """What the plan expects during ``action``: the container in the right hand (if ``bound``)."""
    held = {"container": InHand("right", Pose(position=GRASP))} if bound else {}
    objects = {"target": at(TARGET)}
    if not bound:
        objects["container"] = at(Vec3(HAND.x + GRASP.x, HAND.y + GRASP.y, HAND.z + GRASP.z))
    return ExpectedState(
        header=header(),
        plan_id=plan,
        revision=revision,
        action_id=f"{plan}-a1",
        action_name=action,
        action_args=args if args is not None else {"target": "target"},
        step_id=step,
        objects=objects,
        in_hand=held,
        facts=[*([Fact("bound", ("container", "right"))] if bound else []), *facts],
        commanded_ee=commanded_ee or {},
    )


def observed(
    t_ns: int,
    *,
    container_dx: float = 0.0,
    target_dx: float = 0.0,
    estop: bool = False,
    hand: Vec3 = HAND,
) -> ObservedState:
    """The scene at ``t_ns``: the container offset in the hand by ``container_dx`` (m, along x)."""
    container = Vec3(hand.x + GRASP.x + container_dx, hand.y + GRASP.y, hand.z + GRASP.z)
    return ObservedState(
        header=header(t_ns),
        objects={"container": Pose(position=container), "target": at(TARGET, dx=target_dx)},
        end_effectors={"right": Pose(position=hand)},
        estop=estop,
    )


def step_event(step: str, event: str = "finished", plan: str = "p1", t_ns: int = 0) -> StepEvent:
    return StepEvent(
        header=header(t_ns), plan_id=plan, revision=0, action_id=f"{plan}-a1", step_id=step, event=event
    )


def monitor_command(
    command: str, rt: str, step: str, bindings: dict[str, str], t_ns: int = 0
) -> MonitorCommand:
    return MonitorCommand(
        header=header(t_ns),
        command=command,
        rt=rt,
        plan_id="p1",
        action_id="p1-a1",
        step_id=step,
        bindings=bindings,
    )


def not_applicable(req: ReactionRequest, reason: str = "no solution") -> PolicyResult:
    return PolicyResult(
        header=header(), request_id=req.request_id, policy=req.policy, status="not_applicable", reason=reason
    )


def applied(req: ReactionRequest, revision: int = 1) -> PlanUpdateResult:
    return PlanUpdateResult(
        header=header(), request_id=req.request_id, plan_id=req.plan_id, revision=revision, status="applied"
    )


def engine(*dirs: Path, builtin: bool = True, window_s: float = 0.01) -> Engine:
    library = load_library(([BUILTIN_DIR] if builtin else []) + list(dirs))
    assert not library.errors, library.errors
    return Engine(library, EngineConfig(selection_window_s=window_s))


def run(eng: Engine, samples: Iterable[ObservedState]) -> list[msgspec.Struct]:
    return [out for obs in samples for out in eng.handle(obs)]


def requests(out: Iterable[msgspec.Struct]) -> list[ReactionRequest]:
    return [m for m in out if isinstance(m, ReactionRequest)]


def events(out: Iterable[msgspec.Struct], kind: str | None = None) -> list[ReactionEvent]:
    return [m for m in out if isinstance(m, ReactionEvent) and kind in (None, m.kind)]


def samples(start_ns: int, count: int, **deviation: float) -> list[ObservedState]:
    return [observed(start_ns + i * PERIOD_NS, **deviation) for i in range(count)]


SYMBOLIC_RT = """
description: The container stands upright (a test RT from the user's own directory).
activation: "expected: bound(?object, ?hand)"
monitoring:
  function: fact
  state: "observed: not tilted(?object)"
reaction:
  trigger: [symb.replan, teleop.error]
"""


def write_rt(directory: Path, name: str, text: str) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.yaml"
    path.write_text(text)
    return path
