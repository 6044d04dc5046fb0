"""The expected state: what the running step assumes, as the reactivity service compares it.

Everything but the header, the commanded end-effector poses and ``holding`` is
fixed for a step, so it is built once per step (:func:`for_step`) and stamped
each control period (:func:`stamped`): a tick costs one struct copy.
"""

from __future__ import annotations

from collections.abc import Mapping

import msgspec

from common.messages import Action, ExpectedState, Header, InHand, Plan, Pose, Step

__all__ = ["after_action", "for_plan", "for_step", "hand_of", "idle", "stamped"]

_NO_HEADER = Header(robot="", seq=0, stamp_ns=0)


def idle(mode: str) -> ExpectedState:
    """No plan runs: nothing is expected (the end-effector poses are still the commanded ones)."""
    return ExpectedState(header=_NO_HEADER, mode=mode)


def for_plan(plan: Plan, mode: str) -> ExpectedState:
    """A plan is on, but no step runs (between actions awaiting a new plan, or after its end)."""
    return ExpectedState(header=_NO_HEADER, plan_id=plan.plan_id, revision=plan.revision, mode=mode)


def for_step(plan: Plan, action: Action, step: Step, holders: Mapping[str, str], mode: str) -> ExpectedState:
    """What ``step`` of ``action`` expects; each held object is in the hand that bound it so far.

    The hand of an object the plan never bound (it was held when the plan was
    made) is the one its expected ``bound`` fact names, else the step's arm.
    """
    return ExpectedState(
        header=_NO_HEADER,
        plan_id=plan.plan_id,
        revision=plan.revision,
        action_id=action.id,
        action_name=action.name,
        action_args=dict(action.args),
        step_id=step.id,
        step_kind=step.kind,
        objects=dict(step.expected_objects),
        in_hand={obj: InHand(hand_of(obj, step, holders), tf) for obj, tf in step.expected_in_hand.items()},
        facts=list(step.expected_facts),
        mode=mode,
    )


def after_action(last_step: ExpectedState) -> ExpectedState:
    """An action's last step finished and the next action waits (for the detector's verdict on this
    one): the action is still reported, with what its last step left expected, but no step runs, so the
    detector ends the action's last execution here and an RT reads the verdict on the action."""
    return msgspec.structs.replace(last_step, step_id="", step_kind="")


def stamped(
    template: ExpectedState, header: Header, commanded_ee: dict[str, Pose], holding: bool
) -> ExpectedState:
    return msgspec.structs.replace(template, header=header, commanded_ee=commanded_ee, holding=holding)


def hand_of(obj: str, step: Step, holders: Mapping[str, str]) -> str:
    """The hand ``step`` expects ``obj`` in: the one that bound it so far, else the one its expected
    ``bound`` fact names, else the step's arm."""
    if obj in holders:
        return holders[obj]
    for fact in step.expected_facts:
        if fact.predicate == "bound" and fact.value and len(fact.args) == 2 and fact.args[0] == obj:
            return fact.args[1]
    return step.arm
