"""Fixtures of the end-to-end tests: their stacks (see :mod:`tests.e2e.episodes`; down once the last
end-to-end test ran, since an idle lockstep stack ticks as fast as its peers ack and would slow every
test after it), and a table of every episode's result printed at the end of the session."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from cli.scenario import RunResult
from tests.e2e.episodes import Stacks

_RESULTS: list[RunResult] = []


@pytest.fixture(scope="package")
def stacks(tmp_path_factory) -> Iterator[Stacks]:
    stacks = Stacks(tmp_path_factory.mktemp("e2e"))
    try:
        yield stacks
    finally:
        stacks.close()


@pytest.fixture
def reported() -> list[RunResult]:
    """Results a test puts here are shown in the session's summary."""
    return _RESULTS


def pytest_terminal_summary(terminalreporter) -> None:
    if not _RESULTS:
        return
    terminalreporter.section("end-to-end episodes")
    for r in _RESULTS:
        measures = ", ".join(f"{k} {v:.4g}" for k, v in r.outcome.items())
        policies = ", ".join(f"{k} x{v}" for k, v in r.reactions.policies.items()) or "none"
        terminalreporter.write_line(
            f"{r.scenario:17} {r.mode:9} seed {r.seed}: success {r.success}, plan {r.plan.end}; {measures}; "
            f"policies {policies}; {r.sim_s:.2f} s sim, {r.wall_s:.1f} s wall"
        )
