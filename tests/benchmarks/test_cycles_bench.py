"""Up and down a few times at load: no process is ever SIGKILLed (its shutdown hung or it ignored
SIGTERM); how long each down takes is the bench's figure, not asserted here."""

from __future__ import annotations

from benchmarks.cycles import run


def test_no_process_is_sigkilled_over_a_few_ups_and_downs_on_a_loaded_machine():
    figures = run(cycles=3, busy=2)["cycles"]
    assert figures["sigkilled"] == 0, figures["killed"]
    assert figures["down_max_s"] > 0
