"""The reaction policies: answers to a reaction request, as a :class:`~common.messages.PlanUpdate`.

Each policy continues a plan the planner published, from the observed state,
at the action and step the request names (the step that was running):

- ``geom.adapt`` corrects the hand's path for the rest of the plan by IK along
  it, no search (:mod:`.adapt`): an object that slipped in the moving hand is
  compensated (it follows its planned path), a free object that moved is
  followed (rotation included); where no correction is left the path blends
  back onto the plan.
- ``geom.replan`` grounds the rest of the current action, from the request's
  step on, and the actions after it again, from the observed joints and object
  poses: OMPL for the transits, the template's Cartesian lines for the rest.
  The steps before the request's step are done (the object grasped stays in
  the hand: the observed state must have it there); a target the template
  takes from where the hand is (the lift above the grasp) is taken from where
  it is observed. The symbolic plan stays.
- ``symb.replan`` plans the task again from the observed symbolic state
  (TaskPlanner), and grounds the new actions with the templates.

``from_action``/``from_step`` are the request's action and step in the base
revision: there the update takes over, and its ``actions`` (run from their
first step) replace the rest of the plan. ``geom.adapt`` and ``geom.replan``
keep the action ids, and their first action holds only the current action's
steps from ``from_step`` on; ``symb.replan``'s actions are new
(``r<revision>.a<i>``). A policy that cannot answer raises
:class:`NotApplicableError` with the reason. No zenoh here: the service wires it.
"""

from __future__ import annotations

from collections.abc import Callable

from common.messages import (
    PLANNER_POLICIES,
    Action,
    Header,
    ObservedState,
    Plan,
    PlanUpdate,
    ReactionRequest,
    WorldDescription,
)
from services.planner.adapt import adapted
from services.planner.errors import (
    GroundingError,
    NotApplicableError,
    PlannerError,
)
from services.planner.hybrid import HybridPlanner
from services.planner.reachability import at_home_facts
from services.planner.symbolic import free_facts
from services.planner.templates.actions import ground, objects_of

__all__ = ["NotApplicableError", "Policies"]


class Policies:
    """The three planner policies, on one :class:`HybridPlanner` (one thread at a time)."""

    def __init__(self, planner: HybridPlanner) -> None:
        self.planner = planner
        self._policies: dict[str, Callable[..., PlanUpdate]] = {
            "geom.adapt": self.adapt,
            "geom.replan": self.replan,
            "symb.replan": self.replan_task,
        }

    def answer(
        self, request: ReactionRequest, plan: Plan, observed: ObservedState, world: WorldDescription
    ) -> PlanUpdate:
        """The update ``request``'s policy makes to ``plan`` from ``observed``; raises NotApplicableError."""
        if request.policy not in self._policies:
            answered = ", ".join(PLANNER_POLICIES)
            raise NotApplicableError(f"the planner answers {answered}, not {request.policy!r}")
        if request.plan_id != plan.plan_id or request.revision != plan.revision:
            raise NotApplicableError(
                f"the request is for {request.plan_id!r} revision {request.revision}, "
                f"the planner holds {plan.plan_id!r} revision {plan.revision}"
            )
        return self._policies[request.policy](request, plan, observed, world)

    # -- geom.adapt ------------------------------------------------------------------------------

    def adapt(
        self, request: ReactionRequest, plan: Plan, observed: ObservedState, world: WorldDescription
    ) -> PlanUpdate:
        """The remaining end-effector path moved by the triggers' offsets (see :mod:`.adapt`)."""
        index, _, first = _current(plan, request)
        grounding = self.planner.grounding(observed, world, observed.facts)
        return _update(request, plan, adapted(grounding, plan.actions[index:], first, request.triggers))

    # -- geom.replan -----------------------------------------------------------------------------

    def replan(
        self, request: ReactionRequest, plan: Plan, observed: ObservedState, world: WorldDescription
    ) -> PlanUpdate:
        """The current action from the request's step on, and those after it, grounded again from the
        observed state."""
        index, current, first = _current(plan, request)
        robot = self.planner.kinematics.description
        facts = [
            *observed.facts,
            *free_facts(observed.facts, robot.arms),
            *at_home_facts(observed.joints, robot),
        ]
        grounding = self.planner.grounding(observed, world, facts)
        try:
            rest = plan.actions[index + 1 :]
            actions = [ground(grounding, current, resume_at=current.steps[first].id, later=objects_of(rest))]
            actions += [ground(grounding, a, later=objects_of(rest[k + 1 :])) for k, a in enumerate(rest)]
        except GroundingError as error:
            raise NotApplicableError(f"geom.replan from the observed state: {error}") from None
        return _update(request, plan, actions)

    # -- symb.replan -----------------------------------------------------------------------------

    def replan_task(
        self, request: ReactionRequest, plan: Plan, observed: ObservedState, world: WorldDescription
    ) -> PlanUpdate:
        """A new task plan for the plan's goal from the observed symbolic state, grounded."""
        _current(plan, request)
        try:
            actions = self.planner.task_actions(observed, world, plan.goal, prefix=f"r{plan.revision + 1}.a")
        except PlannerError as error:
            raise NotApplicableError(f"symb.replan from the observed state: {error}") from None
        if not actions:
            raise NotApplicableError("symb.replan: the observed state already satisfies the goal")
        return _update(request, plan, actions)


# -- helpers --------------------------------------------------------------------------------------


def _current(plan: Plan, request: ReactionRequest) -> tuple[int, Action, int]:
    """The index of the request's action in ``plan``, the action, and the index of its step."""
    ids = [a.id for a in plan.actions]
    if request.action_id not in ids:
        raise NotApplicableError(
            f"plan {plan.plan_id!r} revision {plan.revision} has no action {request.action_id!r}; "
            f"actions: {', '.join(ids)}"
        )
    index = ids.index(request.action_id)
    action = plan.actions[index]
    steps = [s.id for s in action.steps]
    if not request.step_id:
        return index, action, 0
    if request.step_id not in steps:
        raise NotApplicableError(
            f"action {action.id!r} has no step {request.step_id!r}; steps: {', '.join(steps)}"
        )
    return index, action, steps.index(request.step_id)


def _update(request: ReactionRequest, plan: Plan, actions: list[Action]) -> PlanUpdate:
    """The update replacing ``plan`` from the request's action and step on with ``actions``."""
    _, action, first = _current(plan, request)
    return PlanUpdate(
        header=Header(robot=request.header.robot, seq=0, stamp_ns=request.header.stamp_ns),
        request_id=request.request_id,
        policy=request.policy,
        plan_id=plan.plan_id,
        base_revision=plan.revision,
        revision=plan.revision + 1,
        from_action=action.id,
        from_step=action.steps[first].id,
        actions=actions,
    )
