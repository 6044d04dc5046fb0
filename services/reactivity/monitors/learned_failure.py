"""``learned_failure``: the failure detector judges the running action likely to fail.

State: ``verdict`` (the latest verdict for the running action, live or final, matched by plan and
action id), ``verdict(action_name)`` (only verdicts for actions of that name) or
``verdict(action_name, label)`` (only verdicts of that basic action, e.g. ``verdict(place, transport)``:
the carry of a place, not its lowering). ``final_verdict`` with the same arguments reads only the
verdict judged at an execution's end (the seed's sensing interface), never a live one. Triggers when the
failure probability is above ``threshold`` (for ``debounce_s``); no verdict yet, one that does not
match, or an unavailable one (the detector has no model) means no decision.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import numpy as np

from common.messages import DetectorVerdict
from services.reactivity.conditions import Condition, Literal
from services.reactivity.monitors.base import Context, Measure, MonitorFunction, Param, single_atom
from services.reactivity.snapshot import Snapshot

__all__ = ["LearnedFailure"]

_ARGS = ("[action_name]", "[label]")


class _Wanted(NamedTuple):
    """Which verdicts an instance reads: final ones only, of an action name, of a label (``""``: any)."""

    final: bool
    action_name: str
    label: str


def _verdict(snap: Snapshot, wanted: _Wanted) -> DetectorVerdict | None:
    exp = snap.expected
    verdict = snap.verdicts.get(exp.action_id)
    if verdict is None or verdict.plan_id != exp.plan_id or not verdict.available:
        return None
    if (wanted.final and not verdict.final) or wanted.action_name not in ("", verdict.action_name):
        return None
    return verdict if wanted.label in ("", verdict.label) else None


class LearnedFailure(MonitorFunction):
    name = "learned_failure"
    summary = "the detector's failure probability for the running action is over a threshold"
    params: ClassVar[dict[str, Param]] = {
        "threshold": Param(0.5, "failure probability above which the action counts as failing", 0, 1),
    }

    @classmethod
    def check_state(cls, state: Condition) -> None:
        single_atom(state, {"verdict": _ARGS, "final_verdict": _ARGS}, cls.name)

    def prepare(self, states: list[tuple[Literal, ...]]) -> list[_Wanted]:
        wanted = []
        for (lit,) in states:
            args = [str(a) for a in lit.atom.args] + ["", ""]
            wanted.append(_Wanted(lit.atom.predicate == "final_verdict", args[0], args[1]))
        return wanted

    def measure(
        self, prepared: list[_Wanted], snap: Snapshot, params: dict[str, np.ndarray], memory: np.ndarray
    ) -> Measure:
        found = [_verdict(snap, wanted) for wanted in prepared]
        value = np.array([np.nan if v is None else v.failure for v in found], dtype=float)
        violated = value > params["threshold"]  # NaN (no verdict) compares False
        clear = value <= params["threshold"]
        return Measure(value, params["threshold"], violated, clear)

    def context(self, prepared: list[_Wanted], snap: Snapshot, row: int) -> Context:
        verdict = _verdict(snap, prepared[row])
        if verdict is None:
            return Context(detail=f"detector gives no verdict for {snap.expected.action_name}")
        model = f" ({verdict.model})" if verdict.model else ""
        when = "at its end" if verdict.final else "so far"
        return Context(
            detail=f"detector{model} gives {verdict.action_name} {verdict.label} {when} failure "
            f"p={verdict.failure:.2f}"
        )
