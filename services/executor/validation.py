"""Checking a plan (or an update's actions) completely before any of it runs.

Decoding already refuses NaN and non-monotonic times on the wire, but the
executor is also fed in-process (tests, benchmarks), and a plan can be
well-formed yet name joints, grippers or objects this robot and world do not
have. Every refusal is a :class:`PlanRejected` whose message names the plan,
the action, the step and the field, and what would have been valid.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import NamedTuple

from common.messages import Action, JointTrajectory, Plan, PlanUpdate, Pose, Step, TrajectoryPoint
from services.executor.errors import PlanRejected

__all__ = ["RobotLimits", "check_actions", "check_plan", "check_unique_ids", "check_update_actions"]

LIMIT_TOLERANCE_RAD = 1e-6
"""As the twin's: a target this far past a joint limit is still within it (rounding)."""


class RobotLimits(NamedTuple):
    """What a plan may name: each arm's joints in q order, and each joint's ``(lower, upper)`` (rad).

    Grippers are named by their arm.
    """

    arms: Mapping[str, tuple[str, ...]]
    limits: Mapping[str, tuple[float, float]]


def check_plan(plan: Plan, robot: RobotLimits, objects: Collection[str] | None) -> None:
    """Raise :class:`PlanRejected` unless every action and step of ``plan`` can run.

    ``objects`` are the world's object names (the last world description), or
    None when none has been seen yet (then object names are not checked).
    """
    where = f"plan {plan.plan_id!r} revision {plan.revision}"
    if not plan.actions:
        raise PlanRejected(f"{where}: has no actions")
    check_actions(plan.actions, robot, objects, where)


def check_update_actions(update: PlanUpdate, robot: RobotLimits, objects: Collection[str] | None) -> None:
    """Raise :class:`PlanRejected` unless every action and step of ``update`` can run."""
    where = f"update {update.request_id!r} ({update.policy}) of plan {update.plan_id!r}"
    if not update.actions:
        raise PlanRejected(f"{where}: has no actions")
    check_actions(update.actions, robot, objects, where)


def check_unique_ids(actions: Sequence[Action], where: str) -> None:
    """Raise :class:`PlanRejected` when an action or step id is empty or used twice in ``actions``."""
    _unique_ids(actions, where)


def check_actions(
    actions: Sequence[Action], robot: RobotLimits, objects: Collection[str] | None, where: str
) -> None:
    """Ids unique, and every step of every action runnable on ``robot`` in a world of ``objects``."""
    _unique_ids(actions, where)
    for action in actions:
        if not action.steps:
            raise PlanRejected(f"{where}: action {action.id!r} ({action.name}) has no steps")
        for step in action.steps:
            _check_step(step, robot, objects, f"{where}: action {action.id!r} step {step.id!r}")


def _unique_ids(actions: Sequence[Action], where: str) -> None:
    for label, ids in (
        ("action", [a.id for a in actions]),
        ("step", [s.id for a in actions for s in a.steps]),
    ):
        seen: set[str] = set()
        for name in ids:
            if not name:
                raise PlanRejected(f"{where}: an {label} has an empty id")
            if name in seen:
                raise PlanRejected(f"{where}: {label} id {name!r} is used twice")
            seen.add(name)


def _check_step(step: Step, robot: RobotLimits, objects: Collection[str] | None, where: str) -> None:
    arms = robot.arms
    if step.arm and step.arm not in arms:
        raise PlanRejected(f"{where}: arm: unknown arm {step.arm!r}; arms: {', '.join(arms)}")
    if step.trajectory is None and step.gripper is None and step.duration_ns <= 0:
        raise PlanRejected(f"{where}: does nothing: no trajectory, no gripper target and no duration_ns")
    if step.trajectory is not None:
        _check_trajectory(step.trajectory, step.arm, robot, f"{where}: trajectory")
    if step.gripper is not None:
        gripper = step.gripper
        if gripper.gripper not in arms:
            raise PlanRejected(
                f"{where}: gripper.gripper: unknown gripper {gripper.gripper!r}; grippers: {', '.join(arms)}"
            )
        if not (math.isfinite(gripper.opening) and 0.0 <= gripper.opening <= 1.0):
            raise PlanRejected(f"{where}: gripper.opening {gripper.opening} is not within [0, 1]")
    for name, arm in step.binds.items():
        if arm not in arms:
            raise PlanRejected(f"{where}: binds[{name!r}]: unknown arm {arm!r}; arms: {', '.join(arms)}")
    if objects is not None:
        _check_objects(step, objects, where)
    for field in ("expected_objects", "expected_in_hand", "commanded_ee"):
        for name, pose in getattr(step, field).items():
            if not _finite_pose(pose):
                raise PlanRejected(f"{where}: {field}[{name!r}] has a non-finite value: {pose}")
    for arm in step.commanded_ee:
        if arm not in arms:
            raise PlanRejected(f"{where}: commanded_ee: unknown arm {arm!r}; arms: {', '.join(arms)}")


def _check_objects(step: Step, objects: Collection[str], where: str) -> None:
    named: Iterable[tuple[str, Iterable[str]]] = (
        ("expected_objects", step.expected_objects),
        ("expected_in_hand", step.expected_in_hand),
        ("binds", step.binds),
        ("releases", step.releases),
    )
    for field, names in named:
        for name in names:
            if name not in objects:
                known = ", ".join(sorted(objects)) or "none"
                raise PlanRejected(f"{where}: {field}: unknown object {name!r}; the world has: {known}")


def _check_trajectory(traj: JointTrajectory, arm: str, robot: RobotLimits, where: str) -> None:
    allowed = robot.arms[arm] if arm else tuple(robot.limits)
    names = traj.joint_names
    owner = f"arm {arm!r}" if arm else "the robot"
    for name in names:
        if name not in allowed:
            raise PlanRejected(
                f"{where}.joint_names: unknown joint {name!r} for {owner}; its joints: {', '.join(allowed)}"
            )
    if len(set(names)) != len(names):
        raise PlanRejected(f"{where}.joint_names: a joint is named twice in {names}")
    if not traj.points:
        raise PlanRejected(f"{where}.points: the trajectory has no points")
    with_velocities = bool(traj.points[0].velocities)
    last = -1
    for i, point in enumerate(traj.points):
        at = f"{where}.points[{i}]"
        if point.t_ns <= last:
            raise PlanRejected(f"{at}.t_ns: {point.t_ns} is not after the previous point's {last}")
        last = point.t_ns
        _check_point(point, names, with_velocities, robot, at)


def _check_point(
    point: TrajectoryPoint, names: Sequence[str], with_velocities: bool, robot: RobotLimits, at: str
) -> None:
    if len(point.positions) != len(names):
        raise PlanRejected(f"{at}.positions: {len(point.positions)} values for {len(names)} joints")
    if len(point.velocities) != (len(names) if with_velocities else 0):
        raise PlanRejected(f"{at}.velocities: give one per joint at every point, or none at all")
    for label, values in (("positions", point.positions), ("velocities", point.velocities)):
        for name, value in zip(names, values, strict=False):
            if not math.isfinite(value):
                raise PlanRejected(f"{at}.{label}: {name} is {value}, not a finite number")
    for name, value in zip(names, point.positions, strict=True):
        lo, hi = robot.limits[name]
        if not lo - LIMIT_TOLERANCE_RAD <= value <= hi + LIMIT_TOLERANCE_RAD:
            raise PlanRejected(f"{at}.positions: {name} {value:.4f} rad is outside [{lo:.4f}, {hi:.4f}]")


def _finite_pose(pose: Pose) -> bool:
    p, q = pose.position, pose.orientation
    return all(math.isfinite(v) for v in (p.x, p.y, p.z, q.w, q.x, q.y, q.z))
