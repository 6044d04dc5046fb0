"""The stall bench runs end to end: round trips go on while a subscriber of everything is stopped (a
round trip with no answer within 2 s fails it); no timing asserted, the bench prints its ratios."""

from __future__ import annotations

import math

from benchmarks.stall import run


def test_round_trips_go_on_while_a_subscriber_of_everything_is_stopped():
    figures = run(rounds=150, load_hz=100.0)["stall"]
    for name in ("p50", "p99", "safety_p99"):
        ratio = figures[f"{name}_ratio"]
        assert math.isfinite(ratio) and ratio > 0, (name, figures)
