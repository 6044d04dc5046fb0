"""The scenario file format as strict Structs: one episode of a paper experiment, as data.

A scenario names the scene and seed, the goal, the RT library, the executor
mode, what is done to the world and when (the twin's own injection messages,
fired at a sim time or on a step event), and how success is judged (on the
twin's physical outcome and on how the plan ended). The README's "Scenarios"
section documents the fields; ``rtamp scenario schema`` prints the JSON Schema.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from common.messages import InjectionKind, Vec3
from common.messages.reactivity import Policy

__all__ = [
    "Expect",
    "Mode",
    "Perturbation",
    "Plot",
    "Scenario",
    "StepMatch",
    "Success",
    "When",
]

Mode = Literal["open_loop", "between_steps", "reactive"]
MODES: tuple[str, ...] = Mode.__args__
Seconds = Annotated[float, msgspec.Meta(ge=0, le=3600)]
Range = tuple[float, float]


class StepMatch(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A step event to wait for: ``step`` is a step's kind (``close``), name or id (``a0.close``);
    ``action`` (optional) an action's name (``pick``) or id (``a0``); the ``occurrence``-th match."""

    step: Annotated[str, msgspec.Meta(min_length=1)]
    action: str = ""
    event: Literal["started", "finished"] = "finished"
    occurrence: Annotated[int, msgspec.Meta(ge=1)] = 1


class When(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """When a perturbation fires: exactly one of ``before_plan`` (after the episode's reset, before
    the plan is asked for, so the planner sees it), ``at_s`` (sim seconds after the executor accepted
    the plan) or ``after`` (a step event), plus ``delay_s`` of sim time."""

    before_plan: bool = False
    at_s: Seconds | None = None
    after: StepMatch | None = None
    delay_s: Seconds = 0.0

    def __post_init__(self) -> None:
        chosen = [self.before_plan, self.at_s is not None, self.after is not None]
        if sum(chosen) != 1:
            raise ValueError("give exactly one of before_plan, at_s or after")
        if self.before_plan and self.delay_s:
            raise ValueError("delay_s cannot delay a before_plan perturbation (nothing runs yet)")


class Perturbation(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One thing done to the world: ``what`` is a twin injection (``type: MoveObject`` and its
    fields), ``when`` when it fires. ``vary`` maps a numeric field (``what.force_n``,
    ``what.offset.position.z``, ``when.delay_s``) to the ``[low, high]`` range a campaign draws it
    from; a single run uses the values as written."""

    what: InjectionKind
    when: When
    name: str = ""
    vary: dict[str, Range] = {}

    def label(self, index: int) -> str:
        """How results name the scenario's ``index``-th perturbation: its ``name``, else index and kind."""
        return self.name or f"{index}:{type(self.what).__name__}"


class Success(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """All must hold: each ``outcome`` criterion on the twin's final Outcome (``fraction >= 0.9``,
    ``plug_disconnected``, ``not bottle_on_coaster``; ``success`` is the scene's own criterion), and
    the plan's end as the executor reported it (``any`` accepts every end)."""

    outcome: list[str] = msgspec.field(default_factory=lambda: ["success"])
    plan: Literal["finished", "aborted", "failed", "any"] = "finished"


class Expect(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """What the reactions should show in ``reactive`` mode: the RTs that trigger and the policies
    requested. Reported beside success (a check of the reactive path), not part of it."""

    rts: list[str] = []
    policies: list[Policy] = []


class Plot(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Which object's trajectory the plot draws, and the point of it (object frame, m), e.g. a
    bottle's bottom centre or a container's rim; default: the first object the goal names."""

    object: str = ""
    point: Vec3 = Vec3()


class Scenario(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One scenario file. ``goal`` facts are strings (``on(bottle, coaster)``; default: the scene's
    goal); ``library`` lists RT directories (relative to the file; ``shipped`` is the shipped
    library, the default); ``operator`` is what the run answers when the executor asks an operator
    (``none``: it waits); ``timeout_s`` is sim seconds from the plan's acceptance; ``settle_s`` the
    sim seconds after the plan's end before the outcome is measured."""

    name: Annotated[str, msgspec.Meta(min_length=1)]
    description: str = ""
    scene: str
    seed: Annotated[int, msgspec.Meta(ge=0)] = 0
    goal: list[str] = []
    library: list[str] = msgspec.field(default_factory=lambda: ["shipped"])
    mode: Mode = "reactive"
    perturbations: list[Perturbation] = []
    success: Success = Success()
    expect: Expect = Expect()
    operator: Literal["none", "resume", "skip", "abort"] = "none"
    timeout_s: Annotated[float, msgspec.Meta(gt=0, le=3600)] = 60.0
    settle_s: Seconds = 0.5
    plot: Plot = Plot()
