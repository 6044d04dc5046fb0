"""What every scene is made of: objects as data, a small MjSpec builder, and the compiled Scene.

A scene module lists its objects as :class:`SceneObject` constants (shapes,
sizes, poses, masses) and calls the builder; the same data later describes the
world to the planner (:meth:`SceneObject.describe`), so what the planner
collides against is what MuJoCo simulates.

World frame: the robot's arm origin is the world origin (x forward, z up), so
the reach figures of docs/architecture.md §8 apply unchanged; the table top is
:data:`TABLE_TOP_Z` below it. Every object's frame is at the centre of its
bounding box.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal, Protocol

import mujoco
import numpy as np

from common.messages import Fact, ObjectDescription, ObjectPart, Pose
from common.robot.description import RobotDescription, compile_spec
from common.robot.transforms import pose_from_arrays, quat_to_matrix

__all__ = [
    "GRANULAR",
    "IDENTITY",
    "ROBOT_BASE",
    "SOLID",
    "TABLE",
    "TABLE_TOP_Z",
    "OutcomeRule",
    "Part",
    "PlugLink",
    "Scene",
    "SceneBuilder",
    "SceneObject",
    "add_object",
    "compile_scene",
    "new_spec",
    "on_table",
]

Vec = tuple[float, float, float]
QuatT = tuple[float, float, float, float]
Shape = Literal["box", "cylinder", "sphere", "capsule"]
Mount = Literal["fixed", "free", "mocap"]

IDENTITY: QuatT = (1.0, 0.0, 0.0, 0.0)
ROBOT_BASE = Pose()
"""The robot root sits at the world origin."""
TABLE_TOP_Z = -0.335
"""Table top height relative to the arm origin (docs/architecture.md §8)."""
FLOOR_Z = TABLE_TOP_Z - 0.70
TIMESTEP_S = 0.002

SOLID = 1
"""Contact bit of the robot (the vendor model's default) and every scene object."""
GRANULAR = 2
"""Contact bit of granules: they touch scene objects and fingertips, not the arms' links."""

_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
}


@dataclass(frozen=True)
class Part:
    """One primitive geom of an object, posed in the object's frame (MuJoCo size convention)."""

    shape: Shape
    size: tuple[float, ...]
    pos: Vec = (0.0, 0.0, 0.0)
    quat: QuatT = IDENTITY

    def half_extents(self) -> np.ndarray:
        """Half extents (3,) of this part's own axis-aligned box, before its pose."""
        s = self.size
        match self.shape:
            case "box":
                return np.array(s[:3], dtype=float)
            case "sphere":
                return np.full(3, s[0])
            case "cylinder":
                return np.array([s[0], s[0], s[1]])
            case _:
                return np.array([s[0], s[0], s[0] + s[1]])


@dataclass(frozen=True)
class SceneObject:
    """A named body of a scene: its parts, start pose, how it is mounted, and its mass.

    ``mount`` is ``fixed`` (part of the world, never moves), ``free`` (a free
    joint: it falls, is pushed and grasped) or ``mocap`` (held in place by
    the world but relocatable by a fault injection, like a bolted socket).
    ``surface`` marks what objects can stand ``on``.
    """

    name: str
    parts: tuple[Part, ...]
    pos: Vec
    quat: QuatT = IDENTITY
    mount: Mount = "free"
    mass: float = 0.1
    surface: bool = False
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.65, 1.0)
    friction: Vec = (1.0, 0.005, 0.0001)

    @property
    def movable(self) -> bool:
        """Whether its pose can change (and so is observed)."""
        return self.mount != "fixed"

    def half_extents(self) -> np.ndarray:
        """Half extents (3,) of the axis-aligned box around every part, in the object frame."""
        corners = []
        for part in self.parts:
            rot, half = quat_to_matrix(part.quat), part.half_extents()
            reach = np.abs(rot) @ half
            corners += [np.asarray(part.pos) - reach, np.asarray(part.pos) + reach]
        points = np.array(corners)
        return np.maximum(np.abs(points.min(axis=0)), np.abs(points.max(axis=0)))

    def start_pose(self) -> Pose:
        return pose_from_arrays(self.pos, self.quat)

    def describe(self, pose: Pose) -> ObjectDescription:
        """The planner's view of this object at ``pose``; a compound's size is its bounding half extents."""
        common = {"name": self.name, "pose": pose, "movable": self.movable, "surface": self.surface}
        if len(self.parts) == 1 and self.parts[0].pos == (0.0, 0.0, 0.0) and self.parts[0].quat == IDENTITY:
            part = self.parts[0]
            return ObjectDescription(shape=part.shape, size=list(part.size), **common)
        parts = [
            ObjectPart(shape=p.shape, size=list(p.size), pose=pose_from_arrays(p.pos, p.quat))
            for p in self.parts
        ]
        return ObjectDescription(shape="compound", size=self.half_extents().tolist(), parts=parts, **common)


TABLE = SceneObject(
    name="table",
    parts=(Part("box", (0.30, 0.60, 0.02)),),
    pos=(0.45, 0.0, TABLE_TOP_Z - 0.02),
    mount="fixed",
    surface=True,
    rgba=(0.55, 0.42, 0.3, 1.0),
)
"""Table in front of the robot: x 0.15-0.75 m, y ±0.6 m, top at :data:`TABLE_TOP_Z`."""


def on_table(x: float, y: float, half_height: float) -> Vec:
    """Centre of an object of ``half_height`` standing on the table at (x, y)."""
    return (x, y, TABLE_TOP_Z + half_height)


@dataclass(frozen=True)
class PlugLink:
    """A plug held in its socket by the weld ``equality`` until the pull exceeds ``release_force_n``."""

    plug: str
    socket: str
    equality: str
    release_force_n: float
    hold_s: float = 0.01


class OutcomeRule(Protocol):
    """A scene's physical outcome: measures by name, and its success criterion."""

    names: tuple[str, ...]

    def measure(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]: ...

    def success(self, measures: Mapping[str, float]) -> bool: ...


@dataclass(frozen=True)
class Scene:
    """A compiled scene: the model, its named objects, its task, and how its outcome is judged.

    ``goal`` is what the scene asks for, as the facts a plan must reach
    (``poured(container, target)``): the task a planner is given for it.
    ``objects`` holds every named body (fixtures included) by name;
    ``granules`` are the body names of the pour scene's granules (not objects:
    too many to observe one by one); ``plugs`` the plug-socket links. An
    episode starts after ``settle_s`` of physics with the robot at home, so
    objects rest in contact (and granules lie still) at sim time 0.
    """

    name: str
    seed: int
    model: mujoco.MjModel
    objects: dict[str, SceneObject]
    outcome: OutcomeRule
    goal: tuple[Fact, ...]
    robot: RobotDescription | None = None
    granules: tuple[str, ...] = ()
    plugs: tuple[PlugLink, ...] = ()
    settle_s: float = 0.05

    @property
    def measures(self) -> tuple[str, ...]:
        """Names of the outcome measures this scene reports."""
        return self.outcome.names

    @property
    def surfaces(self) -> tuple[str, ...]:
        return tuple(n for n, o in self.objects.items() if o.surface)

    @property
    def movable(self) -> tuple[str, ...]:
        """Objects whose pose can change: what the observed state reports."""
        return tuple(n for n, o in self.objects.items() if o.movable)


SceneBuilder = Callable[[int, RobotDescription | None], Scene]
"""``build(seed, robot)``: a scene module's entry point; robot None builds the scene alone."""


def new_spec(name: str, *, solver: mujoco.mjtSolver = mujoco.mjtSolver.mjSOL_NEWTON) -> mujoco.MjSpec:
    """An empty world with the options grasping needs (docs/architecture.md §8), floor, light and table."""
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.option.timestep = TIMESTEP_S
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.solver = solver
    floor = spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(2.0, 2.0, 0.05))
    floor.pos = (0.0, 0.0, FLOOR_Z)
    floor.contype = floor.conaffinity = SOLID | GRANULAR
    spec.worldbody.add_light(
        pos=(0.3, 0.0, 1.5), dir=(0.0, 0.0, -1.0), type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    )
    add_object(spec, TABLE)
    return spec


def add_object(spec: mujoco.MjSpec, obj: SceneObject) -> mujoco.MjsBody:
    """Add ``obj`` as a body named after it, its parts as geoms ``<name>_<i>``."""
    body = spec.worldbody.add_body(name=obj.name, pos=obj.pos, quat=obj.quat, mocap=obj.mount == "mocap")
    if obj.mount == "free":
        body.add_freejoint(name=f"{obj.name}_free")
    volumes = np.array([np.prod(p.half_extents()) for p in obj.parts])
    for i, part in enumerate(obj.parts):
        geom = body.add_geom(
            name=f"{obj.name}_{i}",
            type=_GEOM_TYPES[part.shape],
            size=_padded(part.size),
            pos=part.pos,
            quat=part.quat,
            rgba=obj.rgba,
            friction=obj.friction,
        )
        geom.contype = geom.conaffinity = SOLID | GRANULAR
        if obj.mount == "free":
            geom.mass = obj.mass * volumes[i] / volumes.sum()
    return body


def _padded(size: tuple[float, ...]) -> list[float]:
    return [*size, *([0.0] * (3 - len(size)))]


def compile_scene(
    spec: mujoco.MjSpec, robot: RobotDescription | None, *, granular_fingers: bool = False
) -> mujoco.MjModel:
    """Attach the robot (if any) at :data:`ROBOT_BASE` and compile.

    ``granular_fingers`` lets granules touch the fingertips (and nothing else
    of the robot), which keeps the pour scene's contact count affordable.
    """
    if robot is not None:
        robot.attach_to(spec, ROBOT_BASE)
        if granular_fingers:
            for geom in _finger_geoms(spec, robot):
                geom.conaffinity |= GRANULAR
    return compile_spec(spec)


def _finger_geoms(spec: mujoco.MjSpec, robot: RobotDescription) -> list[mujoco.MjsGeom]:
    geoms = []
    for arm in robot.arms.values():
        for joint in arm.finger_joints:
            body = spec.joint(joint).parent
            geoms += [g for g in body.geoms if g.contype or g.conaffinity]
    return geoms
