"""The end-to-end tests' stacks and episodes: real stacks brought up through the supervisor as
``rtamp run`` brings one, episodes run through :func:`cli.run.run_episode`.

One stack serves every episode of a mode (each episode's reset sets the scene and the seed), and
only one runs at a time: on two CPUs a second lockstep twin, stepping as fast as its peers ack,
would slow the first. Asking for the other mode takes the running stack down first, so the test
files run the reactive episodes first (``test_reactive``, ``test_replay``), then the open-loop ones
(``test_without_reactions``).
"""

from __future__ import annotations

import contextlib
import operator
from pathlib import Path

import msgspec

from cli.access import OPERATOR
from cli.options import join
from cli.run import own_stack, run_episode, stack_settings
from cli.scenario import Loaded, RunResult, find, load
from common.bus import Bus

__all__ = ["ROBOT", "Stacks", "check_physics", "episode", "scenario", "shown"]

ROBOT = "sim"
EPISODE_WALL_S = 90.0
OPS = {">=": operator.ge, "<=": operator.le, "<": operator.lt, ">": operator.gt, "==": operator.eq}


class Stacks:
    """At most one stack up at a time, in the mode the last test asked for; a bus on it."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.mode = ""
        self._up = contextlib.ExitStack()
        self.bus: Bus | None = None

    def on(self, mode: str) -> Bus:
        """A bus on a stack whose executor runs in ``mode`` (with the shipped RTs)."""
        if mode != self.mode:
            self.close()
            settings = stack_settings(scenario("pour"), mode=mode, seed=0, recording=f"{mode}.mcap")
            router = self._up.enter_context(own_stack(self.root / mode, ROBOT, settings, quiet=True))
            self.bus = self._up.enter_context(join(router, ROBOT, OPERATOR, run_dir=self.root / mode))
            self.mode = mode
        return self.bus

    def close(self) -> None:
        self._up.close()
        self.mode, self.bus = "", None


def scenario(name: str) -> Loaded:
    return load(find(name))


def episode(stacks: Stacks, name: str, mode: str) -> RunResult:
    """One episode of the shipped scenario ``name`` with its own seed, on the stack of ``mode``."""
    return run_episode(stacks.on(mode), scenario(name), mode=mode, wall_timeout_s=EPISODE_WALL_S)


def shown(result: RunResult) -> str:
    """The result for an assertion message (latencies left out: they are long and beside the point)."""
    return msgspec.json.encode(msgspec.structs.replace(result, latency=[])).decode()[:2500]


def check_physics(result: RunResult, expected: list[tuple[str, str, float]]) -> None:
    """Each ``(measure, op, value)`` holds for the twin's outcome."""
    for measure, op, value in expected:
        got = result.outcome.get(measure)
        assert got is not None and OPS[op](got, value), f"{measure} {got} not {op} {value}: {shown(result)}"
