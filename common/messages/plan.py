"""Plans as the planner publishes them, plan requests, and plan updates.

A plan is a list of actions; an action is a grounded symbolic operator with its
preconditions and effects and the geometric steps that realise it. Each step
carries what the plan *assumes* while it runs (expected object poses, in-hand
transforms, facts, commanded end-effector poses, explicit monitors), which is
what the reactivity service compares the observed state against.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from common.messages.base import Fact, Finite, Header, NonNegInt, Pose

__all__ = [
    "Action",
    "FailureLayer",
    "GripperTarget",
    "JointTrajectory",
    "Plan",
    "PlanFailure",
    "PlanRequest",
    "PlanUpdate",
    "Step",
    "TrajectoryPoint",
]

Revision = Annotated[int, msgspec.Meta(ge=0)]
FailureLayer = Literal["input", "symbolic", "geometric", "internal"]
"""Where a plan request failed: the request itself, the task layer, the motions, or a fault of the planner."""


class TrajectoryPoint(msgspec.Struct, frozen=True, array_like=True):
    """One waypoint: time from the trajectory's start (ns), positions, velocities."""

    t_ns: NonNegInt
    positions: list[Finite]
    velocities: list[Finite] = []


class JointTrajectory(msgspec.Struct, frozen=True):
    """A time-parameterised joint path; times are relative to its start."""

    joint_names: list[str]
    points: list[TrajectoryPoint]

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        last = -1
        for i, p in enumerate(self.points):
            if len(p.positions) != n or len(p.velocities) not in (0, n):
                raise ValueError(f"JointTrajectory.points[{i}] does not have {n} values per joint")
            if p.t_ns <= last:
                raise ValueError(f"JointTrajectory.points[{i}].t_ns is not after the previous point")
            last = p.t_ns


class GripperTarget(msgspec.Struct, frozen=True):
    """Where a gripper should go: opening in [0 closed, 1 open]."""

    gripper: str
    opening: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


class Step(msgspec.Struct, frozen=True):
    """One geometric segment of an action, with the assumptions it makes.

    ``binds`` maps objects to the hand that holds them from this step on;
    ``releases`` lists objects freed at its end. ``monitors`` names the explicit
    RTs started and stopped with the step; ``may_end_early`` lets a
    ``step.complete`` reaction cut it short (the pull of a plug).
    """

    id: str
    kind: str
    arm: str = ""
    trajectory: JointTrajectory | None = None
    gripper: GripperTarget | None = None
    duration_ns: NonNegInt = 0
    binds: dict[str, str] = {}
    releases: list[str] = []
    expected_objects: dict[str, Pose] = {}
    expected_in_hand: dict[str, Pose] = {}
    commanded_ee: dict[str, Pose] = {}
    expected_facts: list[Fact] = []
    monitors: list[str] = []
    may_end_early: bool = False


class Action(msgspec.Struct, frozen=True):
    """A grounded symbolic action (``pick(container, right)``) and its steps."""

    id: str
    name: str
    args: dict[str, str] = {}
    preconditions: list[Fact] = []
    effects: list[Fact] = []
    steps: list[Step] = []


class Plan(msgspec.Struct, frozen=True):
    """A plan with a revision; every update to it increments the revision."""

    header: Header
    plan_id: str
    revision: Revision
    goal: list[Fact]
    actions: list[Action]
    request_id: str = ""


class PlanRequest(msgspec.Struct, frozen=True):
    """Ask the planner for a plan that reaches ``goal`` from the observed state.

    ``deadline_ns`` (sim time; 0: none) is when a plan would come too late: a planner whose world is
    past it when it takes the request answers ``expired`` instead of planning from a world that has
    moved on.
    """

    header: Header
    request_id: str
    goal: list[Fact]
    scene: str = ""
    deadline_ns: NonNegInt = 0


class PlanFailure(msgspec.Struct, frozen=True):
    """The planner's answer when no plan exists: which layer failed and why.

    ``input``: the request cannot be planned as asked (malformed goal, another
    robot or scene, no twin heard); ``symbolic``: no action sequence reaches the
    goal; ``geometric``: ``failed_step`` of ``failed_action`` has no valid
    motion; ``internal``: the planner itself failed unexpectedly (the reason
    names the exception; the planner's log has the traceback).
    """

    header: Header
    request_id: str
    layer: FailureLayer
    reason: str
    failed_action: str = ""
    failed_step: str = ""


class PlanUpdate(msgspec.Struct, frozen=True):
    """A replacement for the rest of a plan, answering a reaction request.

    ``base_revision`` is the revision the update was computed against; the
    executor refuses an update whose base is not the plan it is running.
    ``from_action``/``from_step`` name where the new actions take over.
    """

    header: Header
    request_id: str
    policy: str
    plan_id: str
    base_revision: Revision
    revision: Revision
    from_action: str
    from_step: str
    actions: list[Action]
