"""Reactivity traffic: monitor start/stop, reaction requests, policy results, monitor status.

Policies are robot-agnostic names ordered by severity; :data:`SEVERITY` is the
one place that order is written down.
"""

from __future__ import annotations

from typing import Literal

import msgspec

from common.messages.base import Finite, Header, NonNegInt, Pose

__all__ = [
    "POLICIES",
    "SEVERITY",
    "MonitorCommand",
    "MonitorInfo",
    "MonitorStatus",
    "Policy",
    "PolicyResult",
    "ReactionRequest",
    "Trigger",
]

Policy = Literal["step.complete", "geom.adapt", "geom.replan", "symb.replan", "teleop.error", "exec.halt"]
POLICIES: tuple[str, ...] = Policy.__args__
SEVERITY: dict[str, int] = {name: rank for rank, name in enumerate(POLICIES)}
"""Severity rank of each policy; of reactions triggered together the highest wins."""


class MonitorCommand(msgspec.Struct, frozen=True):
    """Start or stop an explicit monitor, sent by the executor for the step that names it."""

    header: Header
    command: Literal["start", "stop"]
    rt: str
    plan_id: str
    action_id: str
    step_id: str
    bindings: dict[str, str] = {}


class Trigger(msgspec.Struct, frozen=True):
    """Why one monitor asked for a reaction: its RT, binding, and the deviation it saw.

    ``offsets`` maps an object to its observed-minus-expected pose, which a
    ``geom.adapt`` policy uses to shift the remaining path.
    """

    rt: str
    monitor_id: str
    bindings: dict[str, str] = {}
    detail: str = ""
    value: Finite = 0.0
    offsets: dict[str, Pose] = {}


class ReactionRequest(msgspec.Struct, frozen=True):
    """A reaction the reactivity service selected; one topic, the policy in a field."""

    header: Header
    request_id: str
    policy: Policy
    plan_id: str
    revision: NonNegInt
    action_id: str = ""
    step_id: str = ""
    triggers: list[Trigger] = []
    attempt: NonNegInt = 0


class PolicyResult(msgspec.Struct, frozen=True):
    """The planner's answer when it cannot apply a policy; ``applied`` comes with an update."""

    header: Header
    request_id: str
    policy: Policy
    status: Literal["applied", "not_applicable"]
    reason: str = ""


class MonitorInfo(msgspec.Struct, frozen=True):
    """One live monitor instance and where it stands on its ladder."""

    monitor_id: str
    rt: str
    bindings: dict[str, str] = {}
    state: Literal["active", "triggered", "timed_out", "inactive"] = "active"
    value: Finite = 0.0
    ladder_index: NonNegInt = 0


class MonitorStatus(msgspec.Struct, frozen=True):
    """All monitor instances of the reactivity service, published on change and periodically."""

    header: Header
    monitors: list[MonitorInfo] = []
