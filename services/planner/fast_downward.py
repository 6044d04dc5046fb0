"""Fast Downward as the task planner runs it: every solve in its own directory.

Fast Downward's driver writes its translated task (``output.sas``) into the
current directory, so two solves at once in one directory (a campaign's
workers, a test beside a benchmark, two planners of one run) read each other's
task and return plans naming objects of the other problem. Unified Planning
already gives each solve a temporary directory for the domain, problem and plan
files; the translated task goes there too.
"""

from __future__ import annotations

from pathlib import Path

from up_fast_downward.fast_downward import FastDownwardPDDLPlanner

__all__ = ["ENGINE_NAME", "IsolatedFastDownward"]

ENGINE_NAME = "fast-downward-isolated"
"""The name the task planner registers this engine under in its Unified Planning environment."""


class IsolatedFastDownward(FastDownwardPDDLPlanner):
    """Fast Downward (lama-first) with its translated task beside the plan file, not in the cwd."""

    @property
    def name(self) -> str:
        return ENGINE_NAME

    def _base_cmd(self, plan_filename: str) -> list[str]:
        cmd = super()._base_cmd(plan_filename)
        return [*cmd[:2], "--sas-file", str(Path(plan_filename).parent / "output.sas"), *cmd[2:]]
