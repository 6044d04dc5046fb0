"""``fact``: a symbolic assumption must hold, e.g. ``observed: not estop``.

The state is a condition in the activation grammar, grounded with the
instance's binding; the monitor triggers when it stops holding (for
``debounce_s``). Value 1 means broken, 0 holds. Results are reused while the
fact views are unchanged, which is most samples.
"""

from __future__ import annotations

import numpy as np

from services.reactivity.conditions import Condition, Literal
from services.reactivity.monitors.base import Conditions, Context, Measure, MonitorFunction
from services.reactivity.snapshot import Snapshot

__all__ = ["FactMonitor"]


class _Prepared:
    def __init__(self, states: list[tuple[Literal, ...]]) -> None:
        self.conditions = Conditions(states)
        self.holds: np.ndarray | None = None
        self.result: Measure | None = None


class FactMonitor(MonitorFunction):
    name = "fact"
    summary = "a symbolic condition over observed/expected facts must hold"

    @classmethod
    def check_state(cls, state: Condition) -> None:
        """Every condition in the grammar is a state this function can read."""

    def prepare(self, states: list[tuple[Literal, ...]]) -> _Prepared:
        return _Prepared(states)

    def measure(
        self, prepared: _Prepared, snap: Snapshot, params: dict[str, np.ndarray], memory: np.ndarray
    ) -> Measure:
        holds = prepared.conditions.holds(snap)
        if prepared.result is None or holds is not prepared.holds:
            prepared.holds, broken = holds, ~holds
            prepared.result = Measure(broken.astype(float), np.full(len(broken), 0.5), broken, holds)
        return prepared.result

    def context(self, prepared: _Prepared, snap: Snapshot, row: int) -> Context:
        return Context(detail=f"assumption broken: {prepared.conditions.text(row)}")
