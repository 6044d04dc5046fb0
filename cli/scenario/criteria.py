"""Success criteria of a scenario: conditions on the twin's outcome measures, and the plan's end.

A criterion is ``MEASURE OP NUMBER`` (``fraction >= 0.9``,
``bottle_coaster_distance_m <= 0.02``), a bare ``MEASURE`` (true when it is
not 0, e.g. ``plug_disconnected``) or ``not MEASURE``. ``success`` stands for
the scene's own criterion (``Outcome.success``). Measures are judged on the
physical Outcome the twin measures, never on what the plan believes.
"""

from __future__ import annotations

import operator
import re
from collections.abc import Callable, Iterable
from typing import NamedTuple

from common.errors import ConfigError
from common.messages import Outcome

__all__ = ["SCENE_SUCCESS", "Criterion", "Judged", "evaluate", "parse", "plan_end_ok"]

SCENE_SUCCESS = "success"
"""The pseudo-measure for the scene's own success criterion."""

_OPS: dict[str, Callable[[float, float], bool]] = {
    ">=": operator.ge,
    "<=": operator.le,
    "==": operator.eq,
    "!=": operator.ne,
    ">": operator.gt,
    "<": operator.lt,
}
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FORM = re.compile(
    rf"^\s*(?:(?P<not>not)\s+)?(?P<measure>[A-Za-z_]\w*)\s*"
    rf"(?:(?P<op>>=|<=|==|!=|>|<)\s*(?P<value>{_NUMBER}))?\s*$"
)
_EXAMPLE = "write MEASURE OP NUMBER (fraction >= 0.9), MEASURE (plug_disconnected) or not MEASURE"


class Criterion(NamedTuple):
    """One parsed criterion; ``op`` None means "the measure is true" (``negated``: false)."""

    text: str
    measure: str
    op: str | None = None
    value: float = 0.0
    negated: bool = False

    def holds(self, measured: float) -> bool:
        if self.op is None:
            return (measured != 0.0) != self.negated
        return _OPS[self.op](measured, self.value)


class Judged(NamedTuple):
    """A criterion with the value measured and whether it held."""

    criterion: str
    value: float | None
    ok: bool


def parse(text: str, measures: Iterable[str]) -> Criterion:
    """Parse ``text``; ``measures`` are the names the scene's Outcome reports (``success`` is added)."""
    match = _FORM.match(text)
    if match is None:
        raise ConfigError(f"{text!r} is not a criterion; {_EXAMPLE}")
    if match["not"] and match["op"]:
        raise ConfigError(f"{text!r}: 'not' goes with a bare measure; write the comparison the other way")
    known = [SCENE_SUCCESS, *measures]
    if match["measure"] not in known:
        raise ConfigError(f"unknown measure {match['measure']!r}; this scene measures: {', '.join(known)}")
    value = float(match["value"]) if match["value"] is not None else 0.0
    return Criterion(text.strip(), match["measure"], match["op"], value, bool(match["not"]))


def _measured(outcome: Outcome, measure: str) -> float | None:
    if measure == SCENE_SUCCESS:
        return float(outcome.success)
    return outcome.measures.get(measure)


def evaluate(criteria: Iterable[Criterion], outcome: Outcome) -> list[Judged]:
    """Each criterion judged on ``outcome``; a measure the outcome lacks fails (value None)."""
    judged = []
    for c in criteria:
        value = _measured(outcome, c.measure)
        judged.append(Judged(c.text, value, value is not None and c.holds(value)))
    return judged


def plan_end_ok(wanted: str, ended: str) -> bool:
    """Whether the plan ended as the scenario wants (``any`` accepts every end, even none)."""
    return wanted == "any" or wanted == ended
