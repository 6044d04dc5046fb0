"""The hybrid planner: a symbolic plan (:class:`~services.planner.symbolic.TaskPlanner`) grounded into
geometric steps by the action templates (:mod:`services.planner.templates`).

One :class:`Grounding` follows the whole plan: it starts from the observed
joints and object poses (objects the twin reports held are attached to their
hands), and each action's template adds its steps from the state the one
before left, so a later motion is checked with what the hand then holds. The
symbolic layer decides *what*; the templates decide *where* and *how*, with no
per-scene code. A step that has no valid motion stops the plan with a
:class:`GroundingError` naming the action and the step.
"""

from __future__ import annotations

import logging

import msgspec

from common.messages import (
    Action,
    Fact,
    Header,
    ObjectDescription,
    ObservedState,
    Plan,
    Quat,
    WorldDescription,
)
from common.robot import Kinematics, load_robot
from services.planner.errors import GroundingError, NoSymbolicPlanError
from services.planner.scene_model import SceneModel
from services.planner.symbolic import SymbolicPlan, TaskPlanner
from services.planner.templates import Grounding, TemplateParams, load_template_params
from services.planner.templates.actions import ground, objects_of

__all__ = ["GROUNDING_RETRIES", "HybridPlanner"]

log = logging.getLogger(__name__)

GROUNDING_RETRIES = 2
"""Task plans tried again without the reach an ungroundable action relied on."""


class HybridPlanner:
    """Symbolic plan (TaskPlanner) grounded into geometric steps (scene_model + motion + timing).

    ``seed`` (> 0) makes every OMPL search repeatable; ``budget_s`` is the
    longest one free motion may search. Building one loads the robot's
    kinematics and the domain (a second or two); :meth:`plan` is for one
    thread at a time.
    """

    def __init__(
        self,
        robot: str = "openarm",
        *,
        seed: int = 1,
        budget_s: float = 5.0,
        params: TemplateParams | None = None,
    ) -> None:
        self.kinematics = Kinematics(load_robot(robot))
        self.task = TaskPlanner(self.kinematics)
        self.params = params or load_template_params()
        self.seed, self.budget_s = seed, budget_s
        self.last_symbolic: SymbolicPlan | None = None

    def plan(
        self,
        observed: ObservedState,
        world: WorldDescription,
        goal: list[Fact],
        *,
        header: Header,
        plan_id: str,
        request_id: str = "",
    ) -> Plan:
        """A complete plan (revision 0) reaching ``goal`` from ``observed``.

        Raises the task layer's errors (:class:`MalformedGoalError`,
        :class:`MalformedFactError`, :class:`NoSymbolicPlanError`) and
        :class:`GroundingError` when a step of the symbolic plan has no valid motion.
        """
        actions = self.task_actions(observed, world, goal)
        return Plan(header, plan_id, 0, list(goal), actions, request_id)

    def task_actions(
        self, observed: ObservedState, world: WorldDescription, goal: list[Fact], *, prefix: str = "a"
    ) -> list[Action]:
        """The task planned from ``observed`` and grounded, its action ids ``<prefix><i>``.

        The reach table says which arm reaches what, not whether the other arm is in the way. When an
        action cannot be grounded, the task is planned again without the ``reachable`` facts that
        action relied on (so a place the holding arm cannot make becomes a handover), up to
        :data:`GROUNDING_RETRIES` times; then the last :class:`GroundingError` is raised.
        """
        unreachable: set[Fact] = set()
        failure: GroundingError | None = None
        for _ in range(GROUNDING_RETRIES + 1):
            try:
                symbolic = self.task.plan(observed, world, goal, unreachable=unreachable)
            except NoSymbolicPlanError:
                if failure is None:
                    raise
                raise failure from None  # why the reach was dropped says more than "no plan without it"
            self.last_symbolic = symbolic
            try:
                return _grounded(self.grounding(observed, world, symbolic.facts), symbolic, prefix)
            except GroundingError as error:
                failed = next((a for a in symbolic.actions if str(a) == error.action), None)
                relied = {f for f in failed.preconditions if f.predicate == "reachable"} if failed else set()
                if not relied - unreachable:
                    raise
                unreachable |= relied
                log.info("%s; planning again without %s", error, ", ".join(map(str, sorted(relied, key=str))))
                failure = error
        raise failure

    def grounding(self, observed: ObservedState, world: WorldDescription, facts: list[Fact]) -> Grounding:
        """The geometric state of ``observed``: joints, observed object poses, objects held in hand."""
        objects = _observed_objects(world, observed)
        scene = SceneModel(self.kinematics, msgspec.structs.replace(world, objects=list(objects.values())))
        types = self.task.symbolic.object_types(world, self.kinematics.description.arms, ())
        table = self.task.reachability.table
        grounding = Grounding(
            scene,
            self.params,
            orientation=Quat(*table.orientation),
            objects=objects,
            lineage=lambda name: self.task.symbolic.lineage(types.get(name, "")),
            zones=table.zones,
            facts=facts,
            tracked=observed.objects,
            seed=self.seed,
            budget_s=self.budget_s,
        )
        grounding.q = scene.q_full(_arm_joints(observed, self.kinematics))
        for fact in observed.facts:
            if fact.predicate == "bound" and fact.value and fact.args[0] in objects:
                grounding.take_up(*fact.args)
        return grounding


def _grounded(grounding: Grounding, symbolic: SymbolicPlan, prefix: str) -> list[Action]:
    """Each action of ``symbolic`` with its steps, in order, from the state the one before left."""
    return [
        ground(grounding, a.to_action(f"{prefix}{i}"), later=objects_of(symbolic.actions[i + 1 :]))
        for i, a in enumerate(symbolic.actions)
    ]


def _observed_objects(world: WorldDescription, observed: ObservedState) -> dict[str, ObjectDescription]:
    """The world's objects, each at its observed pose where the twin reports one."""
    return {
        obj.name: msgspec.structs.replace(obj, pose=observed.objects.get(obj.name, obj.pose))
        for obj in world.objects
    }


def _arm_joints(observed: ObservedState, kinematics: Kinematics) -> dict[str, float]:
    """The observed arm joints by name (the fingers stay open in the planner's model)."""
    arm_joints = {j for arm in kinematics.description.arms.values() for j in arm.joints}
    joints = observed.joints
    return {n: p for n, p in zip(joints.names, joints.positions, strict=True) if n in arm_joints}
