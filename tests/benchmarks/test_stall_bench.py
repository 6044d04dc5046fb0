"""The stall bench runs end to end: round trips go on while a subscriber of everything is stopped (a
round trip with no answer within 2 s fails it); no timing asserted, the bench prints its ratios."""

from __future__ import annotations

import math

import pytest

from benchmarks.stall import run
from common.errors import RtampError


def test_round_trips_go_on_while_a_subscriber_of_everything_is_stopped():
    figures = run(rounds=150, load_hz=100.0)["stall"]
    for name in ("p50", "p99", "safety_p99"):
        ratio = figures[f"{name}_ratio"]
        assert math.isfinite(ratio) and ratio > 0, (name, figures)


def test_with_zenohs_own_wait_a_stopped_subscriber_stalls_the_bus_and_the_bench_says_so():
    """The bench can fail: a router that waits 5 s for a stuck reader (zenoh's default) leaves a round
    trip unanswered past the bench's 10 s."""
    with pytest.raises(RtampError, match="the bus stalled"):
        run(rounds=150, load_hz=100.0, stuck_close_ms=5000)
