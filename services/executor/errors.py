"""The executor's errors, in the project's one exception tree (:mod:`common.errors`).

Their messages are the ``reason`` the executor publishes when it refuses
something, so each names the plan, action, step and field that was wrong and
what would have been valid.
"""

from __future__ import annotations

from common.errors import RtampError

__all__ = ["ExecutorError", "PlanRejected", "UpdateRefused"]


class ExecutorError(RtampError):
    """Root of the executor's errors."""


class PlanRejected(ExecutorError):
    """A plan (or the actions of an update) cannot be run; nothing of it was run."""


class UpdateRefused(ExecutorError):
    """A plan update does not apply to the plan as it runs (another plan, a stale revision, past it)."""
