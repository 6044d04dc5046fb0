"""Where an update leaves the plan and the step that runs, and which updates do not apply (with why)."""

from __future__ import annotations

import re

import msgspec
import pytest

from common.messages import Action, Plan, PlanUpdate
from services.executor.errors import UpdateRefused
from services.executor.splice import splice
from tests.services.planner.conftest import H


def update(plan: Plan, at: str, actions: list[Action], **fields) -> PlanUpdate:
    """An update of ``plan`` from step ``at`` (of the action its id starts with), ``fields`` changed."""
    from_action, from_step = at.split(".")[0], at
    given = {
        "header": H, "request_id": "rx", "policy": "geom.adapt", "plan_id": plan.plan_id,
        "base_revision": plan.revision, "revision": plan.revision + 1,
        "from_action": from_action, "from_step": from_step, "actions": actions,
    } | fields  # fmt: skip
    return PlanUpdate(**given)


def place_from(plan: Plan, step: int, prefix: str = "") -> Action:
    """The place action from its ``step``-th step on (ids prefixed with ``prefix``)."""
    place = plan.actions[1]
    steps = [msgspec.structs.replace(s, id=prefix + s.id) for s in place.steps[step:]]
    return msgspec.structs.replace(place, id=prefix + place.id, steps=steps)


def test_an_update_at_the_running_step_goes_on_as_its_new_version(plan_for):
    plan = plan_for("coaster")
    new = place_from(plan, 0)
    result = splice(plan, update(plan, "a1.carry", [new]), 1, "a1.carry")
    assert (result.action_index, result.step_index, result.continues) == (1, 0, True)
    assert result.plan.revision == 1 and result.plan.actions == [plan.actions[0], new]


def test_an_update_that_arrives_after_the_executor_moved_on_continues_the_step_now_running(plan_for):
    plan = plan_for("coaster")
    result = splice(plan, update(plan, "a1.carry", [place_from(plan, 0)]), 1, "a1.lower")
    assert (result.action_index, result.step_index, result.continues) == (1, 1, True)


def test_new_actions_take_over_from_their_first_step(plan_for):
    plan = plan_for("coaster")
    new = place_from(plan, 0, prefix="r1.")
    result = splice(plan, update(plan, "a1.carry", [new], policy="symb.replan"), 1, "a1.carry")
    assert (result.action_index, result.step_index, result.continues) == (1, 0, False)
    assert [a.id for a in result.plan.actions] == ["a0", "r1.a1"]


def test_an_update_of_later_actions_leaves_the_running_step_alone(plan_for):
    plan = plan_for("coaster")
    result = splice(plan, update(plan, "a1.carry", [place_from(plan, 0)]), 0, "a0.lift")
    assert (result.action_index, result.step_index, result.continues) == (0, 3, True)


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"plan_id": "plan-pour"}, "the update is for plan 'plan-pour'; the executor runs 'plan-coaster'"),
        ({"base_revision": 3, "revision": 4}, "stale: computed against revision 3"),
        ({"revision": 0}, "revision 0 is not after the running revision 0"),
        ({"from_action": "a7"}, "from_action: no action 'a7'; actions: a0, a1"),
        ({"from_step": "a1.fly"}, "from_step: action 'a1' has no step 'a1.fly'; steps: a1.carry, a1.lower"),
    ],
)
def test_an_update_that_does_not_apply_is_refused_saying_why(plan_for, fields, reason):
    plan = plan_for("coaster")
    bad = update(plan, "a1.carry", [place_from(plan, 0)], **fields)
    with pytest.raises(UpdateRefused, match=re.escape(reason)):
        splice(plan, bad, 1, "a1.carry")


def test_an_update_for_steps_the_executor_has_gone_past_is_refused(plan_for):
    plan = plan_for("coaster")
    carry_and_lower = place_from(plan, 0)
    short = msgspec.structs.replace(carry_and_lower, steps=carry_and_lower.steps[:2])
    with pytest.raises(UpdateRefused, match=re.escape("past it: it runs step 'a1.retreat' of 'a1'")):
        splice(plan, update(plan, "a1.carry", [short]), 1, "a1.retreat")
