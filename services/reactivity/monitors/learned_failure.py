"""``learned_failure``: the failure detector judges the running action likely to fail.

State: ``verdict`` (the latest verdict for the running action, matched by
plan and action id) or ``verdict(action_name)`` (only verdicts for actions of
that name). Triggers when the failure probability is above ``threshold`` (for
``debounce_s``); no verdict yet means no decision.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from common.messages import DetectorVerdict
from services.reactivity.conditions import Condition, Literal
from services.reactivity.monitors.base import Context, Measure, MonitorFunction, Param, single_atom
from services.reactivity.snapshot import Snapshot

__all__ = ["LearnedFailure"]


def _verdict(snap: Snapshot, only: str) -> DetectorVerdict | None:
    exp = snap.expected
    verdict = snap.verdicts.get(exp.action_id)
    if verdict is None or verdict.plan_id != exp.plan_id:
        return None
    if only and verdict.action_name != only:
        return None
    return verdict


class LearnedFailure(MonitorFunction):
    name = "learned_failure"
    summary = "the detector's failure probability for the running action is over a threshold"
    params: ClassVar[dict[str, Param]] = {
        "threshold": Param(0.5, "failure probability above which the action counts as failing", 0, 1),
    }

    @classmethod
    def check_state(cls, state: Condition) -> None:
        single_atom(state, {"verdict": ("[action_name]",)}, cls.name)

    def prepare(self, states: list[tuple[Literal, ...]]) -> list[str]:
        return [str(lit.atom.args[0]) if lit.atom.args else "" for (lit,) in states]

    def measure(
        self, prepared: list[str], snap: Snapshot, params: dict[str, np.ndarray], memory: np.ndarray
    ) -> Measure:
        found = [_verdict(snap, only) for only in prepared]
        value = np.array([np.nan if v is None else v.failure for v in found], dtype=float)
        violated = value > params["threshold"]  # NaN (no verdict) compares False
        clear = value <= params["threshold"]
        return Measure(value, params["threshold"], violated, clear)

    def context(self, prepared: list[str], snap: Snapshot, row: int) -> Context:
        verdict = _verdict(snap, prepared[row])
        model = f" ({verdict.model})" if verdict and verdict.model else ""
        failure = verdict.failure if verdict else float("nan")
        return Context(detail=f"detector{model} gives {snap.expected.action_name} failure p={failure:.2f}")
