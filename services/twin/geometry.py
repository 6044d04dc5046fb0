"""The robot's shape for viewers: a few primitives per body, and where each body is.

A viewer (the recorder's Foxglove scene) has neither the MuJoCo model nor its
mesh files, and only msgspec contracts travel on the bus, so the robot is sent
as primitives. They are worked out once per model: each body's visual geoms
(those that collide with nothing; its colliding ones where it has none), a
mesh or ellipsoid reduced to its bounding box in the geom's own frame
(MuJoCo's ``geom_aabb``, tight because MuJoCo puts a mesh geom's frame on the
mesh's principal axes). A message then only reads the bodies' world poses.
"""

from __future__ import annotations

from collections.abc import Collection

import mujoco
import numpy as np

from common.messages import BodyGeom, BodyGeometry, Header, Rgba, RobotGeometry
from common.robot.transforms import pose_from_arrays, quat_rotate

__all__ = ["RobotBodies"]

_PRIMITIVES = {
    int(mujoco.mjtGeom.mjGEOM_BOX): ("box", 3),
    int(mujoco.mjtGeom.mjGEOM_SPHERE): ("sphere", 1),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): ("cylinder", 2),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): ("capsule", 2),
}
"""MuJoCo geom types (as ints: ``geom_type`` holds ints) sent as themselves, with how many sizes they use."""
_UNBOUNDED = {int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD)}
"""Geom types with no finite box to stand in for them; never part of a robot."""


class RobotBodies:
    """The robot's bodies of ``model``: every body but the world and those named in ``scene_bodies``."""

    def __init__(self, model: mujoco.MjModel, scene_bodies: Collection[str]) -> None:
        roots = set(scene_bodies)
        ids = [b for b in range(1, model.nbody) if model.body(int(model.body_rootid[b])).name not in roots]
        self.ids = np.array(ids, dtype=int)
        self.names = [model.body(b).name for b in ids]
        self.geoms = [_body_geoms(model, b) for b in ids]

    def geometry(self, data: mujoco.MjData, header: Header, robot: str) -> RobotGeometry:
        """Every body with its world pose in ``data`` now and its (cached) primitives."""
        positions, quats = data.xpos[self.ids], data.xquat[self.ids]
        bodies = [
            BodyGeometry(name=name, pose=pose_from_arrays(p, q), geoms=geoms)
            for name, p, q, geoms in zip(self.names, positions, quats, self.geoms, strict=True)
        ]
        return RobotGeometry(header=header, robot=robot, bodies=bodies)


def _body_geoms(model: mujoco.MjModel, body: int) -> list[BodyGeom]:
    """``body``'s visual geoms as primitives; its colliding ones if it has no visual geom."""
    first = int(model.body_geomadr[body])
    owned = range(first, first + int(model.body_geomnum[body])) if first >= 0 else range(0)
    ids = [g for g in owned if int(model.geom_type[g]) not in _UNBOUNDED]
    visual = [g for g in ids if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0]
    return [_geom(model, g) for g in visual or ids]


def _geom(model: mujoco.MjModel, geom: int) -> BodyGeom:
    """Geom ``geom`` as a primitive in its body's frame; other types as their bounding box."""
    pos, quat = model.geom_pos[geom], model.geom_quat[geom]
    material = model.geom_matid[geom]
    rgba = model.mat_rgba[material] if material >= 0 else model.geom_rgba[geom]
    colour = Rgba(*(round(float(c), 4) for c in rgba))  # float32 in the model
    kind = _PRIMITIVES.get(int(model.geom_type[geom]))
    if kind is not None:
        shape, n = kind
        size = model.geom_size[geom][:n].tolist()
        return BodyGeom(shape=shape, size=size, pose=pose_from_arrays(pos, quat), rgba=colour)
    centre, half = model.geom_aabb[geom][:3], model.geom_aabb[geom][3:]
    box_pose = pose_from_arrays(pos + quat_rotate(quat, centre), quat)
    return BodyGeom(shape="box", size=half.tolist(), pose=box_pose, rgba=colour)
