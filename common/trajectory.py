"""Joint commands over time: trajectory segments per joint, interpolated at any sim instant.

The one definition of how a commanded trajectory is followed: the twin
interpolates its servo set points with it, and the executor evaluates the same
segments to know what it commanded at any instant (the expected end-effector
poses, the start of a join or splice).

Each joint has a timeline of segments. A new segment for a joint replaces the
old one from the new segment's start on (whatever the old one planned after
that instant is dropped), so a splice is just a new segment. Between points a
segment interpolates linearly, or as a cubic Hermite curve when it carries
velocities; before its first point it holds that point, after its last point
it holds the last.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from common.messages import JointTrajectory

__all__ = ["Segment", "Tracker"]


@dataclass(frozen=True)
class Segment:
    """Positions ``(k, j)`` (and optionally velocities) at times ``(k,)`` ns after ``start_ns``."""

    start_ns: int
    times_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None = None

    @classmethod
    def constant(cls, start_ns: int, positions: Sequence[float]) -> Segment:
        return cls(start_ns, np.zeros(1), np.asarray(positions, dtype=float)[None, :])

    @classmethod
    def of(cls, start_ns: int, trajectory: JointTrajectory) -> Segment:
        """``trajectory`` as a segment from ``start_ns`` (its points as they are; nothing is checked)."""
        points = trajectory.points
        times = np.array([p.t_ns for p in points], dtype=float)
        positions = np.array([p.positions for p in points], dtype=float)
        velocities = np.array([p.velocities for p in points], dtype=float) if points[0].velocities else None
        return cls(start_ns, times, positions, velocities)

    @property
    def end_ns(self) -> int:
        return self.start_ns + int(self.times_ns[-1])

    def at(self, t_ns: int) -> np.ndarray:
        """Commanded positions ``(j,)`` at sim time ``t_ns``."""
        tau = t_ns - self.start_ns
        times = self.times_ns
        if tau <= times[0]:
            return self.positions[0]
        if tau >= times[-1]:
            return self.positions[-1]
        k = int(np.searchsorted(times, tau, side="right")) - 1
        span = times[k + 1] - times[k]
        s = (tau - times[k]) / span
        p0, p1 = self.positions[k], self.positions[k + 1]
        if self.velocities is None:
            return p0 + s * (p1 - p0)
        v0, v1 = self.velocities[k] * span * 1e-9, self.velocities[k + 1] * span * 1e-9
        s2, s3 = s * s, s * s * s
        return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * v0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * v1

    def velocity_at(self, t_ns: int) -> np.ndarray:
        """Commanded velocities ``(j,)`` (rad/s) at sim time ``t_ns``: the derivative of :meth:`at`.

        Zero outside the segment's points (it holds its ends); inside a linear
        piece, its slope.
        """
        tau = t_ns - self.start_ns
        times = self.times_ns
        if tau <= times[0] or tau >= times[-1]:
            return np.zeros(self.positions.shape[1])
        k = int(np.searchsorted(times, tau, side="right")) - 1
        span = times[k + 1] - times[k]
        s = (tau - times[k]) / span
        p0, p1 = self.positions[k], self.positions[k + 1]
        if self.velocities is None:
            return (p1 - p0) / (span * 1e-9)
        v0, v1 = self.velocities[k] * span * 1e-9, self.velocities[k + 1] * span * 1e-9
        s2 = s * s
        ds = (
            (6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * v0 + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * v1
        )
        return ds / (span * 1e-9)


class Tracker:
    """The commanded position of every named joint at any sim time, from the segments it was given."""

    def __init__(self, names: Sequence[str], positions: Sequence[float], start_ns: int = 0) -> None:
        self.names = tuple(names)
        self.index = {name: i for i, name in enumerate(self.names)}
        self._timelines: list[list[tuple[Segment, int]]] = []
        self._settled: np.ndarray | None = None
        self.hold(positions, start_ns)

    def hold(self, positions: Sequence[float], t_ns: int) -> None:
        """Every joint stays at ``positions`` from ``t_ns`` on; everything planned is dropped."""
        segment = Segment.constant(t_ns, positions)
        self._timelines = [[(segment, i)] for i in range(len(self.names))]
        self._settled = None

    def command(self, joints: Sequence[str], segment: Segment) -> None:
        """Give ``joints`` (columns of ``segment``) a new segment from its start on."""
        self._settled = None
        for column, name in enumerate(joints):
            timeline = self._timelines[self.index[name]]
            kept = [entry for entry in timeline if entry[0].start_ns < segment.start_ns]
            self._timelines[self.index[name]] = [*(kept or timeline[:1]), (segment, column)]

    def at(self, t_ns: int) -> np.ndarray:
        """Commanded positions of all joints (n,) at sim time ``t_ns``.

        Once every joint has reached the end of its last segment the result is
        cached until the next command: holding costs nothing per step.
        """
        if self._settled is not None:
            return self._settled
        out = np.empty(len(self.names))
        cache: dict[int, np.ndarray] = {}
        for i, timeline in enumerate(self._timelines):
            while len(timeline) > 1 and timeline[1][0].start_ns <= t_ns:
                timeline.pop(0)
            segment, column = timeline[0]
            values = cache.get(id(segment))
            if values is None:
                values = cache[id(segment)] = segment.at(t_ns)
            out[i] = values[column]
        if all(len(tl) == 1 and tl[0][0].end_ns <= t_ns for tl in self._timelines):
            self._settled = out
        return out

    def values_at(self, joints: Sequence[str], t_ns: int) -> np.ndarray:
        """Commanded positions of ``joints`` at ``t_ns`` as the timelines stand now (no pruning)."""
        out = np.empty(len(joints))
        for k, name in enumerate(joints):
            segment, column = self._active(name, t_ns)
            out[k] = segment.at(t_ns)[column]
        return out

    def _active(self, name: str, t_ns: int) -> tuple[Segment, int]:
        timeline = self._timelines[self.index[name]]
        active = [entry for entry in timeline if entry[0].start_ns <= t_ns] or timeline[:1]
        return active[-1]
