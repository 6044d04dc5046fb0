"""What a plan is after an update: the one rule the planner and the executor both apply."""

from __future__ import annotations

import msgspec

from common.messages import Plan, PlanUpdate

__all__ = ["spliced"]


def spliced(plan: Plan, update: PlanUpdate) -> Plan:
    """``plan`` as ``update`` leaves it: its actions before ``from_action``, then the update's actions,
    at the update's revision. ``update.from_action`` must be one of ``plan``'s actions."""
    keep = [a.id for a in plan.actions].index(update.from_action)
    actions = [*plan.actions[:keep], *update.actions]
    return msgspec.structs.replace(plan, revision=update.revision, actions=actions)
