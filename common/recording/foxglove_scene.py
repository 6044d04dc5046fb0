"""The 3D panel's entities: the scene's objects with their shapes, the end effectors, the robot.

Every entity is locked to a frame that transforms move (an object's name,
``ee/<side>``, ``body/<body>``), so it is sent once and follows its frame with
no new update; fixed objects get a frame too, at their described pose. Shapes
follow MuJoCo's size convention on the wire (half extents, radii, half
heights) and become Foxglove primitives here, which take full sizes; Foxglove
has no capsule, so one is drawn as a cylinder with a sphere at each end.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from foxglove.messages import Pose as FoxglovePose
from foxglove.messages import Quaternion as FoxgloveQuaternion

from common.messages import ObjectDescription, Pose, RobotGeometry
from common.recording.foxglove_view import ee_frame, timestamp

__all__ = ["body_frame", "body_frames", "objects_scene", "primitives", "robot_scene"]

_OBJECT_SIZE = 0.05
_EE_SIZE = 0.03
_OBJECT_COLOR = Color(r=0.2, g=0.5, b=0.9, a=0.8)
_FIXTURE_COLOR = Color(r=0.55, g=0.45, b=0.35, a=0.6)
_EE_COLOR = Color(r=0.9, g=0.5, b=0.1, a=0.9)
_IDENTITY = Pose()

Primitives = dict[str, list]
"""Primitive lists by :class:`SceneEntity` field (``cubes``, ``spheres``, ``cylinders``)."""


def body_frame(name: str) -> str:
    """Robot body frames live under ``body/`` so they never clash with an object's name."""
    return f"body/{name}"


def body_frames(geometry: RobotGeometry) -> dict[str, Pose]:
    """The world pose of every robot body's frame."""
    return {body_frame(b.name): b.pose for b in geometry.bodies}


def _pose(pose: Pose, lift: float = 0.0) -> FoxglovePose:
    """``pose``, moved ``lift`` along its own z axis (a capsule's end caps)."""
    p, q = pose.position, pose.orientation
    z_axis = (2 * (q.x * q.z + q.w * q.y), 2 * (q.y * q.z - q.w * q.x), 1 - 2 * (q.x * q.x + q.y * q.y))
    x, y, z = (c + lift * a for c, a in zip((p.x, p.y, p.z), z_axis, strict=True))
    return FoxglovePose(
        position=Vector3(x=x, y=y, z=z), orientation=FoxgloveQuaternion(x=q.x, y=q.y, z=q.z, w=q.w)
    )


def primitives(shape: str, size: Sequence[float], pose: Pose, color: Color) -> Primitives:
    """Foxglove primitives for one MuJoCo-sized shape at ``pose``; an unknown shape is its size as a box."""
    match shape:
        case "sphere":
            d = 2 * size[0]
            return {"spheres": [SpherePrimitive(pose=_pose(pose), size=Vector3(x=d, y=d, z=d), color=color)]}
        case "cylinder" | "capsule":
            d, length = 2 * size[0], 2 * size[1]
            out: Primitives = {
                "cylinders": [
                    CylinderPrimitive(
                        pose=_pose(pose),
                        size=Vector3(x=d, y=d, z=length),
                        bottom_scale=1.0,
                        top_scale=1.0,
                        color=color,
                    )
                ]
            }
            if shape == "capsule":
                caps = [_pose(pose, end * size[1]) for end in (-1.0, 1.0)]
                out["spheres"] = [
                    SpherePrimitive(pose=c, size=Vector3(x=d, y=d, z=d), color=color) for c in caps
                ]
            return out
    x, y, z = (2 * s for s in (*size, 0.0, 0.0, 0.0)[:3])
    return {"cubes": [CubePrimitive(pose=_pose(pose), size=Vector3(x=x, y=y, z=z), color=color)]}


def _merge(parts: Iterable[Primitives]) -> Primitives:
    merged: Primitives = {}
    for part in parts:
        for field, items in part.items():
            merged.setdefault(field, []).extend(items)
    return merged


def _label(text: str) -> TextPrimitive:
    return TextPrimitive(billboard=True, font_size=14.0, scale_invariant=True, text=text)


def _entity(frame: str, stamp: Timestamp, shapes: Primitives, label: bool = True) -> SceneEntity:
    texts = [_label(frame)] if label else []
    return SceneEntity(timestamp=stamp, frame_id=frame, id=frame, frame_locked=True, texts=texts, **shapes)


def _object_shapes(obj: ObjectDescription | None) -> Primitives:
    """An object's primitives in its own frame; one observed but not (yet) described is a small cube."""
    if obj is None:
        half = _OBJECT_SIZE / 2
        return primitives("box", (half, half, half), _IDENTITY, _OBJECT_COLOR)
    color = _OBJECT_COLOR if obj.movable else _FIXTURE_COLOR
    if obj.shape == "compound":
        return _merge(primitives(p.shape, p.size, p.pose, color) for p in obj.parts)
    return primitives(obj.shape, obj.size, _IDENTITY, color)


def objects_scene(
    objects: Mapping[str, ObjectDescription | None], end_effectors: Iterable[str], log_time_ns: int
) -> SceneUpdate:
    """The whole object scene: what was shown on the channel before is deleted, so a new scene replaces it."""
    stamp = timestamp(log_time_ns)
    entities = [_entity(name, stamp, _object_shapes(obj)) for name, obj in objects.items()]
    size = Vector3(x=_EE_SIZE, y=_EE_SIZE, z=_EE_SIZE)
    entities += [
        _entity(ee_frame(name), stamp, {"spheres": [SpherePrimitive(size=size, color=_EE_COLOR)]})
        for name in end_effectors
    ]
    clear = SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)
    return SceneUpdate(deletions=[clear], entities=entities)


def robot_scene(geometry: RobotGeometry, log_time_ns: int) -> SceneUpdate:
    """One entity per robot body, its primitives in its ``body/<name>`` frame, in the geoms' colours."""
    stamp = timestamp(log_time_ns)
    entities = []
    for body in geometry.bodies:
        shapes = _merge(
            primitives(g.shape, g.size, g.pose, Color(r=g.rgba.r, g=g.rgba.g, b=g.rgba.b, a=g.rgba.a))
            for g in body.geoms
        )
        entities.append(_entity(body_frame(body.name), stamp, shapes, label=False))
    clear = SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)
    return SceneUpdate(deletions=[clear], entities=entities)
