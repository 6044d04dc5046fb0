"""``fact``: a symbolic assumption must hold, e.g. ``observed: not estop``.

The state is a condition in the activation grammar, grounded with the
instance's binding; the monitor triggers when it stops holding (for
``debounce_s``). Value 1 means broken, 0 holds. Results are reused while the
fact views are unchanged, which is most samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.reactivity.conditions import Condition, Literal, match
from services.reactivity.monitors.base import Context, Measure, MonitorFunction
from services.reactivity.snapshot import Snapshot

__all__ = ["FactMonitor"]


class _Prepared:
    def __init__(self, states: list[tuple[Literal, ...]]) -> None:
        self.conditions = [Condition(" and ".join(map(str, lits)), lits) for lits in states]
        self.views: Any = None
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
        views = tuple(snap.views.values())
        last = prepared.views
        if prepared.result is None or any(a is not b for a, b in zip(views, last, strict=True)):
            prepared.views = views
            broken = np.array([not match(c, snap.views) for c in prepared.conditions], dtype=bool)
            prepared.result = Measure(broken.astype(float), np.full(len(broken), 0.5), broken, ~broken)
        return prepared.result

    def context(self, prepared: _Prepared, snap: Snapshot, row: int) -> Context:
        return Context(detail=f"assumption broken: {prepared.conditions[row].text}")
