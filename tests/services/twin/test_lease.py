"""The command lease: a segment off the bus is followed while its sender keeps extending the lease; when
the sender goes silent the arm holds within the lease and is still soon after, and the twin says so."""

from __future__ import annotations

import numpy as np

from common.messages import JointTrajectorySegment
from services.twin.sim import MAX_LEASE_NS
from tests.services.twin.scripted import H, arm_q
from tests.services.twin.test_sim import DELTA, RIGHT, S, home, trajectory

LEASE_NS = 50_000_000
PERIOD_NS = 10_000_000
STILL_WITHIN_NS = 100_000_000
"""The arm is still (every joint below 0.01 rad/s) this long after the sender's last word."""


def _move(sim) -> JointTrajectorySegment:
    motion = trajectory(RIGHT, (0, home(sim)), (S // 2, home(sim) + DELTA))
    return JointTrajectorySegment(H, "jc-move", sim.time_ns, motion, lease_ns=LEASE_NS)


def _period(sim, renew: bool) -> None:
    if renew:
        sim.renew(LEASE_NS)
    sim.step(PERIOD_NS // sim.dt_ns)


def _speed(sim) -> float:
    return float(np.abs([sim.data.joint(j).qvel[0] for j in RIGHT]).max())


def test_a_segment_renewed_every_period_is_followed_to_its_end(coaster_sim):
    sim = coaster_sim
    assert sim.follow(_move(sim)) is None
    while sim.time_ns < 0.8 * S:
        _period(sim, renew=True)
    assert sim.take_expired() is None
    assert np.abs(arm_q(sim) - (home(sim) + DELTA)).max() < 2e-3


def test_a_silent_sender_stops_the_arm_within_100_ms_and_the_twin_names_its_segment(coaster_sim):
    sim = coaster_sim
    sim.follow(_move(sim))
    while sim.time_ns < 0.3 * S:
        _period(sim, renew=True)
    assert _speed(sim) > 0.3, "the arm is moving fast when its sender falls silent"
    silent_ns = sim.time_ns
    speeds = []
    while sim.time_ns < silent_ns + 0.5 * S:
        _period(sim, renew=False)
        speeds.append((sim.time_ns - silent_ns, _speed(sim)))
    late = [speed for after, speed in speeds if after >= STILL_WITHIN_NS]
    assert max(late) < 0.01, f"still moving at {max(late):.3f} rad/s {STILL_WITHIN_NS / 1e6:.0f} ms on"
    command_id, reason = sim.take_expired()
    assert command_id == "jc-move" and "lease ran out" in reason
    _period(sim, renew=True)
    assert _speed(sim) < 0.01, "a renewal after the lease ran out starts nothing"


def test_segments_without_a_lease_too_long_a_lease_or_stale_are_refused(coaster_sim):
    sim = coaster_sim
    while sim.time_ns < S:
        _period(sim, renew=False)
    now, motion = sim.time_ns, trajectory(RIGHT, (0, home(sim)))
    cases = {
        "no lease": JointTrajectorySegment(H, "a", now, motion),
        "lease too long": JointTrajectorySegment(H, "b", now, motion, lease_ns=MAX_LEASE_NS + 1),
        "stale": JointTrajectorySegment(H, "c", now - 500_000_000, motion, lease_ns=LEASE_NS),
        "too far ahead": JointTrajectorySegment(H, "d", now + 2 * S, motion, lease_ns=LEASE_NS),
    }
    for reason, segment in cases.items():
        status, said = sim.follow(segment)
        assert status == "refused" and said.startswith(reason), (reason, said)
