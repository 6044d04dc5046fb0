"""The detector's state vector: one ObservedState as F named float32 features, the same for every scene.

After the second seed (65 features at 100 Hz: every joint's position, velocity and effort, plus the
poses of the robot and the object): here every joint of both arms and grippers, the hands, and the
object the task works with and where it goes. The object features must not depend on the scene's
object list, nor on which action runs (the Action Model has to find that out itself), so they are
taken for a :class:`FeatureContext` that stays fixed for a whole plan: the object the plan works
with and the target it puts it on, pours it into or pulls it from (:func:`context_of`). In order:

- ``<joint>.pos`` for every joint (rad), then ``<joint>.vel`` (rad/s), then ``<joint>.eff`` (N·m), in
  the robot's order (left arm, left fingers, right arm, right fingers for OpenArm);
- ``<hand>.x/y/z/qw/qx/qy/qz``: each hand's grasp-site pose (world, m; quaternion with ``qw >= 0``);
- ``<hand>.tracking``: the hand's distance from where its commanded joints put it (m);
- ``object.present`` (1 when the context names an object the twin observes, else 0 and the object
  features are 0), ``object.x/y/z/qw/qx/qy/qz`` (world), ``object_in_<hand>.x/.../qz`` (its pose in
  each hand's frame);
- ``target.present``, ``target.x/y/z`` (world) and ``target_from_object.x/y/z`` (target minus object);
- relations, from the features above: ``target_from_object.log_xy`` (log of the horizontal distance,
  m), ``object_in_<hand>.log_distance`` (log of the distance from each hand) and ``object.tilt`` (its
  z axis from world up, rad); 0 where the object (or target) is absent.

With OpenArm (18 joints, two hands) that is 54 + 14 + 2 + 22 + 7 + 4 = 103 features.

Why the relations: the models normalise each feature by its spread over the data, tens of cm for a
position, so the few cm between a bottle resting on its coaster and one set down beside it was a
fraction of a standard deviation, and the Detect Model missed most such places (place F1 0.85 on
300 held-out episodes, against 0.96 for the baseline's hand-made distance check). A logarithm spreads
the mm-to-cm range that decides such outcomes over the scale (``LOG_FLOOR`` keeps it finite at 0):
with them 0.94 on the same episodes (services/detector/README.md, Measured).
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cache
from typing import NamedTuple

import numpy as np

from common.messages import Action, ObservedState, Pose
from common.robot import RobotDescription, load_robot
from common.robot.transforms import pose_to_arrays, quat_conjugate, quat_mul, quat_rotate
from services.detector.errors import DatasetError
from services.detector.labels import label_map

__all__ = ["LOG_FLOOR", "NO_CONTEXT", "FeatureContext", "Features", "context_of", "features_for"]

_POSE = ("x", "y", "z", "qw", "qx", "qy", "qz")
_XYZ = ("x", "y", "z")
_FROM = ("pick",)
"""Actions whose target-role argument is where the object comes from, not where it goes."""
LOG_FLOOR = 1e-3
"""Added to a distance (m) before its logarithm: 1 mm, below which the twin's noise decides anyway."""


class FeatureContext(NamedTuple):
    """The object a plan works with and its target (``""``: none); fixed for the whole plan."""

    object: str = ""
    target: str = ""


NO_CONTEXT = FeatureContext()


def context_of(actions: Iterable[Action]) -> FeatureContext:
    """The first object any of ``actions`` works with, and the last target a non-taking action names.

    ``pick(right, bottle, table), place(right, bottle, coaster)`` gives (bottle, coaster);
    ``grasp(right, plug, socket), pull(...)`` gives (plug, socket): the socket it is pulled from.
    """
    roles = label_map().roles
    actions = list(actions)
    obj = next((o for a in actions if (o := roles.first("object", a.args))), "")
    targets = [roles.first("target", a.args) for a in actions if a.name not in _FROM]
    return FeatureContext(obj, next((t for t in reversed(targets) if t), ""))


class Features:
    """The feature vector of one robot model: :attr:`names` (F,) and :meth:`vector` (module docstring)."""

    def __init__(self, robot: RobotDescription) -> None:
        self.robot = robot.name
        self.joints = tuple(j for arm in robot.arms.values() for j in (*arm.joints, *arm.finger_joints))
        self.hands = tuple(robot.arms)
        names = [f"{j}.{what}" for what in ("pos", "vel", "eff") for j in self.joints]
        names += [f"{hand}.{c}" for hand in self.hands for c in _POSE]
        names += [f"{hand}.tracking" for hand in self.hands]
        names += ["object.present", *(f"object.{c}" for c in _POSE)]
        names += [f"object_in_{hand}.{c}" for hand in self.hands for c in _POSE]
        names += [
            "target.present",
            *(f"target.{c}" for c in _XYZ),
            *(f"target_from_object.{c}" for c in _XYZ),
        ]
        index = {name: i for i, name in enumerate(names)}
        self._present = index["object.present"], index["target.present"]
        self._offset = [index[f"target_from_object.{c}"] for c in ("x", "y")]
        self._in_hand = [[index[f"object_in_{hand}.{c}"] for c in _XYZ] for hand in self.hands]
        self._quat = [index[f"object.{c}"] for c in ("qw", "qx", "qy", "qz")]
        names += [
            "target_from_object.log_xy",
            *(f"object_in_{hand}.log_distance" for hand in self.hands),
            "object.tilt",
        ]
        self.names: tuple[str, ...] = tuple(names)
        self._order: dict[tuple[str, ...], np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.names)

    def vector(self, observed: ObservedState, context: FeatureContext = NO_CONTEXT) -> np.ndarray:
        """The (F,) float32 state vector of ``observed`` for ``context``."""
        joints = observed.joints
        order = self._joint_order(tuple(joints.names))
        for field in ("positions", "velocities", "efforts"):
            got = len(getattr(joints, field))
            if got != len(joints.names):
                raise DatasetError(f"observed joints have {got} {field} for {len(joints.names)} names")
        parts = [
            np.asarray(values, dtype=float)[order]
            for values in (joints.positions, joints.velocities, joints.efforts)
        ]
        hands = {hand: self._pose(observed.end_effectors, hand) for hand in self.hands}
        parts += [np.concatenate(hands[hand]) for hand in self.hands]
        parts.append(np.array([observed.tracking_error.get(hand, 0.0) for hand in self.hands]))
        parts += self._object(observed, context.object, hands)
        parts.append(self._target(observed, context))
        vector = np.concatenate(parts)
        return np.concatenate([vector, self._relations(vector)]).astype(np.float32)

    def _joint_order(self, names: tuple[str, ...]) -> np.ndarray:
        order = self._order.get(names)
        if order is None:
            missing = [j for j in self.joints if j not in names]
            if missing:
                raise DatasetError(f"the observed state lacks joints {missing} of robot {self.robot!r}")
            order = self._order[names] = np.array([names.index(j) for j in self.joints])
        return order

    def _pose(self, poses: dict[str, Pose], name: str) -> tuple[np.ndarray, np.ndarray]:
        if name not in poses:
            raise DatasetError(f"the observed state has no pose for {name!r}; it has: {', '.join(poses)}")
        position, quat = pose_to_arrays(poses[name])
        return position, _canonical(quat)

    def _object(self, observed: ObservedState, obj: str, hands: dict) -> list[np.ndarray]:
        if obj not in observed.objects:
            return [np.zeros(1 + len(_POSE) * (1 + len(self.hands)))]
        position, quat = self._pose(observed.objects, obj)
        parts = [np.ones(1), position, quat]
        for hand in self.hands:
            hp, hq = hands[hand]
            inverse = quat_conjugate(hq)
            parts += [quat_rotate(inverse, position - hp), _canonical(quat_mul(inverse, quat))]
        return parts

    def _relations(self, vector: np.ndarray) -> np.ndarray:
        """The relation features of the vector of every other feature (module docstring)."""
        obj, target = vector[self._present[0]], vector[self._present[1]]
        log_xy = np.log(np.linalg.norm(vector[self._offset]) + LOG_FLOOR)
        in_hand = [np.log(np.linalg.norm(vector[i]) + LOG_FLOOR) for i in self._in_hand]
        up = quat_rotate(vector[self._quat], (0.0, 0.0, 1.0))[2] if obj else 1.0
        tilt = np.arccos(np.clip(up, -1.0, 1.0))
        return np.array([obj * target * log_xy, *(obj * d for d in in_hand), obj * tilt])

    def _target(self, observed: ObservedState, context: FeatureContext) -> np.ndarray:
        if context.target not in observed.objects:
            return np.zeros(7)
        target = pose_to_arrays(observed.objects[context.target])[0]
        if context.object in observed.objects:
            relative = target - pose_to_arrays(observed.objects[context.object])[0]
        else:
            relative = np.zeros(3)
        return np.concatenate([np.ones(1), target, relative])


@cache
def features_for(robot: str = "openarm") -> Features:
    """The features of robot model ``robot`` (its description loaded once)."""
    return Features(load_robot(robot))


def _canonical(quat: np.ndarray) -> np.ndarray:
    """A unit quaternion with ``w >= 0``: q and -q are the same rotation, a feature must not flip."""
    quat = np.asarray(quat, dtype=float)
    return -quat if quat[0] < 0 else quat
