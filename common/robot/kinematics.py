"""Forward and inverse kinematics of the robot on Pinocchio, from the same MJCF the twin simulates.

The Pinocchio model is built from a normalised copy of the description's spec
(:mod:`common.robot.normalise`, kept by :mod:`common.robot.cache`), so joint
names and q order equal MuJoCo's and forward kinematics agree with MuJoCo to
rounding (tested to 1e-9 m). Poses in and out are in the world frame: the
robot root sits at ``base``, as given to :meth:`RobotDescription.attach_to`.

A :class:`Kinematics` holds one ``pinocchio.Data`` scratch buffer, so one
instance is not safe to share between threads; build one per thread.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from common.errors import ConfigError
from common.messages import Pose
from common.robot.cache import normalised_robot_mjcf
from common.robot.description import RobotDescription
from common.robot.transforms import IDENTITY, matrix_to_pose, pose_to_matrix

__all__ = ["IkResult", "Kinematics"]

_MAX_ITERATIONS = 150
_DAMPING = 1e-4
_ROTATION_WEIGHT_M = 0.2  # metres per radian: how much one radian of error counts against one metre
_MAX_STEP_RAD = 0.4
_WEIGHTS = np.array([1.0, 1.0, 1.0, _ROTATION_WEIGHT_M, _ROTATION_WEIGHT_M, _ROTATION_WEIGHT_M])
"""Rows of the error and the Jacobian, weighted: position in metres, rotation as metres."""
_DAMPINGS = {rows: _DAMPING * np.eye(rows) for rows in (3, 6)}


class IkResult(NamedTuple):
    """Outcome of :meth:`Kinematics.solve_ik`: the arm's 7 joint values (rad), and how close they get.

    When ``success`` is False, ``q`` is the closest configuration found and the
    errors say by how much it misses (metres, radians).
    """

    q: tuple[float, ...]
    success: bool
    position_error_m: float
    orientation_error_rad: float
    iterations: int


class _Arm(NamedTuple):
    """Where one arm lives in the Pinocchio model."""

    frame: int
    q_index: np.ndarray
    v_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    home: np.ndarray


class Kinematics:
    """FK and IK of every arm of ``desc``, with the robot root at world pose ``base``."""

    def __init__(self, desc: RobotDescription, base: Pose = IDENTITY) -> None:
        self.description = desc
        self.base = base
        self._base = pin.SE3(pose_to_matrix(base))
        self.model, self.geometry = _build_models(desc)
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self._home = self.q_vector({})
        self._arms = {side: self._locate(arm.joints, arm.ee_site) for side, arm in desc.arms.items()}

    def q_vector(self, q_full: Mapping[str, float]) -> np.ndarray:
        """Pinocchio q (``nq``,) from joint values by name; joints not named take ``home_q``."""
        values = self.description.joint_values(q_full)
        q = pin.neutral(self.model)
        for name, value in values.items():
            q[self.model.idx_qs[self.model.getJointId(name)]] = value
        return q

    def joint_limits(self, arm: str) -> tuple[tuple[float, float], ...]:
        """``(lower, upper)`` in rad for each of the arm's joints, in q order."""
        info = self._arm(arm)
        return tuple((float(lo), float(hi)) for lo, hi in zip(info.lower, info.upper, strict=True))

    def fk(self, arm: str, q: Sequence[float]) -> Pose:
        """World pose of the arm's ``ee_site`` for its joint values ``q`` (rad, q order)."""
        return matrix_to_pose(self.fk_matrix(arm, q))

    def fk_matrix(self, arm: str, q: Sequence[float]) -> np.ndarray:
        """:meth:`fk` as a 4x4 world transform: for loops that compose transforms and solve IK on them,
        where building a :class:`Pose` per point costs more than the kinematics."""
        info = self._arm(arm)
        full = self._home.copy()
        full[info.q_index] = self._arm_q(arm, q)
        pin.framesForwardKinematics(self.model, self.data, full)
        return (self._base * self.data.oMf[info.frame]).homogeneous

    def body_pose(self, body: str, q_full: Mapping[str, float]) -> Pose:
        """World pose of ``body``'s frame for the joint values ``q_full`` (missing joints: ``home_q``)."""
        if not self.model.existFrame(body, pin.FrameType.BODY):
            raise ConfigError(f"robot {self.description.name!r} has no body {body!r}")
        frame = self.model.getFrameId(body, pin.FrameType.BODY)
        pin.framesForwardKinematics(self.model, self.data, self.q_vector(q_full))
        return self._to_world(self.data.oMf[frame])

    def solve_ik(
        self,
        arm: str,
        target: Pose | np.ndarray,
        seed: Sequence[float] | None = None,
        *,
        position_tol: float = 5e-4,
        orientation_tol: float = 5e-3,
        restarts: int = 8,
        rng_seed: int = 0,
        orientation: bool = True,
    ) -> IkResult:
        """Joint values placing the arm's ``ee_site`` at world pose ``target``, within joint limits.

        Damped least squares from ``seed`` (default: ``home_q``), then from up to
        ``restarts`` random configurations within limits; the first attempt within
        tolerance wins, else the closest is returned with ``success=False``. With
        ``orientation=False`` only the position is matched. ``target`` may also be
        the 4x4 world transform (as :meth:`fk_matrix` gives).
        """
        info = self._arm(arm)
        goal = self._base.actInv(pin.SE3(_transform(target)))
        start = info.home if seed is None else self._arm_q(arm, seed)
        tolerances = (position_tol, orientation_tol if orientation else np.inf)
        best, used, rng = None, 0, None
        for attempt in range(restarts + 1):
            if attempt:
                if rng is None:
                    rng = np.random.default_rng(rng_seed)
                start = rng.uniform(info.lower, info.upper)
            result = self._descend(info, goal, start, tolerances, orientation)
            used += result.iterations
            if best is None or _cost(result, orientation) < _cost(best, orientation):
                best = result
            if result.success:
                break
        return best._replace(iterations=used)

    def _descend(
        self,
        info: _Arm,
        goal: pin.SE3,
        start: np.ndarray,
        tolerances: tuple[float, float],
        orientation: bool,
    ) -> IkResult:
        """One damped-least-squares descent from ``start``, clamped to joint limits.

        Written for the warm-started solve (a path's next point: one step, two error evaluations),
        where numpy's per-call overhead, not the maths, is the cost: the goal's parts are read once,
        the limits applied with two ufuncs."""
        full, lower, upper = self._home.copy(), info.lower, info.upper
        q = np.minimum(np.maximum(start, lower), upper)
        rows = 6 if orientation else 3
        weights, damping = _WEIGHTS[:rows], _DAMPINGS[rows]
        position, rotation = goal.translation, goal.rotation
        for iteration in range(_MAX_ITERATIONS + 1):
            full[info.q_index] = q
            error = self._frame_error(info.frame, full, position, rotation)
            position_error = math.sqrt(error[:3] @ error[:3])
            rotation_error = math.sqrt(error[3:] @ error[3:])
            if position_error <= tolerances[0] and rotation_error <= tolerances[1]:
                break
            if iteration == _MAX_ITERATIONS:
                break
            frame_jacobian = pin.getFrameJacobian(
                self.model, self.data, info.frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            jacobian = frame_jacobian[:rows, info.v_index] * weights[:, None]
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping, error[:rows] * weights)
            step *= min(1.0, _MAX_STEP_RAD / max(np.abs(step).max(), 1e-12))
            q = np.minimum(np.maximum(q + step, lower), upper)
        success = position_error <= tolerances[0] and rotation_error <= tolerances[1]
        return IkResult(tuple(q.tolist()), success, position_error, rotation_error, iteration)

    def _frame_error(
        self, frame: int, full: np.ndarray, position: np.ndarray, rotation: np.ndarray
    ) -> np.ndarray:
        """``[goal - position, log(goal_R * R^T)]`` (6,), robot frame; leaves Jacobians ready in ``data``."""
        pin.computeJointJacobians(self.model, self.data, full)
        placement = pin.updateFramePlacement(self.model, self.data, frame)
        error = np.empty(6)
        error[:3] = position - placement.translation
        error[3:] = pin.log3(rotation @ placement.rotation.T)
        return error

    def _locate(self, joints: Sequence[str], site: str) -> _Arm:
        """Indices, limits and home values of an arm's joints, and its site's frame id."""
        ids = [self.model.getJointId(name) for name in joints]
        missing = [name for name, i in zip(joints, ids, strict=True) if i >= self.model.njoints]
        if missing or not self.model.existFrame(site):
            raise ConfigError(f"Pinocchio model lacks joints {missing} or site {site!r}")
        q_index = np.array([self.model.idx_qs[i] for i in ids])
        return _Arm(
            frame=self.model.getFrameId(site),
            q_index=q_index,
            v_index=np.array([self.model.idx_vs[i] for i in ids]),
            lower=self.model.lowerPositionLimit[q_index].copy(),
            upper=self.model.upperPositionLimit[q_index].copy(),
            home=self._home[q_index].copy(),
        )

    def _arm(self, arm: str) -> _Arm:
        self.description.arm(arm)
        return self._arms[arm]

    def _arm_q(self, arm: str, q: Sequence[float]) -> np.ndarray:
        """``q`` as an array, checked to hold one finite value per joint of ``arm``."""
        values = np.asarray(q, dtype=float)
        count = len(self._arms[arm].q_index)
        if values.shape != (count,) or not np.isfinite(values).all():
            raise ConfigError(f"arm {arm!r} needs {count} finite joint values, got {np.asarray(q).tolist()}")
        return values

    def _to_world(self, placement: pin.SE3) -> Pose:
        return matrix_to_pose((self._base * placement).homogeneous)


def _transform(target: Pose | np.ndarray) -> np.ndarray:
    """A target as a 4x4 world transform, checked."""
    if isinstance(target, Pose):
        return pose_to_matrix(target)
    matrix = np.asarray(target, dtype=float)
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise ConfigError(f"an IK target is a Pose or a finite 4x4 transform, got {np.asarray(target)!r}")
    return matrix


def _cost(result: IkResult, orientation: bool) -> float:
    """How far a result misses, in metres (rotation counted only when it was asked for)."""
    return result.position_error_m + (
        _ROTATION_WEIGHT_M * result.orientation_error_rad if orientation else 0.0
    )


def _build_models(desc: RobotDescription) -> tuple[pin.Model, pin.GeometryModel]:
    """Pinocchio kinematic and collision models from a normalised copy of ``desc.spec()``."""
    text = normalised_robot_mjcf(desc)
    with tempfile.TemporaryDirectory(prefix="rtamp-robot-") as folder:
        path = Path(folder) / f"{desc.name}.xml"
        path.write_text(text)
        model = pin.buildModelFromMJCF(str(path))
        geometry = pin.buildGeomFromMJCF(model, str(path), pin.GeometryType.COLLISION)
    return model, geometry
