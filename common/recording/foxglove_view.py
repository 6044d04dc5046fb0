"""What Foxglove's own panels show of the traffic: frames, a 3D scene, and a log.

The recorder derives these well-known messages from the wire messages it
records, so a recording opens in Foxglove with the robot, the objects and the
end effectors in the 3D panel (their entities: :mod:`.foxglove_scene`) and the
events that matter (steps, reactions, health changes) in the Log panel. They
are stamped with the time they are logged at, the clock Foxglove plays back
on; sim time stays in each recorded message's header.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import msgspec
from foxglove.messages import (
    FrameTransform,
    FrameTransforms,
    Log,
    LogLevel,
    Quaternion,
    Timestamp,
    Vector3,
)

from common.messages import (
    Health,
    InjectionResult,
    ObservedState,
    PlanUpdateResult,
    PolicyResult,
    Pose,
    ReactionRequest,
    StepEvent,
)

__all__ = [
    "WORLD_FRAME",
    "LogLine",
    "ee_frame",
    "log_line",
    "log_message",
    "state_frames",
    "timestamp",
    "transforms_of",
]

WORLD_FRAME = "world"


class LogLine(NamedTuple):
    """One line of the Foxglove log: a level, who said it, and what."""

    level: LogLevel
    name: str
    text: str


def timestamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def ee_frame(name: str) -> str:
    """End-effector frames live under ``ee/`` so they never clash with an object's name."""
    return f"ee/{name}"


def _transform(child: str, pose: Pose, stamp: Timestamp) -> FrameTransform:
    p, q = pose.position, pose.orientation
    return FrameTransform(
        timestamp=stamp,
        parent_frame_id=WORLD_FRAME,
        child_frame_id=child,
        translation=Vector3(x=p.x, y=p.y, z=p.z),
        rotation=Quaternion(x=q.x, y=q.y, z=q.z, w=q.w),
    )


def state_frames(state: ObservedState) -> dict[str, Pose]:
    """The world pose of every observed object's frame and every ``ee/<end effector>`` frame."""
    return {**state.objects, **{ee_frame(name): pose for name, pose in state.end_effectors.items()}}


def transforms_of(frames: Mapping[str, Pose], log_time_ns: int) -> FrameTransforms:
    """World-to-frame transforms of ``frames`` (frame name to its world pose)."""
    stamp = timestamp(log_time_ns)
    return FrameTransforms(transforms=[_transform(name, pose, stamp) for name, pose in frames.items()])


def _step(msg: StepEvent) -> LogLine:
    level = LogLevel.Warning if msg.event in ("preempted", "failed") else LogLevel.Info
    why = f": {msg.reason}" if msg.reason else ""
    return LogLine(level, "executor", f"step {msg.step_id} of {msg.action_id} {msg.event}{why}")


def _reaction(msg: ReactionRequest) -> LogLine:
    rts = ", ".join(sorted({t.rt for t in msg.triggers})) or "no trigger"
    return LogLine(LogLevel.Warning, "reactivity", f"reaction {msg.policy} ({rts}) attempt {msg.attempt}")


def _answer(name: str, status: str, ok: str, what: str, reason: str) -> LogLine:
    level = LogLevel.Info if status == ok else LogLevel.Warning
    why = f": {reason}" if reason else ""
    return LogLine(level, name, f"{what} {status}{why}")


def _health(msg: Health) -> LogLine:
    level = LogLevel.Warning if msg.state == "degraded" else LogLevel.Info
    why = f": {msg.reason}" if msg.reason else ""
    return LogLine(level, msg.service, f"{msg.service} is {msg.state}{why}")


def log_line(msg: msgspec.Struct) -> LogLine | None:
    """The log line an event message deserves, or None for state streams and commands."""
    match msg:
        case StepEvent():
            return _step(msg)
        case ReactionRequest():
            return _reaction(msg)
        case PolicyResult():
            return _answer("planner", msg.status, "applied", f"policy {msg.policy}", msg.reason)
        case PlanUpdateResult():
            return _answer("executor", msg.status, "applied", f"plan update {msg.revision}", msg.reason)
        case InjectionResult():
            return _answer("twin", msg.status, "applied", f"injection {msg.request_id}", msg.reason)
        case Health():
            return _health(msg)
    return None


def log_message(line: LogLine, log_time_ns: int) -> Log:
    """The Foxglove ``Log`` record of ``line``."""
    return Log(timestamp=timestamp(log_time_ns), level=line.level, name=line.name, message=line.text)
