"""The activation grammar: parsing, errors that name the column, and matching with variables."""

from __future__ import annotations

import pytest

from services.reactivity.conditions import ConditionError, Var, match, parse

VIEWS = {
    "observed": {"connected": frozenset({("plug", "socket")}), "pose": frozenset({("a",), ("b",)})},
    "expected": {
        "bound": frozenset({("a", "right")}),
        "pose": frozenset({("a",), ("b",), ("c",)}),
        "action": frozenset({("pour",)}),
        "arg": frozenset({("target", "b")}),
    },
}


def test_parses_sources_negation_variables_and_constants():
    cond = parse("action(pour) and observed: not connected(?plug, socket)")
    first, second = cond.literals
    assert (first.source, first.negated, first.atom.predicate, first.atom.args) == (
        "expected",
        False,
        "action",
        ("pour",),
    )
    assert (second.source, second.negated, second.atom.args) == ("observed", True, (Var("plug"), "socket"))


def test_a_literal_without_source_reads_the_observed_state_and_zero_arity_atoms_need_no_parentheses():
    cond = parse("estop")
    assert cond.literals[0].source == "observed" and cond.literals[0].atom.args == ()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("bound(?o", r"column 9: expected ',' or '\)' in the arguments of bound, found the end"),
        ("bound(?o,,x)", r"column 10: expected an argument of bound"),
        ("bound(?o) or x", r"column 11: expected 'and' or the end, found 'or'"),
        ("bound(?o) and", r"column 14: expected a predicate name"),
        ("not and", r"column 5: 'and' is a keyword"),
        ("bound($)", r"column 7: unexpected '\$'"),
        ("  ", r"the condition is empty"),
    ],
)
def test_a_malformed_condition_names_the_column_and_what_was_expected(text, message):
    with pytest.raises(ConditionError, match=message):
        parse(text)


def test_each_binding_of_the_positive_literals_is_one_match():
    assert sorted(b["o"] for b in match(parse("expected: pose(?o)"), VIEWS)) == ["a", "b", "c"]


def test_negation_with_an_anonymous_variable_means_for_no_value():
    found = match(parse("expected: pose(?o) and expected: not bound(?o, ?_hand)"), VIEWS)
    assert sorted(b["o"] for b in found) == ["b", "c"]


def test_a_join_binds_a_variable_consistently_across_literals():
    found = match(parse("expected: pose(?o) and observed: pose(?o) and arg(target, ?o)"), VIEWS)
    assert found == [{"o": "b"}]


def test_the_running_action_gates_a_condition():
    assert match(parse("action(pour) and expected: bound(?o, ?h)"), VIEWS) == [{"o": "a", "h": "right"}]
    assert match(parse("action(pick) and expected: bound(?o, ?h)"), VIEWS) == []


def test_a_ground_negated_literal_over_a_missing_fact_holds():
    assert match(parse("observed: not connected(plug, other)"), VIEWS) == [{}]
    assert match(parse("observed: not connected(plug, socket)"), VIEWS) == []
