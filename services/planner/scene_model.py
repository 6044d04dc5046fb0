"""The planner's collision world: the robot's own geoms and the observed objects, checked by Coal.

Everything lives in one Pinocchio ``GeometryModel`` (a copy of the robot's, from
:class:`~common.robot.Kinematics`), so one ``computeCollisions`` call poses and
checks it all. Objects of a :class:`~common.messages.WorldDescription` become
Coal primitives (a compound object one per part) fixed to the universe; an
attached object is re-parented to the hand's joint and moves with it.

Which pairs count is a policy on *owners* (an arm link, or an object), applied
by activating or deactivating Pinocchio's collision pairs:

- robot vs robot: links of different arms, and non-adjacent links of one arm,
  except the hand's own parts (jaws close on each other by design) and pairs
  already touching at the home pose (meshes that overlap at a joint);
- robot vs object: always, except the holding hand vs its held object, and a hand
  vs an object it was :meth:`SceneModel.allow`-ed to touch (the grasp);
- object vs object: only when one of them is held (a resting object touches its
  support; only held objects move), except allowed pairs (a held cup still on
  the table while it is lifted).

Configurations are Pinocchio ``q`` vectors (``kin.model.nq``,), see
:meth:`SceneModel.q_full`. Not thread-safe: one instance per thread.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping
from typing import NamedTuple

import coal
import msgspec
import numpy as np
import pinocchio as pin

from common.messages import ObjectDescription, ObjectPart, Pose, WorldDescription
from common.robot import Kinematics
from common.robot.transforms import IDENTITY, pose_to_matrix
from services.planner.errors import GeometryError, MalformedObjectError, UnknownBodyError

__all__ = ["Contact", "SceneModel", "coal_shape"]

_HAND_LINKS = ("ee_base_link", "ee_inner_finger", "ee_outer_finger")
_LAYOUT_CACHE_SIZE = 32
_SPARE_DATA = 4
"""Geometry data kept per layout for the next scenes (a few scenes of one layout live at once)."""
_BUILT: weakref.WeakKeyDictionary[Kinematics, dict[bytes, _Built]] = weakref.WeakKeyDictionary()
"""Per Kinematics, the geometry (objects and declared pairs) of each world layout seen so far.

Probing the self pairs and declaring ~1700 pairs costs most of a scene's build, and every
reaction request builds a scene of the same objects in new poses: a copy of the built
geometry with the poses set again is the same scene, pair for pair, in a fraction of the time."""


class Contact(NamedTuple):
    """Two named owners (a robot link or an object) and how far apart they are (m; <= 0 touching)."""

    a: str
    b: str
    distance_m: float

    def __str__(self) -> str:
        return f"{self.a} <-> {self.b} ({self.distance_m * 1000:.1f} mm)"


class _Owner(NamedTuple):
    """Who a geometry belongs to: an arm link (``arm`` set) or an object (``arm`` empty)."""

    name: str
    arm: str = ""
    hand: bool = False


class _Built(NamedTuple):
    """A world layout's geometry (robot and objects, every pair declared), its pairs' geometry ids,
    the robot's self pairs among them, and geometry with its data that scenes of this layout no
    longer use (creating the data for ~1700 pairs costs more than the rest of a scene; a scene takes
    a pair and gives it back when it is collected; the data refers to its own geometry, so they go
    together)."""

    geometry: pin.GeometryModel
    pairs: tuple[tuple[int, int], ...]
    self_pairs: list[tuple[int, int]]
    spare: list[tuple[pin.GeometryModel, pin.GeometryData]]


def coal_shape(shape: str, size: list[float]) -> coal.CollisionGeometry:
    """A Coal primitive from MuJoCo's size convention (half extents, radius + half length).

    A ``mesh`` object is described by its bounding half extents, so it becomes that box.
    """
    needed = {"box": 3, "mesh": 3, "sphere": 1, "cylinder": 2, "capsule": 2}
    if shape not in needed:
        raise MalformedObjectError(
            f"shape {shape!r} has no collision primitive; shapes: box, sphere, cylinder, capsule"
        )
    values = np.asarray(size, dtype=float)
    if len(values) < needed[shape] or not (np.all(np.isfinite(values)) and np.all(values > 0)):
        raise MalformedObjectError(
            f"a {shape} needs {needed[shape]} positive size values (MuJoCo's convention), got {list(size)}"
        )
    match shape:
        case "box" | "mesh":
            return coal.Box(*(2.0 * values[:3]))
        case "sphere":
            return coal.Sphere(values[0])
        case "cylinder":
            return coal.Cylinder(values[0], 2.0 * values[1])
        case _:
            return coal.Capsule(values[0], 2.0 * values[1])


class SceneModel:
    """Robot (both arms) and scene objects as one collision world; counts the checks it makes."""

    def __init__(
        self, kin: Kinematics, world: WorldDescription | None = None, *, margin_m: float = 0.0
    ) -> None:
        self.kin = kin
        self.model = kin.model
        self.data = kin.model.createData()
        self.geometry = kin.geometry.copy()
        self.margin_m = margin_m
        self.checks = 0
        self._owners = [self._robot_owner(g) for g in self.geometry.geometryObjects]
        self._objects: dict[str, list[int]] = {}
        self._locals: dict[str, list[pin.SE3]] = {}
        self._attached: dict[str, str] = {}
        self._allowed: set[frozenset[str]] = set()
        self._base_inv = pin.SE3(pose_to_matrix(kin.base)).inverse()
        objects = world.objects if world is not None else []
        built = _BUILT.setdefault(kin, {})
        layout = msgspec.msgpack.encode([(o.name, o.shape, o.size, o.parts) for o in objects])
        cached = built.get(layout)
        spare = cached.spare.pop() if cached is not None and cached.spare else (None, None)
        if cached is not None:
            self.geometry = spare[0] or cached.geometry.copy()
        for obj in objects:
            self._add_object(obj, reuse=cached is not None)
        if cached is None:
            self._declare_pairs()
            pairs = tuple((p.first, p.second) for p in self.geometry.collisionPairs)
            cached = _Built(self.geometry.copy(), pairs, self._self_pairs, [])
            if len(built) >= _LAYOUT_CACHE_SIZE:
                built.clear()
            built[layout] = cached
        self._pairs, self._self_pairs = cached.pairs, cached.self_pairs
        self._new_data(spare[1])
        weakref.finalize(self, _give_back, cached.spare, self.geometry, self.gdata)

    # -- configuration ---------------------------------------------------------------------------

    def q_full(self, joints: Mapping[str, float] | None = None) -> np.ndarray:
        """Pinocchio ``q`` from joint values by name; joints not named take the home pose."""
        return self.kin.q_vector(joints or {})

    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(self._objects)

    @property
    def attached(self) -> dict[str, str]:
        """Held objects and the arm holding each."""
        return dict(self._attached)

    # -- queries ---------------------------------------------------------------------------------

    def in_collision(self, q: np.ndarray) -> bool:
        """Whether any active pair touches (within ``margin_m``) at configuration ``q``."""
        self.checks += 1
        return bool(pin.computeCollisions(self.model, self.data, self._synced(), q, True))

    def collisions(self, q: np.ndarray) -> list[Contact]:
        """Every active pair of owners in contact at ``q``, deepest first (signed distance, m)."""
        self.checks += 1
        self._synced()
        pin.computeCollisions(self.model, self.data, self.geometry, self.gdata, q, False)
        deepest: dict[tuple[str, str], float] = {}
        for k, pair in enumerate(self.geometry.collisionPairs):
            if not self.gdata.activeCollisionPairs[k] or not self.gdata.collisionResults[k].isCollision():
                continue
            names = self._pair_names(pair.first, pair.second)
            distance = min(pin.computeDistance(self.geometry, self.gdata, k).min_distance, 0.0)
            deepest[names] = min(deepest.get(names, np.inf), distance)
        return sorted((Contact(a, b, d) for (a, b), d in deepest.items()), key=lambda c: c.distance_m)

    def nearest(self, q: np.ndarray, count: int = 1) -> list[Contact]:
        """The ``count`` closest active pairs of owners at ``q`` (for messages: what was nearly hit)."""
        self._synced()
        pin.computeDistances(self.model, self.data, self.geometry, self.gdata, q)
        closest: dict[tuple[str, str], float] = {}
        for k, pair in enumerate(self.geometry.collisionPairs):
            if not self.gdata.activeCollisionPairs[k]:
                continue
            names = self._pair_names(pair.first, pair.second)
            closest[names] = min(closest.get(names, np.inf), self.gdata.distanceResults[k].min_distance)
        ranked = sorted((Contact(a, b, d) for (a, b), d in closest.items()), key=lambda c: c.distance_m)
        return ranked[:count]

    def describe(self, q: np.ndarray) -> str:
        """What ``q`` collides with, or how close it came: for an error message."""
        hits = self.collisions(q)
        if hits:
            return "; ".join(str(c) for c in hits[:3])
        return "free; nearest " + "; ".join(str(c) for c in self.nearest(q))

    # -- changes ---------------------------------------------------------------------------------

    def set_pose(self, name: str, pose: Pose) -> None:
        """Move free object ``name`` to world ``pose`` (a held object follows its hand instead)."""
        if self._require(name) in self._attached:
            raise GeometryError(f"object {name!r} is held by {self._attached[name]!r}; detach it to move it")
        for gid, local in zip(self._objects[name], self._locals[name], strict=True):
            self.geometry.geometryObjects[gid].placement = self._world_to_root(pose) * local

    def attach(self, name: str, arm: str, q: np.ndarray, in_hand: Pose | None = None) -> None:
        """Make ``arm``'s hand hold object ``name``: from now on it moves with the hand.

        ``in_hand`` is the object's pose in the arm's grasp-site frame; None keeps
        the object where it is now relative to the hand at configuration ``q``.
        """
        self._require(name)
        joint, site = self._hand_joint(arm)
        pin.framesForwardKinematics(self.model, self.data, q)
        to_joint = self.data.oMi[joint].inverse()
        if in_hand is not None:
            site_world = self.data.oMi[joint] * self.model.frames[site].placement
            object_root = site_world * pin.SE3(pose_to_matrix(in_hand))
        for gid, local in zip(self._objects[name], self._locals[name], strict=True):
            geom = self.geometry.geometryObjects[gid]
            root = (
                self.data.oMi[geom.parentJoint] * geom.placement if in_hand is None else object_root * local
            )
            geom.parentJoint, geom.parentFrame = joint, site
            geom.placement = to_joint * root
        self._attached[name] = arm
        self._refresh_pairs()

    def detach(self, name: str, q: np.ndarray) -> None:
        """Let go of ``name``: it stays where the hand holds it at configuration ``q``."""
        if self._attached.pop(self._require(name), None) is None:
            raise GeometryError(f"object {name!r} is not held; held: {sorted(self._attached)}")
        pin.framesForwardKinematics(self.model, self.data, q)
        for gid in self._objects[name]:
            geom = self.geometry.geometryObjects[gid]
            geom.placement = self.data.oMi[geom.parentJoint] * geom.placement
            geom.parentJoint, geom.parentFrame = 0, 0
        self._refresh_pairs()

    def allow(self, a: str, b: str) -> None:
        """Let ``a`` touch ``b``: two objects, or an object and an arm's hand (``"left"`` / ``"right"``)."""
        self._allowed.add(frozenset((self._owner_name(a), self._owner_name(b))))
        self._refresh_pairs()

    def forbid(self, a: str, b: str) -> None:
        """Undo :meth:`allow`."""
        self._allowed.discard(frozenset((self._owner_name(a), self._owner_name(b))))
        self._refresh_pairs()

    # -- building --------------------------------------------------------------------------------

    def _robot_owner(self, geom: pin.GeometryObject) -> _Owner:
        link = self.model.frames[geom.parentFrame].name
        for side, arm in self.kin.description.arms.items():
            if link in arm.bodies:
                return _Owner(link, side, link.endswith(tuple(f"{side}_{h}" for h in _HAND_LINKS)))
        raise GeometryError(f"robot geometry {geom.name!r} is on {link!r}, which belongs to no arm")

    def _robot_pairs(self) -> list[tuple[int, int]]:
        """Self-collision pairs: candidates by the rules above, minus those touching at home."""
        robot = len(self.kin.geometry.geometryObjects)
        candidates = [(i, j) for i in range(robot) for j in range(i + 1, robot) if self._self_candidate(i, j)]
        probe = self.geometry.copy()
        probe.removeAllCollisionPairs()
        for i, j in candidates:
            probe.addCollisionPair(pin.CollisionPair(i, j))
        data = probe.createData()
        pin.computeCollisions(self.model, self.data, probe, data, self.q_full(), False)
        return [pair for k, pair in enumerate(candidates) if not data.collisionResults[k].isCollision()]

    def _self_candidate(self, i: int, j: int) -> bool:
        a, b = self._owners[i], self._owners[j]
        gi, gj = self.geometry.geometryObjects[i], self.geometry.geometryObjects[j]
        if a.arm != b.arm:
            return True
        if a.hand and b.hand:
            return False
        ji, jj = gi.parentJoint, gj.parentJoint
        return ji != jj and self.model.parents[ji] != jj and self.model.parents[jj] != ji

    def _add_object(self, obj: ObjectDescription, *, reuse: bool = False) -> None:
        """Add ``obj``'s parts at its pose; ``reuse``: the geometry has them already, only place them."""
        if obj.name in self._objects or obj.name in self.kin.description.arms:
            raise GeometryError(f"object name {obj.name!r} is used twice (or is an arm's name)")
        parts = obj.parts if obj.shape == "compound" else [ObjectPart(obj.shape, obj.size, IDENTITY)]
        if not parts:
            raise GeometryError(f"compound object {obj.name!r} lists no parts")
        root = self._world_to_root(obj.pose)
        ids, locals_ = [], []
        for k, part in enumerate(parts):
            local = pin.SE3(pose_to_matrix(part.pose))
            if reuse:
                ids.append(len(self._owners))
                geom = self.geometry.geometryObjects[ids[-1]]
                geom.parentJoint, geom.parentFrame, geom.placement = 0, 0, root * local
            else:
                try:
                    shape = coal_shape(part.shape, part.size)
                except MalformedObjectError as error:
                    raise MalformedObjectError(f"object {obj.name!r} (part {k}): {error}") from None
                geom = pin.GeometryObject(f"{obj.name}[{k}]", 0, 0, root * local, shape)
                ids.append(self.geometry.addGeometryObject(geom))
            locals_.append(local)
            self._owners.append(_Owner(obj.name))
        self._objects[obj.name] = ids
        self._locals[obj.name] = locals_

    def _declare_pairs(self) -> None:
        """Declare every pair that can ever matter; the policy then switches them on and off."""
        self.geometry.removeAllCollisionPairs()
        self._self_pairs = self._robot_pairs()
        for i, j in self._self_pairs:
            self.geometry.addCollisionPair(pin.CollisionPair(i, j))
        robot = range(len(self.kin.geometry.geometryObjects))
        object_ids = [gid for ids in self._objects.values() for gid in ids]
        for i in robot:
            for j in object_ids:
                self.geometry.addCollisionPair(pin.CollisionPair(i, j))
        for x, ids in enumerate(self._objects.values()):
            for other in list(self._objects.values())[x + 1 :]:
                for i in ids:
                    for j in other:
                        self.geometry.addCollisionPair(pin.CollisionPair(i, j))

    def _new_data(self, spare: pin.GeometryData | None = None) -> None:
        """The geometry's data (a spare one of the same layout, or new) with the margin, and the pair
        policy applied."""
        self.gdata = spare if spare is not None else self.geometry.createData()
        self.gdata.setSecurityMargins(
            self.geometry, np.full((self.geometry.ngeoms, self.geometry.ngeoms), self.margin_m)
        )
        self._refresh_pairs()

    def _refresh_pairs(self) -> None:
        """The pair policy or the geometry changed: apply it before the next query (a template changes
        allowances several times between two queries)."""
        self._broadphase = None

    def _synced(self) -> pin.BroadPhaseManager_DynamicAABBTreeCollisionManager:
        """The broad phase over the geometry as it now is, with the pair policy applied."""
        if self._broadphase is None:
            self._apply_pairs()
        return self._broadphase

    def _apply_pairs(self) -> None:
        """Apply the pair policy, and rebuild the broad phase (AABB tree) over the geometry as it now is."""
        for k, (i, j) in enumerate(self._pairs):
            if self._active(self._owners[i], self._owners[j]):
                self.gdata.activateCollisionPair(k)
            else:
                self.gdata.deactivateCollisionPair(k)
        self._broadphase = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(
            self.model, self.geometry, self.gdata
        )

    def _active(self, a: _Owner, b: _Owner) -> bool:
        if a.arm and b.arm:
            return True
        if a.arm or b.arm:
            link, obj = (a, b) if a.arm else (b, a)
            touching = (
                self._attached.get(obj.name) == link.arm or frozenset((obj.name, link.arm)) in self._allowed
            )
            return not (link.hand and touching)
        held = {self._attached.get(a.name), self._attached.get(b.name)} - {None}
        return bool(held) and frozenset((a.name, b.name)) not in self._allowed

    # -- helpers ---------------------------------------------------------------------------------

    def _pair_names(self, i: int, j: int) -> tuple[str, str]:
        return self._owners[i].name, self._owners[j].name

    def _world_to_root(self, pose: Pose) -> pin.SE3:
        return self._base_inv * pin.SE3(pose_to_matrix(pose))

    def _hand_joint(self, arm: str) -> tuple[int, int]:
        site = self.kin.description.arm(arm).ee_site
        frame = self.model.getFrameId(site)
        return self.model.frames[frame].parentJoint, frame

    def _require(self, name: str) -> str:
        if name not in self._objects:
            raise UnknownBodyError(
                f"no object {name!r} in the collision scene; objects: {sorted(self._objects)}"
            )
        return name

    def _owner_name(self, name: str) -> str:
        return name if name in self.kin.description.arms else self._require(name)


def _give_back(
    spare: list[tuple[pin.GeometryModel, pin.GeometryData]],
    geometry: pin.GeometryModel,
    data: pin.GeometryData,
) -> None:
    if len(spare) < _SPARE_DATA:
        spare.append((geometry, data))
