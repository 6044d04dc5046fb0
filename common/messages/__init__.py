"""Every wire contract of reactive-tamp, split by concern, and the registry of top-level types.

Services never define wire types of their own: a new contract goes here, into
the module of its concern, and into :data:`MESSAGE_TYPES` by being listed in
that module's ``__all__`` with a ``header`` field.
"""

from __future__ import annotations

import msgspec

from common.messages import base, detection, execution, plan, reactivity, service, world
from common.messages.base import Fact, Finite, Header, Pose, Quat, Vec3
from common.messages.detection import DetectorVerdict
from common.messages.execution import (
    PLAN_ENDS,
    CommandLease,
    ExpectedState,
    GripperCommand,
    InHand,
    JointTrajectorySegment,
    OperatorAnswer,
    OperatorRequest,
    PlanEvent,
    PlanUpdateResult,
    StepEvent,
    TickAck,
)
from common.messages.plan import (
    Action,
    GripperTarget,
    JointTrajectory,
    Plan,
    PlanFailure,
    PlanRequest,
    PlanUpdate,
    Step,
    TrajectoryPoint,
)
from common.messages.reactivity import (
    PLANNER_POLICIES,
    POLICIES,
    SEVERITY,
    MonitorCommand,
    MonitorInfo,
    MonitorStatus,
    Policy,
    PolicyResult,
    ReactionRequest,
    Trigger,
)
from common.messages.service import Health
from common.messages.world import (
    BodyGeom,
    BodyGeometry,
    CommandResult,
    CommandStatus,
    EpisodeRequest,
    Injection,
    InjectionKind,
    InjectionResult,
    JointState,
    MoveObject,
    ObjectDescription,
    ObjectInHandOffset,
    ObjectPart,
    ObservedState,
    Outcome,
    PerceptionBias,
    Rgba,
    RobotGeometry,
    SetEStop,
    SetNoise,
    SetReleaseForce,
    WorldDescription,
)

__all__ = [
    "MESSAGE_TYPES",
    "PLANNER_POLICIES",
    "PLAN_ENDS",
    "POLICIES",
    "SEVERITY",
    "Action",
    "BodyGeom",
    "BodyGeometry",
    "CommandLease",
    "CommandResult",
    "CommandStatus",
    "DetectorVerdict",
    "EpisodeRequest",
    "ExpectedState",
    "Fact",
    "Finite",
    "GripperCommand",
    "GripperTarget",
    "Header",
    "Health",
    "InHand",
    "Injection",
    "InjectionKind",
    "InjectionResult",
    "JointState",
    "JointTrajectory",
    "JointTrajectorySegment",
    "MonitorCommand",
    "MonitorInfo",
    "MonitorStatus",
    "MoveObject",
    "ObjectDescription",
    "ObjectInHandOffset",
    "ObjectPart",
    "ObservedState",
    "OperatorAnswer",
    "OperatorRequest",
    "Outcome",
    "PerceptionBias",
    "Plan",
    "PlanEvent",
    "PlanFailure",
    "PlanRequest",
    "PlanUpdate",
    "PlanUpdateResult",
    "Policy",
    "PolicyResult",
    "Pose",
    "Quat",
    "ReactionRequest",
    "Rgba",
    "RobotGeometry",
    "SetEStop",
    "SetNoise",
    "SetReleaseForce",
    "Step",
    "StepEvent",
    "TickAck",
    "TrajectoryPoint",
    "Trigger",
    "Vec3",
    "WorldDescription",
]


def _top_level_types() -> dict[str, type[msgspec.Struct]]:
    """Structs with a ``header`` are what travels on a topic; key them by type name."""
    found: dict[str, type[msgspec.Struct]] = {}
    for module in (base, world, plan, execution, reactivity, detection, service):
        for name in module.__all__:
            obj = getattr(module, name)
            is_struct = isinstance(obj, type) and issubclass(obj, msgspec.Struct)
            if is_struct and "header" in obj.__struct_fields__:
                found[obj.__name__] = obj
    return found


MESSAGE_TYPES: dict[str, type[msgspec.Struct]] = _top_level_types()
"""Type name (as carried in the zenoh encoding schema) -> Struct, for decoding any sample."""
