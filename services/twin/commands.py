"""Checking joint trajectories and gripper targets before the twin follows them.

Decoding already refuses NaN and non-monotonic times on the wire, but the Sim
is also called directly (tests, scripts, the service after a splice), so every
command is checked completely here, and turned into arrays, before anything
changes; a refusal names the joint, the point and the valid range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from common.messages import GripperTarget, JointTrajectory
from services.twin.errors import CommandError

__all__ = [
    "CheckedTrajectory",
    "check_gripper",
    "check_limits",
    "check_speeds",
    "check_start",
    "check_trajectory",
]

LIMIT_TOLERANCE_RAD = 1e-6
SPEED_TOLERANCE = 1e-6
"""A speed this fraction over a joint's limit is still within it (rounding)."""
Limits = Mapping[str, tuple[float, float]]


class CheckedTrajectory(NamedTuple):
    """A trajectory as arrays: times (k,) ns, positions (k, j), velocities (k, j) or None."""

    joints: list[str]
    times_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None


def check_start(start_ns: int) -> None:
    if not isinstance(start_ns, int) or start_ns < 0:
        raise CommandError(f"start_ns must be a non-negative integer sim time, got {start_ns!r}")


def check_trajectory(start_ns: int, traj: JointTrajectory, limits: Limits) -> CheckedTrajectory:
    """The trajectory as arrays, or :class:`CommandError` saying what is wrong with it."""
    check_start(start_ns)
    names = list(traj.joint_names)
    unknown = [n for n in names if n not in limits]
    if unknown:
        raise CommandError(f"unknown joints {unknown}; arm joints: {', '.join(limits)}")
    if len(set(names)) != len(names):
        raise CommandError(f"joints named twice in {names}")
    if not traj.points:
        raise CommandError("trajectory has no points")
    times = np.array([p.t_ns for p in traj.points], dtype=float)
    if (np.diff(times) <= 0).any() or times[0] < 0:
        raise CommandError(f"trajectory times must be non-negative and increasing, got {times.tolist()}")
    positions = np.array([p.positions for p in traj.points], dtype=float)
    velocities = _velocities(traj)
    for label, values in (("position", positions), ("velocity", velocities)):
        if values is not None and not np.isfinite(values).all():
            point, column = np.argwhere(~np.isfinite(values))[0]
            raise CommandError(
                f"non-finite {label} {values[point, column]} for {names[column]} at point {point}"
            )
    check_limits(names, positions, limits)
    return CheckedTrajectory(names, times, positions, velocities)


def _velocities(traj: JointTrajectory) -> np.ndarray | None:
    given = [bool(p.velocities) for p in traj.points]
    if not any(given):
        return None
    if not all(given):
        raise CommandError("trajectory gives velocities at some points but not all")
    return np.array([p.velocities for p in traj.points], dtype=float)


def check_limits(names: Sequence[str], positions: np.ndarray, limits: Limits) -> None:
    """Refuse any of ``positions`` (k, j) outside its joint's limits."""
    for column, name in enumerate(names):
        lo, hi = limits[name]
        values = positions[:, column]
        bad = np.flatnonzero((values < lo - LIMIT_TOLERANCE_RAD) | (values > hi + LIMIT_TOLERANCE_RAD))
        if bad.size:
            raise CommandError(
                f"{name} target {values[bad[0]]:.4f} rad at point {bad[0]} is outside its limits"
                f" [{lo:.4f}, {hi:.4f}]"
            )


def check_speeds(
    names: Sequence[str],
    times_ns: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray | None,
    speeds: Mapping[str, float],
) -> None:
    """Refuse a trajectory that moves a joint faster than its velocity limit, between two points (the
    chord: distance over time) or at a point (the velocity it states). Between points the twin
    interpolates smoothly, so a chord within the limit keeps the motion near it."""
    limit = np.array([speeds[name] for name in names]) * (1.0 + SPEED_TOLERANCE)
    chords = np.abs(np.diff(positions, axis=0)) / (np.diff(times_ns)[:, None] / 1e9)
    for where, values in (("between points {} and {}", chords), ("at point {}", velocities)):
        if values is None:
            continue
        over = np.argwhere(np.abs(values) > limit)
        if over.size:
            point, column = over[0]
            name = names[column]
            raise CommandError(
                f"{name} would move at {abs(values[point, column]):.3f} rad/s "
                f"{where.format(point, point + 1)}, over its velocity limit {speeds[name]:.3f} rad/s"
            )


def check_gripper(start_ns: int, target: GripperTarget, grippers: Sequence[str]) -> None:
    check_start(start_ns)
    if target.gripper not in grippers:
        raise CommandError(f"unknown gripper {target.gripper!r}; grippers: {', '.join(grippers)}")
    if not (math.isfinite(target.opening) and 0.0 <= target.opening <= 1.0):
        raise CommandError(f"gripper {target.gripper!r} opening {target.opening} is outside [0, 1]")
