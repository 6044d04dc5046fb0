"""The planner's errors: each says which input was wrong or why no plan exists, and what would be valid."""

from __future__ import annotations

from common.errors import RtampError

__all__ = [
    "DomainError",
    "MalformedFactError",
    "MalformedGoalError",
    "NoSymbolicPlanError",
    "NotApplicableError",
    "PlannerError",
    "UnknownObjectError",
    "UnknownPredicateError",
]


class PlannerError(RtampError):
    """Root of the planner's errors."""


class NotApplicableError(PlannerError):
    """A reaction policy cannot answer this request; the message (the PolicyResult's reason) says why."""


class DomainError(PlannerError):
    """The PDDL domain or a data table beside it cannot be read, or lacks what the planner needs."""


class MalformedFactError(PlannerError):
    """A fact does not fit the domain: wrong number of arguments, or an argument of the wrong type."""


class UnknownPredicateError(MalformedFactError):
    """A fact names a predicate the domain does not declare."""


class UnknownObjectError(MalformedFactError):
    """A fact names an object that is not in the problem (not in the observed world, nor an arm or zone)."""


class MalformedGoalError(PlannerError):
    """A goal is empty or cannot be stated to the planner."""


class NoSymbolicPlanError(PlannerError):
    """The task planner proved (or gave up showing) that no action sequence reaches the goal.

    ``goal`` and ``facts`` are the literals the problem was built from (``str(Fact)``);
    ``hints`` are what the planner noticed that may explain it (an unreachable object).
    """

    def __init__(self, message: str, goal: list[str], facts: list[str], hints: list[str]) -> None:
        super().__init__(message)
        self.goal, self.facts, self.hints = goal, facts, hints


# -- geometric layer (scene_model, motion, timing) ------------------------------------------------

__all__ += [
    "CollisionError",
    "GeometryError",
    "GoalInCollisionError",
    "IkFailedError",
    "MalformedObjectError",
    "NoPathError",
    "OutOfLimitsError",
    "PathInCollisionError",
    "StartInCollisionError",
    "TimingError",
    "UnknownBodyError",
]


class GeometryError(PlannerError):
    """A geometric query or motion could not be answered: the message says which input and why."""


class MalformedObjectError(GeometryError):
    """An object of the world description has no collision shape: unknown shape, or wrong sizes."""


class UnknownBodyError(GeometryError):
    """An object or arm named in a geometric request is not in the collision scene."""


class CollisionError(GeometryError):
    """A configuration collides; ``contacts`` names the pairs (``Contact`` tuples), deepest first."""

    def __init__(self, message: str, contacts: list) -> None:
        super().__init__(message)
        self.contacts = contacts


class StartInCollisionError(CollisionError):
    """The motion's start configuration collides."""


class GoalInCollisionError(CollisionError):
    """The motion's goal configuration collides."""


class PathInCollisionError(CollisionError):
    """A Cartesian segment (or a re-checked path) collides at waypoint ``index``."""

    def __init__(self, message: str, contacts: list, index: int) -> None:
        super().__init__(message, contacts)
        self.index = index


class NoPathError(GeometryError):
    """The sampling planner found no collision-free path within its time budget."""


class OutOfLimitsError(GeometryError):
    """A requested configuration has the wrong number of values or lies outside the joint limits."""


class IkFailedError(GeometryError):
    """IK found no joint values for waypoint ``index`` of a Cartesian segment (or they jumped)."""

    def __init__(self, message: str, index: int) -> None:
        super().__init__(message)
        self.index = index


class TimingError(GeometryError):
    """A path cannot be time-parameterised: bad limits, or a path of the wrong shape."""


# -- hybrid planner (symbolic plan grounded by the templates) -------------------------------------

__all__ += ["GroundingError"]


class GroundingError(PlannerError):
    """A symbolic plan's action could not be grounded: one of its steps has no valid motion.

    ``action`` names the ground action (``pick(right, bottle, table)``), ``step``
    the step id (``a0.approach``), ``cause`` the :class:`GeometryError` that step met.
    """

    def __init__(self, action: str, step: str, cause: GeometryError) -> None:
        super().__init__(f"cannot ground {action} at step {step}: {cause}")
        self.action, self.step, self.cause = action, step, cause
