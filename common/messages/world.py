"""What the twin observes and what can be done to it: observed state and fault injection."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from common.messages.base import Fact, Finite, Header, Pose, Vec3

__all__ = [
    "Injection",
    "InjectionResult",
    "JointState",
    "MoveObject",
    "ObjectInHandOffset",
    "ObservedState",
    "PerceptionBias",
    "SetEStop",
    "SetReleaseForce",
]


class JointState(msgspec.Struct, frozen=True):
    """Joint readings, one entry per name, in the robot model's q order."""

    names: list[str] = []
    positions: list[Finite] = []
    velocities: list[Finite] = []
    efforts: list[Finite] = []

    def __post_init__(self) -> None:
        n = len(self.names)
        for field in ("positions", "velocities", "efforts"):
            got = len(getattr(self, field))
            if got not in (0, n):
                raise ValueError(f"JointState.{field} has {got} entries for {n} joint names")


class ObservedState(msgspec.Struct, frozen=True):
    """The world as the twin sees it at one sim instant: geometric and symbolic.

    ``objects`` and ``end_effectors`` map a name to its pose in the world frame.
    ``tracking_error`` maps an arm to the norm of its commanded minus measured
    joint positions (rad). ``facts`` are the symbolic facts derived from physics
    (``bound``, ``on``, ``connected``, ...); a fact absent from the list is false.
    """

    header: Header
    joints: JointState = JointState()
    objects: dict[str, Pose] = {}
    end_effectors: dict[str, Pose] = {}
    tracking_error: dict[str, Finite] = {}
    facts: list[Fact] = []
    estop: bool = False


class ObjectInHandOffset(msgspec.Struct, frozen=True, tag=True):
    """Displace a grasped object inside the hand by ``offset`` (hand frame)."""

    object: str
    offset: Pose


class PerceptionBias(msgspec.Struct, frozen=True, tag=True):
    """Bias what is *observed* of an object's pose without moving it (a perception error)."""

    object: str
    offset: Pose


class MoveObject(msgspec.Struct, frozen=True, tag=True):
    """Teleport an object to a new world pose, or shift it by ``delta`` when ``pose`` is None."""

    object: str
    pose: Pose | None = None
    delta: Vec3 | None = None


class SetEStop(msgspec.Struct, frozen=True, tag=True):
    """Press (``True``) or release (``False``) the emergency stop."""

    pressed: bool


class SetReleaseForce(msgspec.Struct, frozen=True, tag=True):
    """Change the pull force (N) at which the plug leaves its socket."""

    plug: str
    force_n: Annotated[float, msgspec.Meta(gt=0, le=1e6)]


InjectionKind = ObjectInHandOffset | PerceptionBias | MoveObject | SetEStop | SetReleaseForce


class Injection(msgspec.Struct, frozen=True):
    """A fault to inject into the twin, answered by an :class:`InjectionResult`."""

    header: Header
    request_id: str
    fault: InjectionKind


class InjectionResult(msgspec.Struct, frozen=True):
    """The twin's answer to an :class:`Injection`: applied, or refused with why."""

    header: Header
    request_id: str
    status: Literal["applied", "refused"]
    reason: str = ""
