"""Why the arms are held: every reason at once, so motion resumes only when the last one goes.

Reasons are keyed: ``halt:<request>`` (a latched ``exec.halt``), ``operator``
(paused for an answer), ``pending`` (a ``geom.replan``/``symb.replan`` in
flight), ``replan`` (waiting for a new plan), ``verdict`` (waiting for the
detector's verdict on the action just finished, or for the reaction to a
failed one), ``reactivity`` and ``twin`` (the fail-safe). ``pending``,
``replan``, ``operator`` and ``verdict`` belong to a plan and go with it.
"""

from __future__ import annotations

from services.executor.config import State

__all__ = ["PLAN_HOLDS", "Holds"]

PLAN_HOLDS = ("pending", "replan", "operator", "verdict")
"""Hold reasons that end with the plan they were for."""


class Holds:
    """The hold reasons standing now, each with the words that explain it."""

    def __init__(self) -> None:
        self._why: dict[str, str] = {}

    def __bool__(self) -> bool:
        return bool(self._why)

    def __contains__(self, key: str) -> bool:
        return key in self._why

    def add(self, key: str, why: str) -> bool:
        """Add (or re-word) a reason; True when it is the first, i.e. the arms must stop now."""
        first = not self._why
        self._why[key] = why
        return first

    def drop(self, key: str) -> bool:
        """Drop a reason; True when it was the last one, i.e. the arms may move again."""
        return self._why.pop(key, None) is not None and not self._why

    def forget_plan(self) -> None:
        """The plan ended or gave way: its own reasons go (without moving anything)."""
        for key in PLAN_HOLDS:
            self._why.pop(key, None)

    def state(self) -> tuple[State, str] | None:
        """The state the reasons put the executor in, and why; None when nothing holds."""
        for prefix, state in (("halt:", "halted"), ("operator", "paused")):
            for key, why in self._why.items():
                if key.startswith(prefix):
                    return state, why
        if self._why:
            return "holding", next(iter(self._why.values()))
        return None
