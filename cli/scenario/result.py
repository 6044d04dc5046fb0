"""What one episode of a scenario gave: the Structs ``rtamp run --json`` prints and a campaign keeps.

Times: ``*_sim_s`` are sim seconds (the twin's clock), ``*_wall_s`` wall
seconds as the runner saw the messages arrive. ``sim_s`` fields that place an
event in the episode count from the plan's acceptance.
"""

from __future__ import annotations

import msgspec

__all__ = [
    "Fired",
    "Judgement",
    "Latency",
    "PlanEnd",
    "Reaction",
    "Reactions",
    "RunResult",
]


class Judgement(msgspec.Struct, frozen=True):
    """One success criterion, the value measured, and whether it held."""

    criterion: str
    value: float | None
    ok: bool


class Fired(msgspec.Struct, frozen=True):
    """One perturbation: when it fired (None: never) and the twin's answer."""

    name: str
    kind: str
    why: str = ""
    sim_s: float | None = None
    status: str = "not fired"
    reason: str = ""


class Reaction(msgspec.Struct, frozen=True):
    """One reaction request of the reactivity service and what became of it."""

    request_id: str
    policy: str
    rts: list[str]
    step_id: str
    sim_s: float
    attempt: int = 0
    result: str = ""
    """``applied`` / ``refused`` (the executor's update result), ``not_applicable`` (the planner)."""


class Reactions(msgspec.Struct, frozen=True):
    """Monitors triggered (by RT; an explicit RT's timeout counts), policies requested (by name),
    escalations (escalated, exhausted, timed out), requests merged into a pending one, and every
    request."""

    triggered: dict[str, int] = {}
    policies: dict[str, int] = {}
    escalations: list[str] = []
    merged: int = 0
    requests: list[Reaction] = []


class Latency(msgspec.Struct, frozen=True):
    """The first trigger after a perturbation's effect, timed three ways; None where it did not happen.

    ``detection``: the monitor's own latency, from the first observed sample that violated its
    assumption (the start of its debounce run) to the trigger. ``injection``: from the effect to that
    trigger, which adds what the deviation took to grow past the tolerance (a coaster sliding for
    0.3 s) and to come under a monitor at all (an offset that an activation or a tighter tolerance
    only covers later). ``reaction``: from the trigger to the updated plan executing (an update
    applied, the next step, or the hold of a halt).
    """

    perturbation: str
    rt: str = ""
    policy: str = ""
    detection_sim_s: float | None = None
    detection_wall_s: float | None = None
    reaction_sim_s: float | None = None
    reaction_wall_s: float | None = None
    reacted_by: str = ""
    injection_sim_s: float | None = None
    injection_wall_s: float | None = None


class PlanEnd(msgspec.Struct, frozen=True):
    """How the plan ended: ``finished``, ``aborted``, ``failed``, ``refused``, ``no plan`` or
    ``timeout``; the last plan id and revision the executor ran."""

    end: str = ""
    reason: str = ""
    plan_id: str = ""
    revision: int = 0
    sim_s: float | None = None


class RunResult(msgspec.Struct, frozen=True, kw_only=True):
    """One episode of a scenario."""

    scenario: str
    file: str
    mode: str
    seed: int
    success: bool
    outcome: dict[str, float]
    criteria: list[Judgement]
    plan: PlanEnd
    reactions: Reactions
    latency: list[Latency]
    perturbations: list[Fired]
    expected: dict[str, list[str]]
    """``missing_rts`` / ``missing_policies``: what ``expect`` named that did not happen."""
    errors: list[str]
    sim_s: float
    wall_s: float
    log: str = ""
    plots: list[str] = []
