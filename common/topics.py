"""The one place key expressions are built, and the catalogue of every topic.

Layout: ``rt/<robot>/<service>/<topic>``. Liveliness tokens live under the
verbatim chunk ``rt/<robot>/@alive/<service>``, which ``rt/<robot>/**`` does not
match, so the recorder never records tokens. A topic is named by the service
that publishes it; its message type is fixed here, so a publisher and a
subscriber cannot disagree on it.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

from common.errors import KeyError_
from common.messages import (
    CommandLease,
    CommandResult,
    DetectorVerdict,
    EpisodeRequest,
    ExpectedState,
    GripperCommand,
    Health,
    Injection,
    InjectionResult,
    JointTrajectorySegment,
    MonitorCommand,
    MonitorStatus,
    ObservedState,
    OperatorAnswer,
    OperatorRequest,
    Outcome,
    Plan,
    PlanEvent,
    PlanFailure,
    PlanRequest,
    PlanUpdate,
    PlanUpdateResult,
    PolicyResult,
    ReactionRequest,
    RobotGeometry,
    StepEvent,
    TickAck,
    WorldDescription,
)
from common.messages.reactivity import ReactionEvent

__all__ = [
    "ROOT",
    "SERVICES",
    "TOPICS",
    "Topic",
    "alive_key",
    "alive_pattern",
    "check_segment",
    "health_pattern",
    "health_topic",
    "key",
    "robot_pattern",
    "tick_ack_topic",
    "topic_by_key",
]

ROOT = "rt"
ALIVE = "@alive"

SERVICES: tuple[str, ...] = (
    "router",
    "recorder",
    "twin",
    "planner",
    "executor",
    "reactivity",
    "detector",
)
"""The processes of a stack; ``operator`` (CLI, scenario runner) and ``replay`` publish too."""

_FORBIDDEN = set("/*$?#")


def check_segment(segment: str, what: str = "segment") -> str:
    """Refuse a key segment that would change the meaning of a key expression."""
    if not segment:
        raise KeyError_(f"{what} is empty; use a name such as 'sim' or 'twin'")
    bad = sorted(_FORBIDDEN.intersection(segment))
    if bad or segment.startswith("@"):
        shown = "".join(bad) or "@"
        raise KeyError_(
            f"{what} {segment!r} contains {shown!r}; names are plain words without / * $ ? # or a leading @"
        )
    return segment


def key(robot: str, service: str, topic: str) -> str:
    """``rt/<robot>/<service>/<topic>``, with every segment checked."""
    return "/".join(
        (
            ROOT,
            check_segment(robot, "robot"),
            check_segment(service, "service"),
            check_segment(topic, "topic"),
        )
    )


def robot_pattern(robot: str) -> str:
    """Everything one robot publishes (tokens excluded): ``rt/<robot>/**``."""
    return f"{ROOT}/{check_segment(robot, 'robot')}/**"


def alive_key(robot: str, service: str) -> str:
    """The liveliness token of one service."""
    return f"{ROOT}/{check_segment(robot, 'robot')}/{ALIVE}/{check_segment(service, 'service')}"


def alive_pattern(robot: str = "*") -> str:
    """Tokens of every service of a robot (``*`` for all robots)."""
    robot = robot if robot == "*" else check_segment(robot, "robot")
    return f"{ROOT}/{robot}/{ALIVE}/*"


Traffic = Literal["safety", "command", "state"]
"""How a topic's samples travel (docs/architecture.md §12): ``safety`` (reactions, their events, the
command lease) real-time, express and never dropped; ``command`` (commands, requests, answers, events,
injections, acks) never dropped; ``state`` (streams whose next sample replaces the last, the periodic
world description) dropped rather than delaying anyone when a link is congested.

Command and state traffic share one priority, so a session's samples keep their order across topics:
lockstep relies on it (what a service sends before its tick-ack arrives before the tick that ack
releases), and so does an operator's reset followed by an injection. Safety traffic goes ahead of
both, which can only make it earlier. (Injections, the e-stop among them, therefore travel as
commands: the twin's e-stop holds the robot whatever their priority.)"""


class Topic(NamedTuple):
    """A topic: who publishes it, its name, the one message type it carries, and its traffic class."""

    service: str
    name: str
    type: Any
    traffic: Traffic = "command"

    def key(self, robot: str) -> str:
        return key(robot, self.service, self.name)

    @property
    def id(self) -> str:
        """``service/name``, how the deploy graph refers to a topic."""
        return f"{self.service}/{self.name}"


def health_topic(service: str) -> Topic:
    """Each process publishes its health here and answers queries on the same key."""
    return Topic(check_segment(service, "service"), "health", Health, "state")


def health_pattern(robot: str) -> str:
    """Every health key of one robot, for a single query that reaches all its services."""
    return f"{ROOT}/{check_segment(robot, 'robot')}/*/health"


def tick_ack_topic(service: str) -> Topic:
    """Each clocked service acknowledges lockstep ticks on its own topic."""
    return Topic(check_segment(service, "service"), "tick_ack", TickAck)


OBSERVED = Topic("twin", "observed", ObservedState, "state")
INJECTION_RESULT = Topic("twin", "injection_result", InjectionResult)
WORLD = Topic("twin", "world", WorldDescription, "state")
COMMAND_RESULT = Topic("twin", "command_result", CommandResult)
OUTCOME = Topic("twin", "outcome", Outcome)
GEOMETRY = Topic("twin", "geometry", RobotGeometry, "state")
PLAN = Topic("planner", "plan", Plan)
PLAN_FAILURE = Topic("planner", "plan_failure", PlanFailure)
PLAN_UPDATE = Topic("planner", "update", PlanUpdate)
POLICY_RESULT = Topic("planner", "policy_result", PolicyResult)
EXPECTED = Topic("executor", "expected", ExpectedState, "state")
STEP_EVENT = Topic("executor", "step_event", StepEvent)
JOINT_COMMAND = Topic("executor", "joint_command", JointTrajectorySegment)
GRIPPER_COMMAND = Topic("executor", "gripper_command", GripperCommand)
COMMAND_LEASE = Topic("executor", "lease", CommandLease, "safety")
MONITOR_COMMAND = Topic("executor", "monitor_command", MonitorCommand)
UPDATE_RESULT = Topic("executor", "update_result", PlanUpdateResult)
OPERATOR_REQUEST = Topic("executor", "operator_request", OperatorRequest)
PLAN_EVENT = Topic("executor", "plan_event", PlanEvent)
EXECUTOR_PLAN_REQUEST = Topic("executor", "plan_request", PlanRequest)
"""In ``between_steps`` mode the executor asks the planner for a new plan when preconditions fail."""
REACTION = Topic("reactivity", "reaction", ReactionRequest, "safety")
MONITOR_STATUS = Topic("reactivity", "monitor_status", MonitorStatus, "state")
REACTION_EVENT = Topic("reactivity", "event", ReactionEvent, "safety")
VERDICT = Topic("detector", "verdict", DetectorVerdict)
INJECTION = Topic("operator", "injection", Injection)
OPERATOR_ANSWER = Topic("operator", "answer", OperatorAnswer)
PLAN_REQUEST = Topic("operator", "plan_request", PlanRequest)
EPISODE = Topic("operator", "episode", EpisodeRequest)
OPERATOR_PLAN = Topic("operator", "plan", Plan)
"""A plan the operator hands the executor itself, not the planner's (a learned one: ``rtamp lfd run``);
executed and judged as one from the planner."""

TOPICS: dict[str, Topic] = {
    t.id: t
    for t in (
        OBSERVED,
        INJECTION_RESULT,
        WORLD,
        COMMAND_RESULT,
        OUTCOME,
        GEOMETRY,
        PLAN,
        PLAN_FAILURE,
        PLAN_UPDATE,
        POLICY_RESULT,
        EXPECTED,
        STEP_EVENT,
        JOINT_COMMAND,
        GRIPPER_COMMAND,
        COMMAND_LEASE,
        MONITOR_COMMAND,
        UPDATE_RESULT,
        OPERATOR_REQUEST,
        PLAN_EVENT,
        EXECUTOR_PLAN_REQUEST,
        REACTION,
        MONITOR_STATUS,
        REACTION_EVENT,
        VERDICT,
        INJECTION,
        OPERATOR_ANSWER,
        PLAN_REQUEST,
        EPISODE,
        OPERATOR_PLAN,
    )
}
"""Fixed topics by ``service/name``; per-service ``health`` and ``tick_ack`` come from functions."""


def topic_by_key(key_expr: str) -> Topic | None:
    """The catalogued topic a concrete key belongs to, whatever its robot."""
    parts = key_expr.split("/")
    if len(parts) != 4 or parts[0] != ROOT:
        return None
    service, name = parts[2], parts[3]
    if name == "health":
        return health_topic(service)
    if name == "tick_ack":
        return tick_ack_topic(service)
    return TOPICS.get(f"{service}/{name}")
