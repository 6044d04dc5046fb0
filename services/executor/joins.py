"""Joining a trajectory from wherever the arm is commanded now, within ``max_step_rad`` per period.

A step's trajectory ``X`` is played from its time ``tau0`` (0 for a fresh
step or a spliced update, the held point for a resume). When ``X(tau0)`` is
not where the joints are commanded now, or the command or ``X`` is moving
there, the executor sends a *join* instead of ``X`` itself:

    y(t) = X(tau(t)) + (1 - h(t / T)) * r,      r = c - X(tau0)

``c`` is the command now, ``h`` the smoothstep ``3u^2 - 2u^3`` (0 to 1 with
zero slope at both ends) and ``tau(t)`` the playback time: ``tau0 + t``, or
when ``X`` moves at ``tau0`` (a resume mid-motion) a ramp of the playback rate
from 0 to 1 along the smoothstep, so the arm sets off along the planned path
instead of jumping to its speed. After ``T`` the command is ``X`` itself. The
join is sampled every control period (positions and their exact velocities)
and followed by ``X``'s remaining points: the twin's cubic Hermite reproduces
``X`` exactly from there, because a cubic is fixed by its values and slopes at
the ends of any piece of it.

``T`` is the shortest whole number of periods for which no joint's command
changes by more than ``max_step_rad`` in any period of the join, or by more
than ``X`` itself would there when ``X`` is faster than that (searched up to
:data:`MAX_JOIN_S`; the join reports the largest change it makes).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.messages import JointTrajectory, TrajectoryPoint
from common.trajectory import Segment

__all__ = ["MAX_JOIN_S", "RESUME_ACCELERATION", "Join", "Playback", "join", "needs_join"]

MAX_JOIN_S = 5.0
"""The longest a join may take: a residual of 3 rad at 0.01 rad per 10 ms period fits."""
RESUME_ACCELERATION = 2.0
"""rad/s²: how hard a resume mid-motion may speed a joint up to its planned speed (the planner's
limits are 2-3 rad/s²)."""
_POSITION_EPS = 1e-6
_VELOCITY_EPS = 1e-6


class Playback(NamedTuple):
    """Where in its step a trajectory is at any sim time: ``tau(t)`` ns into the step.

    From ``start_ns`` for ``ramp_ns`` the playback rate ramps from 0 to 1 when
    ``warped``; otherwise (and after the ramp) time runs at rate 1.
    """

    start_ns: int
    tau0_ns: int
    ramp_ns: int = 0
    warped: bool = False

    def tau(self, t_ns: int) -> int:
        dt = t_ns - self.start_ns
        if dt <= 0:
            return self.tau0_ns
        if not self.warped:
            return self.tau0_ns + dt
        if dt >= self.ramp_ns:
            return self.tau0_ns + self.ramp_ns // 2 + (dt - self.ramp_ns)
        u = dt / self.ramp_ns
        return self.tau0_ns + round(self.ramp_ns * (u**3 - u**4 / 2))

    def end_ns(self, duration_ns: int) -> int:
        """The sim time at which the step's ``duration_ns`` is played (never before the ramp ends)."""
        after_ramp = self.tau(self.start_ns + self.ramp_ns)
        return self.start_ns + self.ramp_ns + max(0, duration_ns - after_ramp)


class Join(NamedTuple):
    """The trajectory to send (times from its start) and how the step's time maps onto sim time."""

    trajectory: JointTrajectory
    playback: Playback
    largest_step_rad: float


def needs_join(commanded: np.ndarray, x: Segment, tau0_ns: int) -> bool:
    """Whether ``x`` cannot simply be sent: it is to be played from later than its start, it starts
    later than its own time 0 (the twin would reach its first point from its command then, on a curve of
    its own), its first point is not where the joints are commanded now, or it does not start at rest."""
    return bool(
        tau0_ns > 0
        or x.times_ns[0] > 0
        or np.abs(commanded - x.at(0)).max() > _POSITION_EPS
        or np.abs(x.velocity_at(0)).max() > _VELOCITY_EPS
    )


def join(
    names: list[str],
    commanded: np.ndarray,
    x: Segment,
    tau0_ns: int,
    start_ns: int,
    period_ns: int,
    max_step_rad: float,
) -> Join:
    """The join from ``commanded`` (the joints ``names`` now, at ``start_ns``) onto ``x`` at ``tau0_ns``.

    ``x`` has its own time from 0 (``x.start_ns`` is 0).
    """
    residual = commanded - x.at(tau0_ns)
    warped = bool(np.abs(x.velocity_at(tau0_ns)).max() > _VELOCITY_EPS)
    periods = max(2, math.ceil(1.5 * float(np.abs(residual).max()) / max_step_rad))
    if warped:
        speed = float(np.abs(x.velocity_at(tau0_ns)).max())
        periods = max(periods, math.ceil(1.5 * speed / RESUME_ACCELERATION / (period_ns * 1e-9)))
    longest = max(periods, round(MAX_JOIN_S * 1e9 / period_ns))
    while True:
        samples = _sampled(x, residual, tau0_ns, periods, period_ns, warped)
        largest, within = _steps(samples, x, period_ns, max_step_rad)
        if within or periods >= longest:
            break
        periods = min(longest, math.ceil(periods * 1.25) + 1)
    playback = Playback(start_ns, tau0_ns, periods * period_ns, warped)
    return Join(_trajectory(names, x, samples), playback, largest)


class _Samples(NamedTuple):
    times_ns: np.ndarray  # (k,) from the join's start
    taus_ns: np.ndarray  # (k,) playback time of x at each sample
    positions: np.ndarray  # (k, j)
    velocities: np.ndarray  # (k, j) rad/s


def _sampled(
    x: Segment, residual: np.ndarray, tau0_ns: int, periods: int, period_ns: int, warped: bool
) -> _Samples:
    ramp_ns = periods * period_ns
    playback = Playback(0, tau0_ns, ramp_ns, warped)
    times = np.arange(periods + 1, dtype=np.int64) * period_ns
    taus = np.array([playback.tau(int(t)) for t in times], dtype=np.int64)
    u = times / ramp_ns
    blend = 1.0 - (3 * u**2 - 2 * u**3)
    blend_rate = -(6 * u - 6 * u**2) / (ramp_ns * 1e-9)
    rate = (3 * u**2 - 2 * u**3) if warped else np.ones_like(u)
    positions = np.array([x.at(int(tau)) for tau in taus]) + blend[:, None] * residual
    velocities = np.array([x.velocity_at(int(tau)) for tau in taus]) * rate[:, None]
    velocities += blend_rate[:, None] * residual
    return _Samples(times, taus, positions, velocities)


def _steps(samples: _Samples, x: Segment, period_ns: int, max_step_rad: float) -> tuple[float, bool]:
    """The largest per-period change of the join, and whether each period keeps within its bound."""
    change = np.abs(np.diff(samples.positions, axis=0)).max(axis=1)
    own = np.array(
        [np.abs(x.at(int(tau) + period_ns) - x.at(int(tau))).max() for tau in samples.taus_ns[:-1]]
    )
    bound = np.maximum(max_step_rad, own) + 1e-12
    return float(change.max(initial=0.0)), bool((change <= bound).all())


def _trajectory(names: list[str], x: Segment, samples: _Samples) -> JointTrajectory:
    """The join's samples, then ``x``'s points after where the join leaves it, on the join's clock."""
    with_velocities = x.velocities is not None
    points = [
        TrajectoryPoint(int(t), p.tolist(), v.tolist() if with_velocities else [])
        for t, p, v in zip(samples.times_ns, samples.positions, samples.velocities, strict=True)
    ]
    ramp_ns = int(samples.times_ns[-1])
    left_at = int(samples.taus_ns[-1])
    for k in np.flatnonzero(x.times_ns > left_at):
        velocities = x.velocities[k].tolist() if with_velocities else []
        t = ramp_ns + int(x.times_ns[k]) - left_at
        points.append(TrajectoryPoint(t, x.positions[k].tolist(), velocities))
    return JointTrajectory(list(names), points)
