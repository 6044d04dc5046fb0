"""Execution traffic: expected state, step events, commands, lockstep, update results, operator."""

from __future__ import annotations

from typing import Literal

import msgspec

from common.messages.base import Fact, Header, NonNegInt, Pose
from common.messages.plan import GripperTarget, JointTrajectory

__all__ = [
    "PLAN_ENDS",
    "CommandLease",
    "ExpectedState",
    "GripperCommand",
    "InHand",
    "JointTrajectorySegment",
    "OperatorAnswer",
    "OperatorRequest",
    "PlanEvent",
    "PlanUpdateResult",
    "StepEvent",
    "TickAck",
]


class InHand(msgspec.Struct, frozen=True):
    """An object the plan expects to be held, and its pose in the hand frame."""

    hand: str
    transform: Pose


class ExpectedState(msgspec.Struct, frozen=True):
    """What the running plan expects right now; published at the observed-state rate."""

    header: Header
    plan_id: str = ""
    revision: NonNegInt = 0
    action_id: str = ""
    action_name: str = ""
    action_args: dict[str, str] = {}
    step_id: str = ""
    step_kind: str = ""
    objects: dict[str, Pose] = {}
    in_hand: dict[str, InHand] = {}
    facts: list[Fact] = []
    commanded_ee: dict[str, Pose] = {}
    mode: Literal["open_loop", "between_steps", "reactive"] = "reactive"
    holding: bool = False


class PlanEvent(msgspec.Struct, frozen=True):
    """The executor took a plan on, refused it (``reason`` says what is wrong), finished it, or
    stopped it (aborted by an operator, failed, or preempted by another plan)."""

    header: Header
    plan_id: str
    revision: NonNegInt
    event: Literal["accepted", "refused", "finished", "aborted", "failed", "preempted"]
    reason: str = ""
    request_id: str = ""


PLAN_ENDS = frozenset({"finished", "aborted", "failed", "preempted"})
"""The :class:`PlanEvent` events after which the plan runs no more."""


class StepEvent(msgspec.Struct, frozen=True):
    """A step changed state: started, finished, preempted or failed (with why)."""

    header: Header
    plan_id: str
    revision: NonNegInt
    action_id: str
    step_id: str
    event: Literal["started", "finished", "preempted", "failed"]
    reason: str = ""


class JointTrajectorySegment(msgspec.Struct, frozen=True):
    """A sim-stamped joint trajectory the twin interpolates from ``start_ns`` on.

    A segment replaces whatever the named joints were following, so a splice is
    a new segment whose first point is the current command. ``rearm`` names the
    e-stop release (its number, :attr:`ObservedState.estop_releases`) after which
    the sender means the robot to move again; 0 names none. After a release the
    twin follows nothing until a command names it. ``lease_ns`` is how long
    (sim ns, from when the twin takes it) the twin may follow it without further
    word from the sender (each :class:`CommandLease` extends it); then the arm
    holds. 0 is no lease: the twin on the bus refuses such a segment.
    """

    header: Header
    command_id: str
    start_ns: NonNegInt
    trajectory: JointTrajectory
    rearm: NonNegInt = 0
    lease_ns: NonNegInt = 0


class CommandLease(msgspec.Struct, frozen=True):
    """The executor is alive and means its arm segment to go on being followed for ``for_ns`` (sim ns)
    from when the twin takes this; sent every control period, so a dead or silent executor stops the arm
    when the lease runs out. Counted from arrival, a lease does not shrink with the bus's delay."""

    header: Header
    for_ns: NonNegInt


class GripperCommand(msgspec.Struct, frozen=True):
    """Move a gripper to an opening, starting at sim time ``start_ns``; ``rearm`` as for a
    :class:`JointTrajectorySegment`."""

    header: Header
    command_id: str
    start_ns: NonNegInt
    target: GripperTarget
    rearm: NonNegInt = 0


class TickAck(msgspec.Struct, frozen=True):
    """In lockstep, a clocked service's acknowledgement that it handled tick ``stamp_ns``."""

    header: Header
    service: str
    stamp_ns: NonNegInt


class PlanUpdateResult(msgspec.Struct, frozen=True):
    """The executor's answer to a plan update; the reactivity service re-arms on it."""

    header: Header
    request_id: str
    plan_id: str
    revision: NonNegInt
    status: Literal["applied", "refused"]
    reason: str = ""


class OperatorRequest(msgspec.Struct, frozen=True):
    """The executor paused and asks a person what to do."""

    header: Header
    request_id: str
    what_failed: str
    tried: list[str] = []
    plan_id: str = ""
    action_id: str = ""
    step_id: str = ""


class OperatorAnswer(msgspec.Struct, frozen=True):
    """A person's answer to an :class:`OperatorRequest`."""

    header: Header
    request_id: str
    decision: Literal["resume", "skip", "abort"]
    operator: str = ""
