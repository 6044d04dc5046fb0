"""When each perturbation fires, from sim time and the executor's step events; no bus.

Fed the episode's traffic in arrival order (:meth:`Scheduler.handle`), it
returns the perturbations due now. Time is sim time: the stamp of the latest
observed state. ``at_s`` counts from the executor's ``PlanEvent`` "accepted"
(the plan starts on the next control period; in a scenario's lockstep stack
planning takes no sim time, since the twin clocks the planner too). A step event is matched with
the plan it belongs to, so ``after: {action: pick, step: close}`` finds the
step of kind or name ``close`` in an action named ``pick``, in any revision;
``delay_s`` then counts from that event's stamp.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import msgspec

from cli.scenario.schema import Perturbation, StepMatch
from common.messages import Action, ObservedState, Plan, PlanEvent, PlanUpdate, Step, StepEvent

__all__ = ["Due", "Scheduler"]


class Due(NamedTuple):
    """A perturbation to fire now: its index in the scenario, itself, and why now."""

    index: int
    perturbation: Perturbation
    why: str


def _matches(match: StepMatch, action: Action | None, step: Step | None, event: StepEvent) -> bool:
    if event.event != match.event:
        return False
    step_name = event.step_id.rpartition(".")[2]
    kinds = {event.step_id, step_name, *([step.kind] if step is not None else [])}
    if match.step not in kinds:
        return False
    return not match.action or match.action in {event.action_id, *([action.name] if action else [])}


class Scheduler:
    """Which perturbations are due; see the module docstring."""

    def __init__(self, perturbations: Sequence[Perturbation]) -> None:
        self.perturbations = list(perturbations)
        self._fired: set[int] = set()
        self._armed: dict[int, tuple[int, str]] = {}
        """Index -> (sim ns at which it fires, why), for the ones whose event came."""
        self._seen: dict[int, int] = {}
        """Index -> how many matching step events so far."""
        self._actions: dict[str, Action] = {}
        self._now_ns = 0
        self._origin_ns: int | None = None

    @property
    def pending(self) -> list[int]:
        """Indices of the perturbations not fired yet."""
        return [i for i in range(len(self.perturbations)) if i not in self._fired]

    def before_plan(self) -> list[Due]:
        """The ``before_plan`` perturbations, marked fired."""
        due = [
            Due(i, p, "before the plan")
            for i, p in enumerate(self.perturbations)
            if p.when.before_plan and i not in self._fired
        ]
        self._fired.update(d.index for d in due)
        return due

    def handle(self, msg: msgspec.Struct) -> list[Due]:
        """Take one message of the episode's traffic; the perturbations due now."""
        match msg:
            case Plan():
                self._actions.update((a.id, a) for a in msg.actions)
            case PlanUpdate():
                self._actions.update((a.id, a) for a in msg.actions)
            case PlanEvent(event="accepted") if self._origin_ns is None:
                self._origin_ns = msg.header.stamp_ns
                self._arm_timed()
            case StepEvent():
                self._on_step(msg)
            case ObservedState():
                self._now_ns = max(self._now_ns, msg.header.stamp_ns)
        return self._due()

    def _arm_timed(self) -> None:
        for i, p in enumerate(self.perturbations):
            if p.when.at_s is not None:
                self._armed[i] = (
                    self._origin_ns + round(p.when.at_s * 1e9),
                    f"{p.when.at_s:g} s into the plan",
                )

    def _on_step(self, event: StepEvent) -> None:
        action = self._actions.get(event.action_id)
        step = next((s for s in action.steps if s.id == event.step_id), None) if action else None
        for i, p in enumerate(self.perturbations):
            after = p.when.after
            if after is None or i in self._armed or i in self._fired:
                continue
            if not _matches(after, action, step, event):
                continue
            self._seen[i] = self._seen.get(i, 0) + 1
            if self._seen[i] == after.occurrence:
                at = event.header.stamp_ns + round(p.when.delay_s * 1e9)
                delay = f" + {p.when.delay_s:g} s" if p.when.delay_s else ""
                self._armed[i] = (at, f"step {event.step_id} {event.event}{delay}")
                self._now_ns = max(self._now_ns, event.header.stamp_ns)

    def _due(self) -> list[Due]:
        due = [
            Due(i, self.perturbations[i], why)
            for i, (at_ns, why) in sorted(self._armed.items())
            if i not in self._fired and at_ns <= self._now_ns
        ]
        self._fired.update(d.index for d in due)
        return due
