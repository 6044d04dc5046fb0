"""The planner's collision world: the robot's own geoms and the observed objects, checked by Coal.

Everything lives in one Pinocchio ``GeometryModel`` (a copy of the robot's, from
:class:`~common.robot.Kinematics`; and its hull copy, below), so one
``computeCollisions`` call poses and checks it all. Objects of a
:class:`~common.messages.WorldDescription` become Coal primitives (a compound
object one per part) fixed to the universe; an attached object is re-parented
to the hand's joint and moves with it.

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

A second copy of the geometry, with each robot mesh replaced by its convex hull,
answers :meth:`SceneModel.in_collision` first: a hull contains its mesh, so hulls
apart prove the meshes apart, and only when hulls touch do the meshes decide.
Convex hulls are quick for GJK where two meshes' bounding-volume trees are not
(neighbouring links, close but nested, a dozen millimetres apart): four times
fewer microseconds per check at the random configurations a search samples, a
fifth fewer along a pour, a little more where only far pairs meet. Contacts and
distances (:meth:`SceneModel.collisions`, :meth:`SceneModel.nearest`) are the
meshes'.

Configurations are Pinocchio ``q`` vectors (``kin.model.nq``,), see
:meth:`SceneModel.q_full`. Not thread-safe: one instance per thread.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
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
_MASK_CACHE_SIZE = 128
"""Pair activations kept per layout, one per state (what is held, what may touch, which joints a path
moves) met so far."""
_HULLS: weakref.WeakKeyDictionary[Kinematics, dict[int, coal.ConvexBase]] = weakref.WeakKeyDictionary()
"""Per Kinematics, the convex hull of each robot mesh, by geometry id (built once, some 25 ms)."""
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


class _Models(NamedTuple):
    """What a scene checks with: the exact geometry (robot meshes) and the hull copy, each with its
    data and broad phase (which refer to their geometry, so they go together), and the kinematics'
    data. Made once per layout and handed from scene to scene: creating the data of ~1700 pairs
    costs more than the rest of a scene. A broad phase holds no state of the pair policy or of the
    poses (it reads both from the data at every query), so it serves every scene it is handed to."""

    geometry: pin.GeometryModel
    gdata: pin.GeometryData
    hulls: pin.GeometryModel
    hull_data: pin.GeometryData
    phases: tuple[pin.BroadPhaseManager_NaiveCollisionManager, pin.BroadPhaseManager_NaiveCollisionManager]
    data: pin.Data

    @classmethod
    def new(cls, model: pin.Model, geometry: pin.GeometryModel, hulls: pin.GeometryModel) -> _Models:
        """Models over copies of a layout's geometries.

        The naive broad phase (every pair of bounding boxes) beats an AABB tree on a scene of some
        60 geometries: it has no tree to refit after every move (a third less per check along a path,
        a tenth at random configurations); it only decides which pairs reach the exact test."""
        geometry, hulls = geometry.copy(), hulls.copy()
        gdata, hull_data = geometry.createData(), hulls.createData()
        phases = (
            pin.BroadPhaseManager_NaiveCollisionManager(model, geometry, gdata),
            pin.BroadPhaseManager_NaiveCollisionManager(model, hulls, hull_data),
        )
        return cls(geometry, gdata, hulls, hull_data, phases, model.createData())


class _Built(NamedTuple):
    """A world layout's geometry (robot and objects, every pair declared; exact and with hulls), its
    pairs' geometry ids, the robot's self pairs among them, and models that scenes of this layout no
    longer use (a scene takes a spare and gives it back when it is collected).

    ``masks``: the pair policy's activations per state met so far (:meth:`SceneModel._mask`): a
    template and every reaction replay the same few states, and deciding ~1700 pairs in Python costs
    a millisecond each time. ``owners``, ``objects``, ``locals``: each geometry's owner, each
    object's geometry ids and their poses in the object's frame (read only once built)."""

    geometry: pin.GeometryModel
    hulls: pin.GeometryModel
    pairs: tuple[tuple[int, int], ...]
    self_pairs: list[tuple[int, int]]
    spare: list[_Models]
    masks: dict[tuple[frozenset, frozenset, tuple[int, ...]], np.ndarray]
    owners: list[_Owner]
    objects: dict[str, list[int]]
    locals: dict[str, list[pin.SE3]]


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
        self.margin_m = margin_m
        self.checks = 0
        self._attached: dict[str, str] = {}
        self._allowed: set[frozenset[str]] = set()
        self._base_inv = pin.SE3(pose_to_matrix(kin.base)).inverse()
        objects = world.objects if world is not None else []
        built = _BUILT.setdefault(kin, {})
        layout = msgspec.msgpack.encode([(o.name, o.shape, o.size, o.parts) for o in objects])
        cached = built.get(layout)
        if cached is None:
            cached = self._build(objects)
            if len(built) >= _LAYOUT_CACHE_SIZE:
                built.clear()
            built[layout] = cached
        models = (
            cached.spare.pop() if cached.spare else _Models.new(self.model, cached.geometry, cached.hulls)
        )
        self.geometry, self.gdata, self._hulls, self._hull_data, self._phases, self.data = models
        self._owners, self._objects, self._locals = cached.owners, cached.objects, cached.locals
        self._pairs, self._self_pairs, self._masks = cached.pairs, cached.self_pairs, cached.masks
        for obj in objects:
            self._place(obj.name, obj.pose)
        margins = np.full((self.geometry.ngeoms, self.geometry.ngeoms), self.margin_m)
        self.gdata.setSecurityMargins(self.geometry, margins)
        self._hull_data.setSecurityMargins(self._hulls, margins)
        self._refresh_pairs()
        weakref.finalize(self, _give_back, cached.spare, models)

    def _build(self, objects: list[ObjectDescription]) -> _Built:
        """A new layout: the objects added to the robot's geometry and every pair declared."""
        self.data = self.model.createData()
        self.geometry = self.kin.geometry.copy()
        self._owners = [self._robot_owner(g) for g in self.geometry.geometryObjects]
        self._objects: dict[str, list[int]] = {}
        self._locals: dict[str, list[pin.SE3]] = {}
        for obj in objects:
            self._add_object(obj)
        self._declare_pairs()
        pairs = tuple((p.first, p.second) for p in self.geometry.collisionPairs)
        hulls = self.geometry.copy()
        for gid, hull in _robot_hulls(self.kin).items():
            hulls.geometryObjects[gid].geometry = hull
        return _Built(
            self.geometry, hulls, pairs, self._self_pairs, [], {}, self._owners, self._objects, self._locals
        )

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
        """Whether any active pair touches (within ``margin_m``) at configuration ``q``: the hulls
        first, the meshes where hulls touch."""
        self.checks += 1
        exact, hulls = self._synced()
        return bool(
            pin.computeCollisions(self.model, self.data, hulls, q, True)
            and pin.computeCollisions(self.model, self.data, exact, q, True)
        )

    def first_collision(self, q_base: np.ndarray, columns: Sequence[int], samples: np.ndarray) -> int | None:
        """The index of the first of ``samples`` that collides, or None: each row sets the ``q``
        entries ``columns`` (one arm's joints), the others stay as in ``q_base``.

        What those joints do not move stands where it stood at the first sample, so once that is
        free only pairs with a moving side can touch: the others are off until the path is done
        (a sixth to a quarter fewer microseconds per sample)."""
        q, columns = np.array(q_base, dtype=float), [int(c) for c in columns]
        try:
            for k, sample in enumerate(samples):
                q[columns] = sample
                if self.in_collision(q):
                    return k
                if k == 0:
                    self._activate(self._mask(tuple(columns)))
        finally:
            self._stale = True
        return None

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
        self._place(name, pose)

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
            self._put(gid, to_joint * root, joint, site)
        self._attached[name] = arm
        self._refresh_pairs()

    def detach(self, name: str, q: np.ndarray) -> None:
        """Let go of ``name``: it stays where the hand holds it at configuration ``q``."""
        if self._attached.pop(self._require(name), None) is None:
            raise GeometryError(f"object {name!r} is not held; held: {sorted(self._attached)}")
        pin.framesForwardKinematics(self.model, self.data, q)
        for gid in self._objects[name]:
            geom = self.geometry.geometryObjects[gid]
            self._put(gid, self.data.oMi[geom.parentJoint] * geom.placement)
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

    def _add_object(self, obj: ObjectDescription) -> None:
        """Add ``obj``'s parts to the geometry (:meth:`_place` puts them where the object is)."""
        if obj.name in self._objects or obj.name in self.kin.description.arms:
            raise GeometryError(f"object name {obj.name!r} is used twice (or is an arm's name)")
        parts = obj.parts if obj.shape == "compound" else [ObjectPart(obj.shape, obj.size, IDENTITY)]
        if not parts:
            raise GeometryError(f"compound object {obj.name!r} lists no parts")
        ids, locals_ = [], []
        for k, part in enumerate(parts):
            try:
                shape = coal_shape(part.shape, part.size)
            except MalformedObjectError as error:
                raise MalformedObjectError(f"object {obj.name!r} (part {k}): {error}") from None
            local = pin.SE3(pose_to_matrix(part.pose))
            ids.append(
                self.geometry.addGeometryObject(pin.GeometryObject(f"{obj.name}[{k}]", 0, 0, local, shape))
            )
            locals_.append(local)
            self._owners.append(_Owner(obj.name))
        self._objects[obj.name] = ids
        self._locals[obj.name] = locals_

    def _place(self, name: str, pose: Pose) -> None:
        """Object ``name``'s parts at world ``pose``, fixed to the universe (a reused geometry may have
        had it in a hand)."""
        root = self._world_to_root(pose)
        for gid, local in zip(self._objects[name], self._locals[name], strict=True):
            self._put(gid, root * local)

    def _put(self, gid: int, placement: pin.SE3, joint: int = 0, frame: int = 0) -> None:
        """Geometry ``gid`` at ``placement`` in joint ``joint``'s frame (0: the universe's), in the exact
        and in the hull geometry alike."""
        for geometry in (self.geometry, self._hulls):
            geom = geometry.geometryObjects[gid]
            geom.parentJoint, geom.parentFrame, geom.placement = joint, frame, placement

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

    def _refresh_pairs(self) -> None:
        """The pair policy changed: apply it before the next query (a template changes allowances
        several times between two queries)."""
        self._stale = True

    def _synced(self) -> tuple[pin.BroadPhaseManager_NaiveCollisionManager, ...]:
        """The broad phases (exact, hulls), with the pair policy applied."""
        if self._stale:
            self._activate(self._mask())
            self._stale = False
        return self._phases

    def _activate(self, mask: np.ndarray) -> None:
        self.gdata.setActiveCollisionPairs(self.geometry, mask, True)
        self._hull_data.setActiveCollisionPairs(self._hulls, mask, True)

    def _mask(self, moved: tuple[int, ...] = ()) -> np.ndarray:
        """The pair policy now, as Pinocchio's activation map (``ngeoms`` square, upper triangle),
        decided once per state of this layout; with ``moved`` (``q`` indices), only the pairs with a
        side those joints move."""
        key = (frozenset(self._attached.items()), frozenset(self._allowed), moved)
        mask = self._masks.get(key)
        if mask is None:
            if len(self._masks) >= _MASK_CACHE_SIZE:
                self._masks.clear()
            mask = self._masks[key] = self._moving(moved) & self._mask() if moved else self._policy()
        return mask

    def _policy(self) -> np.ndarray:
        """The pair policy (:meth:`_active`) for every declared pair, decided once per pair of owners."""
        mask = np.zeros((self.geometry.ngeoms, self.geometry.ngeoms), dtype=bool)
        decided: dict[tuple[_Owner, _Owner], bool] = {}
        for i, j in self._pairs:
            owners = (self._owners[i], self._owners[j])
            if owners not in decided:
                decided[owners] = self._active(*owners)
            mask[min(i, j), max(i, j)] = decided[owners]
        return mask

    def _moving(self, moved: tuple[int, ...]) -> np.ndarray:
        """Which pairs have a side that the ``q`` entries ``moved`` move (a held object moves with its
        hand)."""
        joints = {j for j in range(1, self.model.njoints) if self.model.idx_qs[j] in moved}
        moves = np.array(
            [not joints.isdisjoint(self.model.supports[g.parentJoint]) for g in self.geometry.geometryObjects]
        )
        return moves[:, None] | moves[None, :]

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


def _give_back(spare: list[_Models], models: _Models) -> None:
    if len(spare) < _SPARE_DATA:
        spare.append(models)


def _robot_hulls(kin: Kinematics) -> dict[int, coal.ConvexBase]:
    """The convex hull of every robot mesh (of a clone: the robot's own meshes stay as they are)."""
    if kin not in _HULLS:
        hulls = {}
        for gid, geom in enumerate(kin.geometry.geometryObjects):
            if isinstance(geom.geometry, coal.BVHModelBase):
                clone = geom.geometry.clone()
                clone.buildConvexHull(False, "Qt")
                hulls[gid] = clone.convex
        _HULLS[kin] = hulls
    return _HULLS[kin]
