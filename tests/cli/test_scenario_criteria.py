"""Success criteria: comparisons, bare and negated measures, the scene's own success; bad ones refused."""

from __future__ import annotations

import pytest

from cli.scenario.criteria import evaluate, parse, plan_end_ok
from common.errors import ConfigError
from common.messages import Header, Outcome

MEASURES = ("fraction", "granules_spilled", "plug_disconnected")


def _outcome(success: bool = True, **measures: float) -> Outcome:
    return Outcome(Header("sim", 0, 0), "pour", 0, 1, success, measures)


@pytest.mark.parametrize(
    ("text", "value", "ok"),
    [
        ("fraction >= 0.9", 0.9, True),
        ("fraction >= 0.9", 0.89, False),
        ("fraction > 0.9", 0.9, False),
        ("granules_spilled <= 2", 3.0, False),
        ("granules_spilled == 0", 0.0, True),
        ("granules_spilled != 0", 0.0, False),
        ("fraction < 1e-3", 0.0, True),
        ("plug_disconnected", 1.0, True),
        ("plug_disconnected", 0.0, False),
        ("not plug_disconnected", 0.0, True),
        ("not plug_disconnected", 1.0, False),
    ],
)
def test_a_criterion_holds_on_the_measured_value(text, value, ok):
    criterion = parse(text, MEASURES)
    (judged,) = evaluate([criterion], _outcome(**{criterion.measure: value}))
    assert judged == (criterion.text, value, ok)


def test_success_is_the_scenes_own_criterion():
    criteria = [parse("success", MEASURES)]
    assert evaluate(criteria, _outcome(True))[0].ok
    assert not evaluate(criteria, _outcome(False))[0].ok


def test_a_measure_the_outcome_lacks_fails_with_no_value():
    (judged,) = evaluate([parse("fraction >= 0.9", MEASURES)], _outcome())
    assert judged.value is None and not judged.ok


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("fractoin >= 0.9", "unknown measure 'fractoin'; this scene measures: success, fraction"),
        ("fraction => 0.9", "is not a criterion"),
        ("fraction >= high", "is not a criterion"),
        ("not fraction >= 0.9", "'not' goes with a bare measure"),
        ("", "is not a criterion"),
    ],
)
def test_a_bad_criterion_is_refused_saying_what_is_valid(text, says):
    with pytest.raises(ConfigError, match=says):
        parse(text, MEASURES)


def test_the_plan_end_must_be_the_wanted_one_unless_any():
    assert plan_end_ok("finished", "finished")
    assert not plan_end_ok("finished", "timeout")
    assert plan_end_ok("any", "")
    assert plan_end_ok("aborted", "aborted")
