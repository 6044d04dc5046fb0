"""One arm's motions in a :class:`~services.planner.scene_model.SceneModel`: free (OMPL) and Cartesian.

A free motion searches joint space with OMPL's RRTConnect (the arm's joint
limits as a ``RealVectorStateSpace``, the scene model as state validity
checker, motions checked every ``step_rad``), then simplifies the path; OMPL's
global RNG is seeded before every plan, so a plan repeats exactly for the same
inputs and seed. A Cartesian motion moves the grasp site on a straight line
(position lerp, orientation slerp), solved by the shared Pinocchio IK seeded
from the sample before, so the arm stays on one IK branch. Both re-check their
result densely (every ``step_rad`` of the largest joint change) before
returning it, and fail with an error that says why (see
:mod:`services.planner.errors`).

The other joints (the other arm, the fingers) stay as in the ``q`` given.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from common.messages import Pose, Quat, Vec3
from common.robot import IkResult
from common.robot.transforms import pose_to_arrays, quat_angle, slerp
from services.planner.errors import (
    GoalInCollisionError,
    IkFailedError,
    NoPathError,
    OutOfLimitsError,
    PathInCollisionError,
    StartInCollisionError,
)
from services.planner.scene_model import SceneModel

__all__ = ["ArmMotion", "JointPath"]

DEFAULT_STEP_RAD = 0.01
"""Collision checks along a motion at least this often (largest joint change between checks)."""
MAX_IK_JUMP_RAD = 0.3
"""Between Cartesian samples no joint may turn more: more means IK switched arm configuration."""

ou.setLogLevel(ou.LOG_WARN)  # OMPL informs on stdout about every solve otherwise


@dataclass(frozen=True)
class JointPath:
    """Joint waypoints ``(n, 7)`` (rad) of one arm, straight lines between them in joint space.

    ``planning_s`` is the time the search (or the IK) took; ``checks`` how many
    collision checks it made.
    """

    arm: str
    joint_names: tuple[str, ...]
    waypoints: np.ndarray
    planning_s: float = 0.0
    checks: int = 0

    @property
    def start(self) -> np.ndarray:
        return self.waypoints[0]

    @property
    def goal(self) -> np.ndarray:
        return self.waypoints[-1]


class ArmMotion:
    """Plans motions of ``arm`` in ``scene``; ``seed`` (> 0) makes OMPL's sampling repeatable.

    ``search_s`` adds up the seconds spent inside OMPL (search and
    simplification) over every free motion planned, found or not: what a
    benchmark needs to tell OMPL's share from the planner's own checks.
    """

    def __init__(
        self, scene: SceneModel, arm: str, *, seed: int = 1, step_rad: float = DEFAULT_STEP_RAD
    ) -> None:
        info = scene.kin.description.arm(arm)
        self.scene, self.arm, self.seed, self.step_rad = scene, arm, seed, step_rad
        self.joint_names = info.joints
        model = scene.model
        self._index = np.array([model.idx_qs[model.getJointId(name)] for name in info.joints])
        self.limits = np.array(scene.kin.joint_limits(arm))
        self.search_s = 0.0

    def full(self, q_base: np.ndarray, arm_q: Sequence[float]) -> np.ndarray:
        """``q_base`` with this arm's joints set to ``arm_q``."""
        q = np.array(q_base, dtype=float)
        q[self._index] = arm_q
        return q

    def arm_q(self, q_full: np.ndarray) -> np.ndarray:
        return np.asarray(q_full)[self._index].copy()

    # -- free motion -----------------------------------------------------------------------------

    def plan(
        self, q_base: np.ndarray, goal: Sequence[float], *, budget_s: float = 1.0, simplify: bool = True
    ) -> JointPath:
        """A collision-free joint path from this arm's values in ``q_base`` to ``goal`` (rad).

        Raises :class:`StartInCollisionError` / :class:`GoalInCollisionError`
        naming the touching pair, or :class:`NoPathError` when RRTConnect finds
        nothing within ``budget_s`` seconds.
        """
        started, checks = time.perf_counter(), self.scene.checks
        start, goal = self.arm_q(q_base), self._within_limits(goal, "goal")
        self._require_free(q_base, start, StartInCollisionError, "start")
        self._require_free(q_base, goal, GoalInCollisionError, "goal")
        searched = time.perf_counter()
        try:
            waypoints = self._search(q_base, start, goal, budget_s, simplify)
        finally:
            self.search_s += time.perf_counter() - searched
        self.check_path(q_base, waypoints)
        return JointPath(
            self.arm,
            self.joint_names,
            waypoints,
            time.perf_counter() - started,
            self.scene.checks - checks,
        )

    def _search(
        self, q_base: np.ndarray, start: np.ndarray, goal: np.ndarray, budget_s: float, simplify: bool
    ) -> np.ndarray:
        dim = len(start)
        space = ob.RealVectorStateSpace(dim)
        bounds = ob.RealVectorBounds(dim)
        for i, (lo, hi) in enumerate(self.limits):
            bounds.setLow(i, float(lo))
            bounds.setHigh(i, float(hi))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        q = np.array(q_base, dtype=float)
        index, scene = self._index, self.scene

        def valid(state: ob.State) -> bool:
            q[index] = [state[i] for i in range(dim)]
            return not scene.in_collision(q)

        setup.setStateValidityChecker(valid)
        info = setup.getSpaceInformation()
        info.setStateValidityCheckingResolution(self.step_rad / space.getMaximumExtent())
        setup.setPlanner(og.RRTConnect(info))
        setup.setStartAndGoalStates(_state(space, start), _state(space, goal))
        _seed_ompl(self.seed)
        setup.solve(budget_s)
        if not setup.haveExactSolutionPath():
            raise NoPathError(
                f"{self.arm} arm: RRTConnect found no collision-free path within {budget_s:.2f} s "
                f"from {np.round(start, 3).tolist()} to {np.round(goal, 3).tolist()}"
            )
        if simplify:
            setup.simplifySolution(0.0)
        path = setup.getSolutionPath()
        return np.array([[path.getState(k)[i] for i in range(dim)] for k in range(path.getStateCount())])

    # -- Cartesian motion ------------------------------------------------------------------------

    def line(
        self,
        q_base: np.ndarray,
        goal: Pose,
        *,
        step_m: float = 0.01,
        step_deg: float = 5.0,
        restarts: int = 0,
    ) -> JointPath:
        """Joint waypoints moving the grasp site on a straight line from where it is to world ``goal``.

        Raises :class:`IkFailedError` naming the first sample IK misses (or
        jumps at), and :class:`PathInCollisionError` naming the sample and pair
        that collide.
        """
        started, checks = time.perf_counter(), self.scene.checks
        seed = self.arm_q(q_base)
        self._require_free(q_base, seed, StartInCollisionError, "start")
        waypoints = [seed]
        for k, pose in enumerate(line_poses(self.scene.kin.fk(self.arm, seed), goal, step_m, step_deg), 1):
            result = self.scene.kin.solve_ik(self.arm, pose, waypoints[-1], restarts=restarts)
            q = np.array(result.q)
            jump = float(np.abs(q - waypoints[-1]).max())
            if not result.success or jump > MAX_IK_JUMP_RAD:
                why = f"a jump of {jump:.2f} rad" if result.success else _misses(result)
                raise IkFailedError(f"{self.arm} arm: no IK for waypoint {k} at {_where(pose)}: {why}", k)
            waypoints.append(q)
        path = np.array(waypoints)
        self.check_path(q_base, path)
        return JointPath(
            self.arm, self.joint_names, path, time.perf_counter() - started, self.scene.checks - checks
        )

    # -- checks ----------------------------------------------------------------------------------

    def check_path(self, q_base: np.ndarray, waypoints: np.ndarray) -> None:
        """Raise :class:`PathInCollisionError` unless every ``step_rad`` along ``waypoints`` is free."""
        segments = [self._between(waypoints, k) for k in range(len(waypoints))]
        samples = np.concatenate(segments)
        hit = self.scene.first_collision(q_base, self._index, samples)
        if hit is None:
            return
        k = int(np.searchsorted(np.cumsum([len(s) for s in segments]), hit, side="right"))
        q = self.full(q_base, samples[hit])
        raise PathInCollisionError(
            f"{self.arm} arm: path collides before waypoint {k}: {self.scene.describe(q)}",
            self.scene.collisions(q),
            k,
        )

    def _between(self, waypoints: np.ndarray, k: int) -> np.ndarray:
        """Samples on the segment ending at waypoint ``k``, that waypoint included (just it for k=0)."""
        if k == 0:
            return waypoints[:1]
        a, b = waypoints[k - 1], waypoints[k]
        count = max(1, int(np.ceil(np.abs(b - a).max() / self.step_rad)))
        s = np.linspace(0.0, 1.0, count + 1)[1:, None]
        return a + s * (b - a)

    def _require_free(self, q_base: np.ndarray, arm_q: np.ndarray, error: type, which: str) -> None:
        q = self.full(q_base, arm_q)
        if self.scene.in_collision(q):
            raise error(
                f"{self.arm} arm: {which} {np.round(arm_q, 3).tolist()} collides: {self.scene.describe(q)}",
                self.scene.collisions(q),
            )

    def _within_limits(self, q: Sequence[float], which: str) -> np.ndarray:
        values = np.asarray(q, dtype=float)
        lo, hi = self.limits.T
        if values.shape != lo.shape or not np.all(np.isfinite(values)):
            raise OutOfLimitsError(
                f"{self.arm} arm: {which} needs {len(lo)} finite joint values, got {values.tolist()}"
            )
        outside = [
            f"{name} {v:.3f} not in [{a:.3f}, {b:.3f}]"
            for name, v, a, b in zip(self.joint_names, values, lo, hi, strict=True)
            if not a <= v <= b
        ]
        if outside:
            raise OutOfLimitsError(f"{self.arm} arm: {which} outside joint limits: {'; '.join(outside)}")
        return values


def line_poses(start: Pose, goal: Pose, step_m: float, step_deg: float) -> list[Pose]:
    """Poses after ``start`` on the straight line to ``goal`` (``goal`` last), at most ``step_m`` apart."""
    (p0, q0), (p1, q1) = pose_to_arrays(start), pose_to_arrays(goal)
    angle = quat_angle(q0, q1)
    count = max(1, int(np.ceil(max(np.linalg.norm(p1 - p0) / step_m, np.rad2deg(angle) / step_deg))))
    return [
        Pose(position=Vec3(*(p0 + s * (p1 - p0))), orientation=Quat(*slerp(q0, q1, s)))
        for s in np.linspace(0.0, 1.0, count + 1)[1:]
    ]


def _state(space: ob.RealVectorStateSpace, values: np.ndarray) -> ob.State:
    state = space.allocState()
    for i, v in enumerate(values):
        state[i] = float(v)
    return state


def _seed_ompl(seed: int) -> None:
    """Seed OMPL's global RNG, quietly: it logs an error when sampling already began, but reseeds."""
    if seed <= 0:
        raise ValueError(f"OMPL seeds must be positive, got {seed}")
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(seed)
    finally:
        ou.setLogLevel(level)


def _where(pose: Pose) -> str:
    p = pose.position
    return f"({p.x:.3f}, {p.y:.3f}, {p.z:.3f})"


def _misses(result: IkResult) -> str:
    degrees = np.rad2deg(result.orientation_error_rad)
    return f"misses by {result.position_error_m * 1000:.1f} mm, {degrees:.1f} deg"
