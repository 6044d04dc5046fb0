"""Reaction selection: of the monitors that trigger together, the highest severity wins.

"Together" is a window of sim time opened by the first trigger; at the first
sample at least ``window_s`` later the window closes and everything offered
in it goes out as *one* request of the highest policy, carrying every
trigger (two deviating objects: one geometric replan that knows both).
``exec.halt`` does not wait: it closes the window on the sample that shows it.

A window whose triggers name an object that is still moving fast (the caller
says which are) stays open until it stops, for at most ``settle_s``: a
reaction planned against a pose the object is only passing through (a coaster
flung 0.37 m in 0.1 s, seen 0.2 m along) answers a world that is gone by the
time it runs, and may find no plan where the final pose has one. The
triggers keep their stamps: what waits is the request, not the detection.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from common.messages import SEVERITY, Trigger

__all__ = ["HALT", "LAST_RESORT", "Rung", "Selector", "highest"]

HALT = "exec.halt"
LAST_RESORT = "teleop.error"


class Rung(NamedTuple):
    """One monitor's place on its ladder: ``ladder[index]`` is the policy it asks for.

    ``index == len(ladder)`` is the last resort (``teleop.error``) after the
    ladder ran out. ``step`` is ``(action_id, step_id)`` of the step an explicit
    monitor ran with, when its timeout ladder asks: the request is about that
    step, wherever the plan is by then.
    """

    monitor_id: str
    ladder: tuple[str, ...]
    index: int
    trigger: Trigger
    step: tuple[str, str] | None = None

    @property
    def policy(self) -> str:
        return self.ladder[self.index] if self.index < len(self.ladder) else LAST_RESORT

    def next(self, failed: str) -> Rung | None:
        """The rung above ``failed`` on this ladder, the last resort after it, or None when done."""
        for j in range(self.index, len(self.ladder)):
            if SEVERITY[self.ladder[j]] > SEVERITY[failed]:
                return self._replace(index=j)
        if SEVERITY[failed] < SEVERITY[LAST_RESORT]:
            return self._replace(index=len(self.ladder))
        return None


def highest(rungs: Iterable[Rung]) -> str:
    """The most severe policy asked for."""
    return max((r.policy for r in rungs), key=SEVERITY.__getitem__)


class Selector:
    """Collects triggers over a sim-time window; hands back the batch when it closes."""

    def __init__(self, window_s: float, settle_s: float = 0.0) -> None:
        self.window_ns = round(window_s * 1e9)
        self.settle_ns = round(settle_s * 1e9)
        self._batch: list[Rung] = []
        self._opened_ns = 0

    def offer(self, rungs: list[Rung], now_ns: int, moving: frozenset[str] = frozenset()) -> list[Rung]:
        """Add this sample's triggers; return the batch if the window closes now, else [].

        ``moving``: the objects observed moving fast on this sample."""
        if rungs and not self._batch:
            self._opened_ns = now_ns
        self._batch += rungs
        if not self._batch:
            return []
        halting = any(r.policy == HALT for r in rungs)
        waited = now_ns - self._opened_ns
        settling = waited < self.settle_ns and any(_names(r.trigger) & moving for r in self._batch)
        if halting or (waited >= self.window_ns and not settling):
            batch, self._batch = self._batch, []
            return batch
        return []

    def drop(self, monitor_ids: set[str]) -> None:
        """Forget triggers of monitors that went away before the window closed."""
        self._batch = [r for r in self._batch if r.monitor_id not in monitor_ids]


def _names(trigger: Trigger) -> set[str]:
    """The objects a trigger states a pose of."""
    return {*trigger.observed, *trigger.offsets}
