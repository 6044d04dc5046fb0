"""Time-parameterise a joint path within per-joint velocity and acceleration limits.

The trajectory passes through every waypoint, at rest at both ends, and
carries a velocity at each point, so whoever follows it (the twin, through
:mod:`common.trajectory`) runs a cubic Hermite curve between points.
The limits are met on that curve, not only at the points: between two points
a Hermite cubic's velocity is a quadratic and its acceleration a line, so both
maxima are exact (:func:`segment_extremes`).

Two schemes, and the faster result is kept (both end within the limits on
the curve; the harmonic one gives up as soon as it is slower than the profiled
result, which on a smooth path is after a round or two of its dozen):

- *harmonic* (iterative, like MoveIt's parabolic time parameterisation): each
  segment starts as short as the velocity limit allows; the velocity at an
  inner waypoint is, per joint, the harmonic mean of the slopes on both sides
  (zero where the joint turns back, which keeps the curve from overshooting);
  every segment whose curve breaks a limit is stretched by how far it breaks
  it; repeat until none does. Stretching a segment only lowers the velocities
  beside it, so this converges. It handles sharp corners (OMPL paths) well,
  but on a path of many short segments (a Cartesian line sampled every
  centimetre) every segment starts and ends slow, and the motion takes several
  times longer than it needs.
- *profiled*: a path speed along the waypoints, as fast as the velocity limits
  allow at each waypoint and constant acceleration within each segment
  (forward and backward passes, at rest at both ends), with each waypoint's
  joint velocities the path speed times the path's direction there (zero for
  a joint that turns back); a segment whose curve still breaks a limit lowers
  the speed at its ends and its acceleration, and the passes run again. A
  constant-acceleration segment is exactly a cubic Hermite curve, so a straight
  line of any number of points takes about the time-optimal rest-to-rest time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from common.messages import JointTrajectory, TrajectoryPoint
from services.planner.errors import TimingError
from services.planner.scene_model import Contact, SceneModel

__all__ = [
    "DEFAULT_LIMITS",
    "Limits",
    "TrajectoryCheck",
    "check_trajectory",
    "hermite",
    "segment_extremes",
    "time_parameterise",
]

_MAX_ROUNDS = 500
_SAFETY = 0.98
"""Plan to this fraction of the limits, so rounding times to whole nanoseconds cannot break them."""


@dataclass(frozen=True)
class Limits:
    """Per-joint velocity (rad/s) and acceleration (rad/s²) limits, in the path's joint order."""

    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]

    def __post_init__(self) -> None:
        v, a = np.asarray(self.velocity, dtype=float), np.asarray(self.acceleration, dtype=float)
        if v.shape != a.shape or v.ndim != 1 or not (np.all(v > 0) and np.all(a > 0)):
            raise TimingError(f"limits need positive values, one per joint: velocity {v}, acceleration {a}")

    @classmethod
    def uniform(cls, joints: int, velocity: float, acceleration: float) -> Limits:
        return cls((velocity,) * joints, (acceleration,) * joints)

    def slowed(self, factor: float) -> Limits:
        """Limits timing a path ``1 / factor`` times as long (velocity x factor, acceleration x factor²)."""
        return Limits(
            tuple(v * factor for v in self.velocity), tuple(a * factor * factor for a in self.acceleration)
        )


DEFAULT_LIMITS = Limits(velocity=(1.0,) * 7, acceleration=(2.0,) * 4 + (3.0,) * 3)
"""OpenArm arm joints 1-4 and 5-7: moderate, as the wrist servos lag in fast moves (docs/architecture.md
§8); 1 rad/s is also 0.01 rad per 100 Hz control period, the most the executor may change a command in one
period."""


def time_parameterise(
    joint_names: Sequence[str], waypoints: np.ndarray, limits: Limits = DEFAULT_LIMITS
) -> JointTrajectory:
    """A :class:`JointTrajectory` through ``waypoints`` ``(n, j)``, at rest at both ends, within limits."""
    path = _distinct(np.asarray(waypoints, dtype=float), len(joint_names), len(limits.velocity))
    if len(path) == 1:
        return JointTrajectory(
            list(joint_names), [TrajectoryPoint(0, path[0].tolist(), [0.0] * len(path[0]))]
        )
    vmax, amax = _SAFETY * np.asarray(limits.velocity), _SAFETY * np.asarray(limits.acceleration)
    profiled = _profiled(path, vmax, amax)
    harmonic = _harmonic(path, vmax, amax, np.inf if profiled is None else profiled[2].sum())
    found = [t for t in (harmonic, profiled) if t is not None]
    if not found:
        raise TimingError(
            f"time parameterisation did not converge in {_MAX_ROUNDS} rounds ({len(path)} points)"
        )
    points, velocities, durations = min(found, key=lambda t: t[2].sum())
    return _trajectory(joint_names, points, velocities, durations)


Timed = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Waypoints ``(n, j)``, their velocities ``(n, j)`` and the segment durations ``(n-1,)`` (s)."""


def _harmonic(path: np.ndarray, vmax: np.ndarray, amax: np.ndarray, longest_s: float) -> Timed | None:
    """The harmonic scheme; None once it takes longer than ``longest_s`` (the profiled result, which
    then wins: segments only ever stretch, so that is final) or when it does not converge."""
    delta = np.diff(path, axis=0)
    durations = np.max(np.abs(delta) / vmax, axis=1)
    for _ in range(_MAX_ROUNDS):
        if durations.sum() > longest_s:
            return None
        velocities = _waypoint_velocities(delta, durations)
        stretch = _stretch(path, velocities, durations, vmax, amax)
        if np.all(stretch <= 1.0):
            return path, velocities, durations
        durations = np.where(stretch > 1.0, durations * np.maximum(stretch, 1.01), durations)
    return None


def _profiled(path: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> Timed | None:
    if len(path) == 2:
        path = np.stack([path[0], 0.5 * (path[0] + path[1]), path[1]])  # room to speed up and slow down
    delta = np.diff(path, axis=0)
    length = np.abs(delta).max(axis=1)
    direction = delta / length[:, None]
    tangents = _tangents(direction)
    with np.errstate(divide="ignore"):
        accel = np.min(amax / np.abs(direction), axis=1)
        along = np.min(vmax / np.abs(direction), axis=1)
        cap = np.min(vmax / np.abs(tangents), axis=1)
    cap[1:-1] = np.minimum(cap[1:-1], np.minimum(along[:-1], along[1:]))
    cap[0] = cap[-1] = 0.0
    for _ in range(_MAX_ROUNDS):
        speed = _passes(cap, accel, length)
        durations = 2.0 * length / np.maximum(speed[:-1] + speed[1:], 1e-9)
        velocities = tangents * speed[:, None]
        stretch = _stretch(path, velocities, durations, vmax, amax)
        if np.all(stretch <= 1.0):
            return path, velocities, durations
        bad = np.flatnonzero(stretch > 1.0)
        slower = np.maximum(stretch[bad], 1.01)
        cap[bad] = np.minimum(cap[bad], speed[bad] / slower)
        cap[bad + 1] = np.minimum(cap[bad + 1], speed[bad + 1] / slower)
        accel[bad] /= slower
    return None


def _tangents(direction: np.ndarray) -> np.ndarray:
    """The path's direction at each waypoint: zero at the ends and for a joint that turns back there."""
    inner = 0.5 * (direction[:-1] + direction[1:])
    inner[direction[:-1] * direction[1:] <= 0] = 0.0
    zeros = np.zeros((1, direction.shape[1]))
    return np.concatenate([zeros, inner, zeros])


def _passes(cap: np.ndarray, accel: np.ndarray, length: np.ndarray) -> np.ndarray:
    """The fastest path speed at each waypoint within ``cap`` that constant accelerations reach."""
    speed, reach = cap.tolist(), (2.0 * accel * length).tolist()  # Python floats: a loop of scalars
    for k in range(len(reach)):
        speed[k + 1] = min(speed[k + 1], math.sqrt(speed[k] ** 2 + reach[k]))
    for k in range(len(reach) - 1, -1, -1):
        speed[k] = min(speed[k], math.sqrt(speed[k + 1] ** 2 + reach[k]))
    return np.array(speed)


def _stretch(
    path: np.ndarray, velocities: np.ndarray, durations: np.ndarray, vmax: np.ndarray, amax: np.ndarray
) -> np.ndarray:
    """How far (ratio) each segment's curve breaks the limits, as a factor on its duration."""
    peak_v, peak_a = segment_extremes(path, velocities, durations)
    return np.maximum(np.max(peak_v / vmax, axis=1), np.sqrt(np.max(peak_a / amax, axis=1)))


def _distinct(path: np.ndarray, joints: int, limited: int) -> np.ndarray:
    """The path without repeated points; checks its shape against the joint names and limits."""
    if path.ndim != 2 or path.shape[1] != joints or joints != limited or len(path) == 0:
        raise TimingError(
            f"a path of shape {path.shape} does not fit {joints} joint names and {limited} joint limits"
        )
    if not np.all(np.isfinite(path)):
        raise TimingError("the path holds non-finite joint values")
    keep = np.concatenate([[True], np.abs(np.diff(path, axis=0)).max(axis=1) > 1e-9])
    return path[keep]


def _waypoint_velocities(delta: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Velocities ``(n, j)``: zero at the ends and where a joint turns, else the slopes' harmonic mean."""
    slopes = delta / durations[:, None]
    before, after = slopes[:-1], slopes[1:]
    same_way = before * after > 0
    harmonic = np.where(same_way, 2.0 * before * after / np.where(same_way, before + after, 1.0), 0.0)
    zeros = np.zeros((1, delta.shape[1]))
    return np.concatenate([zeros, harmonic, zeros])


def segment_extremes(
    positions: np.ndarray, velocities: np.ndarray, durations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Peak |velocity| and |acceleration| ``(n-1, j)`` of each cubic Hermite segment, exactly."""
    six_delta, v0, v1 = 6 * (positions[1:] - positions[:-1]), velocities[:-1], velocities[1:]
    speed = np.abs(velocities)
    t = durations[:, None]
    # d/ds of the cubic in s = tau / T: a s^2 + b s + c; the velocity is that over T.
    a = 3 * t * (v0 + v1) - six_delta
    b = six_delta - t * (4 * v0 + 2 * v1)
    vertex = np.zeros_like(a)
    np.divide(-b, 2 * a, out=vertex, where=np.abs(a) > 1e-12)
    np.clip(vertex, 0.0, 1.0, out=vertex)
    inner = (a * (vertex * vertex) + b * vertex) / t + v0
    peak_v = np.maximum(np.maximum(speed[:-1], speed[1:]), np.abs(inner))
    t2 = t * t
    return peak_v, np.maximum(np.abs(b / t2), np.abs((2 * a + b) / t2))


def _trajectory(
    names: Sequence[str], path: np.ndarray, velocities: np.ndarray, durations: np.ndarray
) -> JointTrajectory:
    stamps = [0]
    for t in np.cumsum(durations):
        stamps.append(max(round(t * 1e9), stamps[-1] + 1))
    points = [
        TrajectoryPoint(int(t), p.tolist(), v.tolist())
        for t, p, v in zip(stamps, path, velocities, strict=True)
    ]
    return JointTrajectory(list(names), points)


def hermite(trajectory: JointTrajectory, t_s: np.ndarray) -> np.ndarray:
    """Positions ``(len(t_s), j)`` the follower commands at times ``t_s`` (s from the start)."""
    times = np.array([p.t_ns for p in trajectory.points]) * 1e-9
    positions = np.array([p.positions for p in trajectory.points])
    velocities = np.array([p.velocities or [0.0] * len(p.positions) for p in trajectory.points])
    t_s = np.clip(np.asarray(t_s, dtype=float), times[0], times[-1])
    k = np.clip(np.searchsorted(times, t_s, side="right") - 1, 0, len(times) - 2)
    span = (times[k + 1] - times[k])[:, None]
    s = (t_s - times[k])[:, None] / span
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * positions[k]
        + (s3 - 2 * s2 + s) * span * velocities[k]
        + (-2 * s3 + 3 * s2) * positions[k + 1]
        + (s3 - s2) * span * velocities[k + 1]
    )


class TrajectoryCheck(NamedTuple):
    """How a trajectory uses its limits (1.0 = at the limit) and the first collision found, if any."""

    velocity_ratio: float
    acceleration_ratio: float
    duration_s: float
    samples: int
    collision: Contact | None

    @property
    def ok(self) -> bool:
        return self.velocity_ratio <= 1.0 and self.acceleration_ratio <= 1.0 and self.collision is None


def check_trajectory(
    trajectory: JointTrajectory,
    limits: Limits = DEFAULT_LIMITS,
    scene: SceneModel | None = None,
    q_base: np.ndarray | None = None,
    *,
    step_rad: float = 0.01,
) -> TrajectoryCheck:
    """Limits on the followed curve, and (with ``scene``) a collision check every ``step_rad`` along it.

    ``q_base`` gives the joints the trajectory does not name (default: home).
    """
    points = trajectory.points
    positions = np.array([p.positions for p in points])
    velocities = np.array([p.velocities or [0.0] * len(p.positions) for p in points])
    duration = points[-1].t_ns * 1e-9
    if len(points) < 2:
        return TrajectoryCheck(0.0, 0.0, 0.0, 0, _collision(trajectory, positions, scene, q_base))
    durations = np.diff([p.t_ns for p in points]) * 1e-9
    peak_v, peak_a = segment_extremes(positions, velocities, durations)
    count = int(np.ceil(np.abs(np.diff(positions, axis=0)).max(axis=1).sum() / step_rad)) * 2 + len(points)
    samples = hermite(trajectory, np.linspace(0.0, duration, count))
    return TrajectoryCheck(
        float(np.max(peak_v / np.asarray(limits.velocity))),
        float(np.max(peak_a / np.asarray(limits.acceleration))),
        duration,
        len(samples),
        _collision(trajectory, samples, scene, q_base),
    )


def _collision(
    trajectory: JointTrajectory, samples: np.ndarray, scene: SceneModel | None, q_base: np.ndarray | None
) -> Contact | None:
    if scene is None:
        return None
    model = scene.model
    index = [model.idx_qs[model.getJointId(name)] for name in trajectory.joint_names]
    q = scene.q_full() if q_base is None else np.array(q_base, dtype=float)
    hit = scene.first_collision(q, index, samples)
    if hit is None:
        return None
    q[index] = samples[hit]
    return scene.collisions(q)[0]
