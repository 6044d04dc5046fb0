"""The physical side of fault injection: moving objects (at once or sliding) and perception biases.

A teleport writes the object's pose (a free joint's qpos, or a mocap body's
pose) and stops it; a slide moves it there along a straight line over
``slide_s`` of sim time, writing pose and velocity before every step so
contacts see a moving body. A perception bias changes only what is observed;
it lasts until cleared with an identity offset or, optionally, until the robot
touches the object (then the robot "knows" where it really is).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from common.messages import Pose
from common.robot.transforms import (
    pose_to_arrays,
    quat_conjugate,
    quat_mul,
    quat_normalise,
    quat_rotate,
    slerp,
)
from services.twin.errors import InjectionError
from services.twin.scenes.base import Scene, SceneObject

__all__ = ["Biases", "ObjectMover", "checked_pose", "in_hand_pose"]

WORLD_LIMIT_M = 5.0
"""A pose farther than this from the origin is refused: nothing in a scene belongs there."""


def checked_pose(pose: Pose, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``(position, unit quaternion)`` of ``pose``, refusing non-finite values and a zero quaternion."""
    position, quaternion = pose_to_arrays(pose)
    if not (np.isfinite(position).all() and np.isfinite(quaternion).all()):
        raise InjectionError(f"{what} has non-finite values: {position.tolist()} {quaternion.tolist()}")
    if np.linalg.norm(position) > WORLD_LIMIT_M:
        raise InjectionError(f"{what} position {position.tolist()} is over {WORLD_LIMIT_M} m from the origin")
    try:
        return position, quat_normalise(quaternion)
    except ValueError as err:
        raise InjectionError(f"{what}: {err}") from None


def in_hand_pose(
    hand: tuple[np.ndarray, np.ndarray],
    obj: tuple[np.ndarray, np.ndarray],
    offset: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The object's world pose after displacing it by ``offset`` expressed in the hand frame.

    Keeps the object's pose relative to the hand and pre-applies the offset
    there: ``O' = H · T · H⁻¹ · O``.
    """
    (hp, hq), (op, oq), (tp, tq) = hand, obj, offset
    inv = quat_conjugate(hq)
    rel_p, rel_q = quat_rotate(inv, op - hp), quat_mul(inv, oq)
    new_rel_p, new_rel_q = tp + quat_rotate(tq, rel_p), quat_mul(tq, rel_q)
    return hp + quat_rotate(hq, new_rel_p), quat_normalise(quat_mul(hq, new_rel_q))


@dataclass
class _Slide:
    body: str
    start: tuple[np.ndarray, np.ndarray]
    end: tuple[np.ndarray, np.ndarray]
    start_ns: int
    duration_ns: int


class ObjectMover:
    """Writes object poses into MuJoCo: teleports now, slides over the coming steps."""

    def __init__(self, model: mujoco.MjModel, scene: Scene) -> None:
        self._model = model
        self._movable = scene.movable
        self._slides: dict[str, _Slide] = {}
        self._granules = np.array([model.body(name).id for name in scene.granules], dtype=int)
        self._reach = {name: _reach(obj) for name, obj in scene.objects.items()}

    def require(self, name: str) -> None:
        """Refuse a name that is not a movable object of the scene, listing the ones that are."""
        if name not in self._movable:
            raise InjectionError(
                f"unknown or fixed object {name!r}; movable objects: {', '.join(self._movable)}"
            )

    def pose(self, data: mujoco.MjData, name: str) -> tuple[np.ndarray, np.ndarray]:
        body = self._model.body(name)
        return data.xpos[body.id].copy(), data.xquat[body.id].copy()

    def teleport(
        self, data: mujoco.MjData, name: str, pose: tuple[np.ndarray, np.ndarray], *, stop: bool
    ) -> None:
        """Put ``name`` at ``pose`` now (cancelling a slide); ``stop`` zeroes its velocity.

        Granules inside the object (a cup's contents) go with it, where they sit in it: a teleport
        is a change of where the object is, not a jerk that throws its contents out.
        """
        self._slides.pop(name, None)
        inside = self._contents(data, name)
        before = self.pose(data, name)
        self._write(data, name, pose, np.zeros(3) if stop else None)
        for body in inside:
            self._carry(data, int(body), before, pose)
        mujoco.mj_forward(self._model, data)

    def _contents(self, data: mujoco.MjData, name: str) -> np.ndarray:
        """The granules within the object's reach (its parts' farthest corner from its origin)."""
        if not len(self._granules):
            return self._granules
        centre = data.xpos[self._model.body(name).id]
        distance = np.linalg.norm(data.xpos[self._granules] - centre, axis=1)
        return self._granules[distance <= self._reach[name]]

    def _carry(
        self,
        data: mujoco.MjData,
        body: int,
        before: tuple[np.ndarray, np.ndarray],
        after: tuple[np.ndarray, np.ndarray],
    ) -> None:
        """Move a granule rigidly with its container from ``before`` to ``after``, at rest."""
        (p0, q0), (p1, q1) = before, after
        turn = quat_mul(q1, quat_conjugate(q0))
        joint = self._model.body_jntadr[body]
        qpos, dof = self._model.jnt_qposadr[joint], self._model.jnt_dofadr[joint]
        position, quaternion = data.qpos[qpos : qpos + 3], data.qpos[qpos + 3 : qpos + 7]
        data.qpos[qpos : qpos + 3] = p1 + quat_rotate(turn, position - p0)
        data.qpos[qpos + 3 : qpos + 7] = quat_normalise(quat_mul(turn, quaternion))
        data.qvel[dof : dof + 6] = 0.0

    def slide(
        self, data: mujoco.MjData, name: str, end: tuple[np.ndarray, np.ndarray], t_ns: int, s: float
    ) -> None:
        """Move ``name`` to ``end`` in a straight line over ``s`` seconds from ``t_ns``."""
        self._slides[name] = _Slide(name, self.pose(data, name), end, t_ns, round(s * 1e9))

    def advance(self, data: mujoco.MjData, t_ns: int) -> None:
        """Before a step at ``t_ns``: write every sliding object's pose and velocity."""
        for name, slide in list(self._slides.items()):
            fraction = min(1.0, (t_ns - slide.start_ns) / slide.duration_ns)
            (p0, q0), (p1, q1) = slide.start, slide.end
            if fraction >= 1.0:
                del self._slides[name]
                self._write(data, name, slide.end, np.zeros(3))
                continue
            velocity = (p1 - p0) / (slide.duration_ns * 1e-9)
            self._write(data, name, (p0 + fraction * (p1 - p0), slerp(q0, q1, fraction)), velocity)

    def _write(self, data: mujoco.MjData, name: str, pose: tuple[np.ndarray, np.ndarray], velocity) -> None:
        model, body = self._model, self._model.body(name)
        position, quaternion = pose
        mocap = model.body_mocapid[body.id]
        if mocap >= 0:
            data.mocap_pos[mocap], data.mocap_quat[mocap] = position, quaternion
            return
        joint = model.body_jntadr[body.id]
        qpos, dof = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
        data.qpos[qpos : qpos + 3], data.qpos[qpos + 3 : qpos + 7] = position, quaternion
        if velocity is not None:
            data.qvel[dof : dof + 3], data.qvel[dof + 3 : dof + 6] = velocity, 0.0


def _reach(obj: SceneObject) -> float:
    """How far from its origin the object's parts reach (m): a sphere around everything inside it."""
    return max(float(np.linalg.norm(part.pos) + np.linalg.norm(part.half_extents())) for part in obj.parts)


class Biases:
    """Perception biases by object: observed position = true + offset, rotation = offset ⊗ true."""

    def __init__(self) -> None:
        self._offsets: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def __contains__(self, name: str) -> bool:
        return name in self._offsets

    def set(self, name: str, offset: tuple[np.ndarray, np.ndarray]) -> None:
        """Bias ``name`` by ``offset``; an identity offset clears its bias."""
        position, quaternion = offset
        if not position.any() and np.allclose(quaternion, (1.0, 0.0, 0.0, 0.0)):
            self._offsets.pop(name, None)
        else:
            self._offsets[name] = offset

    def clear(self, names: set[str]) -> None:
        for name in names:
            self._offsets.pop(name, None)

    def apply(self, name: str, position: np.ndarray, quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        offset = self._offsets.get(name)
        if offset is None:
            return position, quaternion
        return position + offset[0], quat_mul(offset[1], quaternion)
