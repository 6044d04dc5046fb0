"""Reactivity traffic: monitor start/stop, reaction requests, policy results, monitor status, events.

Policies are robot-agnostic names ordered by severity; :data:`SEVERITY` is the
one place that order is written down.
"""

from __future__ import annotations

from typing import Literal

import msgspec

from common.messages.base import Finite, Header, NonNegInt, Pose

__all__ = [
    "PLANNER_POLICIES",
    "POLICIES",
    "SEVERITY",
    "TRIGGER_EVENTS",
    "EventKind",
    "MonitorCommand",
    "MonitorInfo",
    "MonitorStatus",
    "PendingReaction",
    "Policy",
    "PolicyResult",
    "ReactionEvent",
    "ReactionRequest",
    "Trigger",
]

Policy = Literal["step.complete", "geom.adapt", "geom.replan", "symb.replan", "teleop.error", "exec.halt"]
POLICIES: tuple[str, ...] = Policy.__args__
SEVERITY: dict[str, int] = {name: rank for rank, name in enumerate(POLICIES)}
"""Severity rank of each policy; of reactions triggered together the highest wins."""
PLANNER_POLICIES: tuple[Policy, ...] = ("geom.adapt", "geom.replan", "symb.replan")
"""The policies the planner answers (with an update or not applicable); the executor acts on the rest."""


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
    ``geom.adapt`` policy uses to shift the remaining path; ``observed`` and
    ``expected`` carry the two poses themselves (world frame; for an object in
    hand, expected is where the planned grasp puts it in the hand as observed).
    ``policy`` is the rung of this monitor's own ladder it asked for, which may
    be below the request's policy when a more severe trigger won the selection.
    ``since_ns`` is the sim time of the first observed sample of the violation
    that fired it (the start of its debounce run): ``stamp_ns - since_ns`` is the
    monitor's own detection latency, whatever the deviation took to grow past
    the tolerance. None for a trigger that is no violation (an explicit RT's timeout).
    """

    rt: str
    monitor_id: str
    bindings: dict[str, str] = {}
    detail: str = ""
    value: Finite = 0.0
    offsets: dict[str, Pose] = {}
    policy: Policy | None = None
    threshold: Finite = 0.0
    stamp_ns: NonNegInt = 0
    observed: dict[str, Pose] = {}
    expected: dict[str, Pose] = {}
    parameters: dict[str, Finite] = {}
    since_ns: NonNegInt | None = None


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
    supersedes: str = ""
    reason: str = ""


class PolicyResult(msgspec.Struct, frozen=True):
    """The planner's answer when it cannot apply a policy; ``applied`` comes with an update."""

    header: Header
    request_id: str
    policy: Policy
    status: Literal["applied", "not_applicable"]
    reason: str = ""


class MonitorInfo(msgspec.Struct, frozen=True):
    """One live monitor instance and where it stands on its ladder.

    ``value`` is the monitored quantity now and ``threshold`` the value it is
    compared with (units of the monitoring function); ``parameters`` are the
    parameters in effect and ``parameter_sources`` the level of the RT's
    hierarchy each came from (``default``, ``actions.pour``,
    ``actions.pour.args[0]``). ``request_id`` names the pending request it is
    part of, if any.
    """

    monitor_id: str
    rt: str
    bindings: dict[str, str] = {}
    state: Literal["active", "triggered", "timed_out", "inactive"] = "active"
    value: Finite = 0.0
    ladder_index: NonNegInt = 0
    function: str = ""
    threshold: Finite = 0.0
    parameters: dict[str, Finite] = {}
    parameter_sources: dict[str, str] = {}
    detail: str = ""
    since_ns: NonNegInt = 0
    request_id: str = ""


class PendingReaction(msgspec.Struct, frozen=True):
    """The reaction request waiting for its answer, and the monitors it covers."""

    request_id: str
    policy: Policy
    monitors: list[str] = []
    attempt: NonNegInt = 0
    since_ns: NonNegInt = 0


class MonitorStatus(msgspec.Struct, frozen=True):
    """All monitor instances of the reactivity service, published on change and periodically.

    ``library`` names the loaded RTs; ``errors`` lists RT files refused at
    load (file, line, field, what was expected); ``handled`` counts the input
    messages handled so far, by type name (a query for the status answers
    with the live counts, so a client can tell when its message was handled).
    """

    header: Header
    monitors: list[MonitorInfo] = []
    pending: PendingReaction | None = None
    library: list[str] = []
    errors: list[str] = []
    handled: dict[str, NonNegInt] = {}


EventKind = Literal[
    "triggered", "requested", "merged", "superseded", "escalated", "exhausted", "resolved", "timed_out"
]
TRIGGER_EVENTS = frozenset({"triggered", "timed_out"})
"""What counts as an RT triggering: its monitor saw the violation, or (explicit RTs) its timeout ran out."""


class ReactionEvent(msgspec.Struct, frozen=True):
    """Something happened to a reaction: a monitor triggered, a request went out, was merged
    into, superseded, escalated, exhausted its ladder, or was resolved; an explicit monitor
    timed out.

    ``monitors`` are the monitor ids concerned; ``detail`` says why in words.
    ``since_ns`` (``triggered`` only) is its trigger's: the first observed sample
    of the violation, so an observer of the events alone can time the monitor
    (a trigger merged into a pending request reaches no request of its own).
    """

    header: Header
    kind: EventKind
    request_id: str = ""
    policy: Policy | None = None
    monitors: list[str] = []
    detail: str = ""
    attempt: NonNegInt = 0
    since_ns: NonNegInt | None = None
