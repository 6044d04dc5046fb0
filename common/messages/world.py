"""What the twin observes and what can be done to it: observed state and fault injection."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from common.messages.base import Fact, Finite, Header, NonNegInt, Pose, Vec3

__all__ = [
    "BodyGeom",
    "BodyGeometry",
    "CommandResult",
    "CommandStatus",
    "EpisodeRequest",
    "Injection",
    "InjectionKind",
    "InjectionResult",
    "JointState",
    "MoveObject",
    "ObjectDescription",
    "ObjectInHandOffset",
    "ObjectPart",
    "ObservedState",
    "Outcome",
    "PerceptionBias",
    "Rgba",
    "RobotGeometry",
    "SetEStop",
    "SetNoise",
    "SetReleaseForce",
    "WorldDescription",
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
    ``tracking_error`` maps an arm to the distance (m) between its commanded
    and its measured end-effector position. ``facts`` are the symbolic facts derived from physics
    (``bound``, ``on``, ``connected``, ...); a fact absent from the list is false.
    ``estop`` is the emergency stop pressed: the robot then follows no command.
    ``estop_releases`` counts its releases in this episode; after one, ``armed``
    is false until a command names that release (its ``rearm``).
    """

    header: Header
    joints: JointState = JointState()
    objects: dict[str, Pose] = {}
    end_effectors: dict[str, Pose] = {}
    tracking_error: dict[str, Finite] = {}
    facts: list[Fact] = []
    estop: bool = False
    estop_releases: NonNegInt = 0
    armed: bool = True


class ObjectInHandOffset(msgspec.Struct, frozen=True, tag=True):
    """Displace a grasped object inside the hand by ``offset`` (hand frame)."""

    object: str
    offset: Pose


class PerceptionBias(msgspec.Struct, frozen=True, tag=True):
    """Bias what is *observed* of an object's pose without moving it (a perception error)."""

    object: str
    offset: Pose


class MoveObject(msgspec.Struct, frozen=True, tag=True):
    """Move an object to a world pose, or shift it by ``delta`` when ``pose`` is None.

    ``slide_s`` of 0 teleports; above 0 the object slides there over that much sim time.
    """

    object: str
    pose: Pose | None = None
    delta: Vec3 | None = None
    slide_s: Annotated[float, msgspec.Meta(ge=0, le=60)] = 0.0


class SetEStop(msgspec.Struct, frozen=True, tag=True):
    """Press (``True``) or release (``False``) the emergency stop."""

    pressed: bool


class SetReleaseForce(msgspec.Struct, frozen=True, tag=True):
    """Change the pull force (N) at which the plug leaves its socket."""

    plug: str
    force_n: Annotated[float, msgspec.Meta(gt=0, le=1e6)]


class SetNoise(msgspec.Struct, frozen=True, tag=True):
    """Set the observation noise (standard deviations); zeros turn it off."""

    position_m: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.0
    orientation_rad: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.0
    joint_rad: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.0


InjectionKind = ObjectInHandOffset | PerceptionBias | MoveObject | SetEStop | SetReleaseForce | SetNoise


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


SIZES = {"box": 3, "cylinder": 2, "sphere": 1, "capsule": 2, "mesh": 3, "compound": 3}
"""How many numbers a shape's ``size`` holds (MuJoCo's convention; a mesh or compound: its bounding box's
half extents)."""


def check_size(shape: str, size: list[float], what: str) -> None:
    """ValueError (a decode error on the wire) unless ``size`` has ``shape``'s count of numbers, none
    negative."""
    count = SIZES.get(shape)  # an unknown shape is refused by its Literal on the wire
    if count is not None and len(size) != count:
        raise ValueError(f"{what}: a {shape} has {count} size numbers, got {len(size)}: {size}")
    if size and min(size) < 0:
        raise ValueError(f"{what}: sizes cannot be negative, got {size}")


class ObjectPart(msgspec.Struct, frozen=True):
    """A primitive geom of a compound object, posed in the object's frame."""

    shape: Literal["box", "cylinder", "sphere", "capsule"]
    size: list[Finite]
    pose: Pose

    def __post_init__(self) -> None:
        check_size(self.shape, self.size, "ObjectPart.size")


class ObjectDescription(msgspec.Struct, frozen=True):
    """One body of the world as the planner needs it for its collision scene.

    ``size`` follows MuJoCo's geom size convention for ``shape`` (box: half
    extents; cylinder: radius, half height; sphere: radius). ``parts`` lists the
    extra geoms of a compound object (a receptacle's walls), in the object frame.
    """

    name: str
    shape: Literal["box", "cylinder", "sphere", "capsule", "mesh", "compound"]
    size: list[Finite]
    pose: Pose
    movable: bool = True
    surface: bool = False
    parts: list[ObjectPart] = []

    def __post_init__(self) -> None:
        check_size(self.shape, self.size, f"ObjectDescription {self.name!r} size")


class WorldDescription(msgspec.Struct, frozen=True):
    """Shapes, sizes and poses of everything in the scene; published on change and once a second."""

    header: Header
    scene: str
    seed: int
    robot: str
    objects: list[ObjectDescription] = []


CommandStatus = Literal["accepted", "refused", "held"]


class CommandResult(msgspec.Struct, frozen=True):
    """The twin's answer to a command it did not follow (or, on request, accepted): the robot holds.

    ``refused``: the command itself was wrong (a joint out of its limits, an unknown gripper);
    ``held``: the command may be right, but the robot follows none now (the e-stop is pressed,
    or it was released and no command has re-armed the robot yet).
    """

    header: Header
    command_id: str
    status: CommandStatus
    reason: str = ""


class EpisodeRequest(msgspec.Struct, frozen=True):
    """Reset the episode (optionally to another scene or seed) or ask for the outcome so far."""

    header: Header
    request_id: str
    action: Literal["reset", "outcome"]
    scene: str = ""
    seed: NonNegInt | None = None


class Outcome(msgspec.Struct, frozen=True):
    """What physically happened in an episode, measured in the twin.

    ``measures`` holds the scene's figures by name (``granules_in_target``,
    ``granules_spilled``, ``bottle_upright``, ``bottle_coaster_distance_m``,
    ``plug_disconnected``, ...); ``success`` applies the scene's criterion.
    """

    header: Header
    scene: str
    seed: int
    episode: int
    success: bool
    measures: dict[str, Finite] = {}
    elapsed_ns: int = 0
    request_id: str = ""
    final: bool = False


Unit = Annotated[float, msgspec.Meta(ge=0, le=1)]


class Rgba(msgspec.Struct, frozen=True, array_like=True):
    """A colour with opacity, each channel 0..1, encoded as ``[r, g, b, a]``."""

    r: Unit = 0.5
    g: Unit = 0.5
    b: Unit = 0.5
    a: Unit = 1.0


class BodyGeom(msgspec.Struct, frozen=True):
    """One primitive of a robot body, posed in the body's frame (MuJoCo size convention, as ObjectPart).

    The twin reduces a mesh to its bounding box in the mesh's own frame, so a
    viewer needs no mesh files; ``rgba`` is the geom's colour (its material's).
    """

    shape: Literal["box", "cylinder", "sphere", "capsule"]
    size: list[Finite]
    pose: Pose
    rgba: Rgba = Rgba()

    def __post_init__(self) -> None:
        check_size(self.shape, self.size, "BodyGeom.size")


class BodyGeometry(msgspec.Struct, frozen=True):
    """A robot body: its world ``pose`` now, and its primitives in its own frame."""

    name: str
    pose: Pose
    geoms: list[BodyGeom] = []


class RobotGeometry(msgspec.Struct, frozen=True):
    """The robot's shape and where each of its bodies is, for viewers (the recorder's 3D scene).

    Every body of the robot model is listed, in model order; poses are the
    twin's ground truth (no noise, no bias, no latency). The geoms never change
    for a model; only the poses do.
    """

    header: Header
    robot: str
    bodies: list[BodyGeometry] = []
