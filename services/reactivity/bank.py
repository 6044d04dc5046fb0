"""All instances of one monitoring function, evaluated together on each sample.

The bank keeps per-instance columns (parameters, debounce timer, memory,
armed flag) as numpy arrays, so one sample costs one batched measurement
whatever the number of instances. Columns are rebuilt only when the set of
instances or their parameters change, carrying each instance's timer, memory
and armed flag over by id. Debouncing is in sim time: an instance fires on a
sample where its assumption is violated, has not been clear since the first
violation at least ``debounce_s`` ago, and is armed. Firing disarms it until
:meth:`rearm`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.reactivity.instances import Instance
from services.reactivity.monitors import Measure, MonitorFunction
from services.reactivity.snapshot import Snapshot

__all__ = ["Bank"]


def _carry(old: np.ndarray, keep: np.ndarray, fill: Any) -> np.ndarray:
    """Row ``i`` of the result is ``old[keep[i]]``, or ``fill`` where ``keep[i]`` is -1 (a new instance)."""
    out = np.full((len(keep), *old.shape[1:]), fill, dtype=old.dtype)
    known = keep >= 0
    out[known] = old[keep[known]]
    return out


class Bank:
    """The instances of one monitoring function, as columns."""

    def __init__(self, function: type[MonitorFunction]) -> None:
        self.function = function()
        self._param_names = list(function.parameters())
        self.instances: list[Instance] = []
        self._rows: dict[str, int] = {}
        self._prepared: Any = None
        self._params: dict[str, np.ndarray] = {}
        self._debounce_ns = np.empty(0)
        self.since_ns = np.empty(0, dtype=np.int64)
        self.memory = np.empty((0, *np.shape(self.function.memory_start)))
        self.armed = np.empty(0, dtype=bool)
        self.last: Measure | None = None

    def __len__(self) -> int:
        return len(self.instances)

    def sync(self, instances: list[Instance]) -> None:
        """Take these instances (grouped by the kind of state they read, which lets a function
        evaluate each kind as one slice), keeping the state of those already here."""
        old_rows, since, memory, armed = self._rows, self.since_ns, self.memory, self.armed
        instances = sorted(instances, key=lambda inst: inst.state[0].atom.predicate if inst.state else "")
        self.instances = instances
        self._rows = {inst.id: i for i, inst in enumerate(instances)}
        keep = np.array([old_rows.get(inst.id, -1) for inst in instances], dtype=np.intp)
        self.since_ns = _carry(since, keep, -1)
        self.memory = _carry(memory, keep, self.function.memory_start)
        self.armed = _carry(armed, keep, True)
        self._prepared = self.function.prepare([inst.state for inst in instances])
        self.refresh_params()
        self.last = None

    def refresh_params(self) -> None:
        """Rebuild the parameter columns from the instances' resolved parameters."""
        values = [inst.params.values for inst in self.instances]
        self._params = {name: np.array([v[name] for v in values], dtype=float) for name in self._param_names}
        self._debounce_ns = np.round(self._params["debounce_s"] * 1e9)

    def evaluate(self, snap: Snapshot) -> list[int]:
        """Measure every instance on ``snap``; return the rows that fire now (and disarm them)."""
        if not self.instances:
            return []
        m = self.function.measure(self._prepared, snap, self._params, self.memory)
        self.last = m
        since = self.since_ns
        if not m.violated.any():  # the common case: nothing to time, at most timers to reset
            since[m.clear] = -1
            return []
        since[m.violated & (since < 0)] = snap.now_ns
        since[m.clear] = -1
        fire = self.armed & m.violated & (since >= 0) & (snap.now_ns - since >= self._debounce_ns)
        rows = np.flatnonzero(fire).tolist()
        self.armed[rows] = False
        return rows

    def row(self, monitor_id: str) -> int | None:
        return self._rows.get(monitor_id)

    def rearm(self, monitor_id: str) -> None:
        """Ready the instance to fire again, from scratch (timer and memory reset)."""
        row = self._rows.get(monitor_id)
        if row is not None:
            self.armed[row] = True
            self.since_ns[row] = -1
            self.memory[row] = self.function.memory_start

    def is_clear(self, monitor_id: str) -> bool:
        row = self._rows.get(monitor_id)
        return row is None or self.last is None or bool(self.last.clear[row])

    def context(self, snap: Snapshot, row: int) -> Any:
        return self.function.context(self._prepared, snap, row)

    def reading(self, row: int) -> tuple[float, float]:
        """``(value, threshold)`` of instance ``row`` on the last sample; NaN when there was none."""
        if self.last is None:
            return float("nan"), float("nan")
        n = len(self.instances)
        return float(np.broadcast_to(self.last.value, n)[row]), float(
            np.broadcast_to(self.last.threshold, n)[row]
        )

    def readings(self) -> tuple[list[float], list[float]]:
        """Values and thresholds of every instance on the last sample, as floats (NaN: none yet)."""
        n = len(self.instances)
        if self.last is None:
            return [float("nan")] * n, [float("nan")] * n
        return np.broadcast_to(self.last.value, n).tolist(), np.broadcast_to(self.last.threshold, n).tolist()
