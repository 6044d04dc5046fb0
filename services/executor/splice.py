"""Splicing a plan update into the plan as it runs: which plan results, and where execution stands in it.

The plan is :func:`common.plans.spliced`, the rule the planner applies too, so
both hold the same plan afterwards: the actions before ``from_action`` are
kept, then the update's actions, which run from their first step. An update
comes for the step its request was made at (``from_step``): when that is still
the running step, execution goes on at the update's first step, and that first
step *is* the running step's new version when it has its id (``geom.adapt`` and
``geom.replan`` hold the current action from ``from_step`` on); otherwise the
running step gives way to it (``symb.replan`` brings new actions). When the executor has moved on
since the request (possible only while the arms were not held: ``geom.adapt``),
the running step carries on as its version in the update, matched by id; an
update holding neither is refused: the executor has gone past its steps.
"""

from __future__ import annotations

from typing import NamedTuple

from common.messages import Plan, PlanUpdate
from common.plans import spliced
from services.executor.errors import UpdateRefused

__all__ = ["Spliced", "splice"]


class Spliced(NamedTuple):
    """The plan after the update and the step execution goes on at; ``continues`` when that step is the
    running step's new version (same id), otherwise it replaces the running step."""

    plan: Plan
    action_index: int
    step_index: int
    continues: bool


def splice(plan: Plan, update: PlanUpdate, action_index: int, step_id: str) -> Spliced:
    """``plan`` with ``update`` spliced in while step ``step_id`` of action ``action_index`` runs.

    Raises :class:`UpdateRefused` naming what does not match.
    """
    if update.plan_id != plan.plan_id:
        raise UpdateRefused(f"the update is for plan {update.plan_id!r}; the executor runs {plan.plan_id!r}")
    if update.base_revision != plan.revision:
        raise UpdateRefused(
            f"stale: computed against revision {update.base_revision} of {plan.plan_id!r}, "
            f"which runs revision {plan.revision}"
        )
    if update.revision <= plan.revision:
        raise UpdateRefused(f"revision {update.revision} is not after the running revision {plan.revision}")
    ids = [a.id for a in plan.actions]
    if update.from_action not in ids:
        raise UpdateRefused(f"from_action: no action {update.from_action!r}; actions: {', '.join(ids)}")
    keep = ids.index(update.from_action)
    steps = [s.id for s in plan.actions[keep].steps]
    if update.from_step not in steps:
        raise UpdateRefused(
            f"from_step: action {update.from_action!r} has no step {update.from_step!r}; "
            f"steps: {', '.join(steps)}"
        )
    after = spliced(plan, update)
    if action_index < keep:
        return Spliced(after, action_index, _index_of(after, action_index, step_id), True)
    running = plan.actions[action_index].id
    if (running, step_id) == (update.from_action, update.from_step):
        return Spliced(after, keep, 0, update.actions[0].steps[0].id == step_id)
    for offset, action in enumerate(update.actions):
        for index, step in enumerate(action.steps):
            if step.id == step_id:
                return Spliced(after, keep + offset, index, True)
    raise UpdateRefused(
        f"the executor is past it: it runs step {step_id!r} of {running!r}, which the update "
        f"(from {update.from_action}/{update.from_step}) neither starts from nor holds"
    )


def _index_of(plan: Plan, action_index: int, step_id: str) -> int:
    return [s.id for s in plan.actions[action_index].steps].index(step_id)
