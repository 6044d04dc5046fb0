"""The reaction policies: answers to a reaction request, as a :class:`~common.messages.PlanUpdate`.

Each policy continues a plan the planner published, from the observed state,
at the action and step the request names (the step that was running):

- ``geom.adapt`` shifts the end-effector path of that action's remaining steps
  by the observed offset and solves IK along it, seeded sample by sample (no
  search), then re-times and re-checks it densely. An offset of an object in
  the moving hand is compensated (the hand moves the other way, so the object
  follows its planned path); an offset of a free object is followed. Only the
  translation of the offset counts. Contacts a template allows on purpose
  (open jaws around an object before a grasp) are not allowed again, so a
  shifted reach into a grasp is not applicable: that is geom.replan's.
- ``geom.replan`` grounds the current action and the ones after it again, from
  the observed joints and object poses: OMPL for the transits, the template's
  Cartesian lines for the rest. The symbolic plan stays.
- ``symb.replan`` plans the task again from the observed symbolic state
  (TaskPlanner), and grounds the new actions with the templates.

``from_action``/``from_step`` are the request's action and step in the base
revision: there the update takes over, and its ``actions`` (run from their
first step) replace the rest of the plan. ``geom.adapt`` keeps the current
action's id and holds only its steps from ``from_step`` on; ``geom.replan``
keeps the action ids and grounds the current action from its start;
``symb.replan``'s actions are new (``r<revision>.a<i>``). A policy that cannot answer raises
:class:`NotApplicableError` with the reason. No zenoh here: the service wires it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from itertools import pairwise

import msgspec
import numpy as np

from common.messages import (
    Action,
    Header,
    JointTrajectory,
    ObservedState,
    Plan,
    PlanUpdate,
    Pose,
    ReactionRequest,
    Step,
    WorldDescription,
)
from common.robot.transforms import pose_from_arrays, pose_to_arrays
from services.planner.errors import (
    GeometryError,
    GroundingError,
    IkFailedError,
    PathInCollisionError,
    PlannerError,
    TimingError,
)
from services.planner.hybrid import HybridPlanner
from services.planner.motion import MAX_IK_JUMP_RAD
from services.planner.reachability import at_home_facts
from services.planner.symbolic import free_facts
from services.planner.templates import Grounding, template_for
from services.planner.timing import check_trajectory, time_parameterise

__all__ = ["POLICY_NAMES", "NotApplicableError", "Policies", "spliced"]

POLICY_NAMES = ("geom.adapt", "geom.replan", "symb.replan")
"""The policies the planner answers; the executor handles the others."""
ADAPT_STEP_RAD = 0.05
"""The planned path is resampled this finely (largest joint change) before it is shifted."""


class NotApplicableError(PlannerError):
    """A policy cannot answer this request; the message says why (it becomes the PolicyResult's reason)."""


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
            raise NotApplicableError(f"the planner answers {', '.join(POLICY_NAMES)}, not {request.policy!r}")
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
        """The current action's remaining end-effector path shifted by the triggers' offset."""
        index, action, first = _current(plan, request)
        arm = action.steps[first].arm
        grounding = self.planner.grounding(observed, world, observed.facts)
        delta = _hand_shift(request, grounding, arm)
        shifted = _Shifter(grounding, arm, delta)
        steps = []
        for step in action.steps[first:]:
            try:
                steps.append(shifted.step(step))
            except GeometryError as error:
                raise NotApplicableError(
                    f"geom.adapt: step {step.id} shifted by {_mm(delta)}: {error}"
                ) from None
        adapted = msgspec.structs.replace(action, steps=steps)
        return _update(request, plan, [adapted, *plan.actions[index + 1 :]])

    # -- geom.replan -----------------------------------------------------------------------------

    def replan(
        self, request: ReactionRequest, plan: Plan, observed: ObservedState, world: WorldDescription
    ) -> PlanUpdate:
        """The current action and those after it grounded again from the observed state."""
        index, _, _ = _current(plan, request)
        robot = self.planner.kinematics.description
        facts = [
            *observed.facts,
            *free_facts(observed.facts, robot.arms),
            *at_home_facts(observed.joints, robot),
        ]
        grounding = self.planner.grounding(observed, world, facts)
        try:
            actions = [_reground(grounding, a.id, a) for a in plan.actions[index:]]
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
            symbolic = self.planner.task.plan(observed, world, plan.goal)
            grounding = self.planner.grounding(observed, world, symbolic.facts)
            prefix = f"r{plan.revision + 1}.a"
            actions = [
                _reground(grounding, f"{prefix}{i}", a.to_action(f"{prefix}{i}"))
                for i, a in enumerate(symbolic.actions)
            ]
        except PlannerError as error:
            raise NotApplicableError(f"symb.replan from the observed state: {error}") from None
        if not actions:
            raise NotApplicableError("symb.replan: the observed state already satisfies the goal")
        return _update(request, plan, actions)


# -- helpers --------------------------------------------------------------------------------------


class _Shifter:
    """Re-solves one arm's planned steps along its end-effector path moved by ``delta`` (world, m)."""

    def __init__(self, grounding: Grounding, arm: str, delta: np.ndarray) -> None:
        self.g, self.arm, self.delta = grounding, arm, delta
        self.motion = grounding.motions[arm]
        self.kin = grounding.scene.kin

    def step(self, step: Step) -> Step:
        """``step`` with its trajectory (when it is this arm's) shifted, and what it expects moved with it.

        What the step grasps or releases changes the scene for the steps after it, as in the plan.
        """
        if step.arm != self.arm:
            return step
        notes = {"commanded_ee": {**step.commanded_ee, self.arm: self._moved(step.commanded_ee[self.arm])}}
        if step.trajectory is not None:
            trajectory = self._retimed(self._solved(step))
            notes |= {"trajectory": trajectory, "duration_ns": trajectory.points[-1].t_ns}
        notes["expected_in_hand"] = self._in_hand(step)
        for name, arm in step.binds.items():
            self.g.hold(name, arm)
        for name in step.releases:
            self.g.let_go(name, self.g.pose_of(name))
        return msgspec.structs.replace(step, **notes)

    def _solved(self, step: Step) -> np.ndarray:
        """IK of every shifted sample in turn, seeded with the one before; starts at the present joints."""
        path = [self.motion.arm_q(self.g.q)]
        for k, q in enumerate(_resampled(step.trajectory.points), 1):
            pose = self._moved(self.kin.fk(self.arm, q))
            result = self.kin.solve_ik(self.arm, pose, path[-1], restarts=0)
            jump = float(np.abs(np.asarray(result.q) - path[-1]).max())
            if not result.success or jump > MAX_IK_JUMP_RAD:
                why = f"a jump of {jump:.2f} rad" if result.success else "no solution"
                raise IkFailedError(f"{self.arm} arm: IK along the shifted path at sample {k}: {why}", k)
            path.append(np.asarray(result.q))
        return np.array(path)

    def _retimed(self, path: np.ndarray) -> JointTrajectory:
        """The path timed and checked densely along the curve the twin follows; the arm ends there."""
        trajectory = time_parameterise(self.motion.joint_names, path, self.g.limits)
        check = check_trajectory(trajectory, self.g.limits, self.g.scene, self.g.q)
        if check.collision is not None:
            raise PathInCollisionError(
                f"{self.arm} arm: the shifted path collides: {check.collision}", [check.collision], -1
            )
        if not check.ok:
            raise TimingError(
                f"{self.arm} arm: the shifted path exceeds its limits (velocity x{check.velocity_ratio:.2f}, "
                f"acceleration x{check.acceleration_ratio:.2f})"
            )
        self.g.q = self.motion.full(self.g.q, path[-1])
        return trajectory

    def _in_hand(self, step: Step) -> dict[str, Pose]:
        """Held objects where the observation puts them in the hand (the offset stays; the hand moved)."""
        return {
            name: self.g.in_hand[name][1] if name in self.g.in_hand else transform
            for name, transform in step.expected_in_hand.items()
        }

    def _moved(self, pose: Pose) -> Pose:
        position, quat = pose_to_arrays(pose)
        return pose_from_arrays(position + self.delta, quat)


def _hand_shift(request: ReactionRequest, grounding: Grounding, arm: str) -> np.ndarray:
    """How far the hand moves (world, m): against an offset of what it holds, with one of a free object."""
    offsets = {name: pose for trigger in request.triggers for name, pose in trigger.offsets.items()}
    if not offsets:
        raise NotApplicableError(
            "geom.adapt needs an object offset, and no trigger of the request states one"
        )
    name, offset = next(iter(offsets.items()))
    d = pose_to_arrays(offset)[0]
    held = grounding.in_hand.get(name, ("", None))[0]
    return -d if held == arm else d


def _resampled(points: Sequence) -> list[np.ndarray]:
    """The planned trajectory's waypoints after the first, with points between them every ADAPT_STEP_RAD."""
    positions = np.array([p.positions for p in points])
    samples = []
    for a, b in pairwise(positions):
        count = max(1, int(np.ceil(np.abs(b - a).max() / ADAPT_STEP_RAD)))
        samples += [a + s * (b - a) for s in np.linspace(0.0, 1.0, count + 1)[1:]]
    return samples


def _reground(grounding: Grounding, action_id: str, action: Action) -> Action:
    """``action`` with the steps its template builds from the grounding's present state."""
    grounding.begin(action_id, action.args.values())
    try:
        template_for(action.name)(grounding, *action.args.values())
    except GeometryError as error:
        label = f"{action.name}({', '.join(action.args.values())})"
        raise GroundingError(label, grounding.step_id, error) from error
    steps = grounding.finish(action.effects)
    return msgspec.structs.replace(action, id=action_id, steps=steps)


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


def spliced(plan: Plan, update: PlanUpdate) -> Plan:
    """``plan`` as ``update`` leaves it: its actions before ``from_action``, then the update's actions."""
    keep = [a.id for a in plan.actions].index(update.from_action)
    actions = [*plan.actions[:keep], *update.actions]
    return msgspec.structs.replace(plan, revision=update.revision, actions=actions)


def _mm(delta: np.ndarray) -> str:
    return "(" + ", ".join(f"{v * 1000:.0f}" for v in delta) + ") mm"
