"""Symbolic views of the observed and expected state, for activation conditions and ``fact`` monitors.

Besides the facts the twin and the plan state, each view holds a few atoms
derived from the messages, so conditions can speak of them in the same
grammar:

* both: ``pose(o)`` for every object the state has a pose for;
* observed: ``estop`` while the emergency stop is pressed;
* expected: ``in_hand(o, hand)`` for every expected in-hand object,
  ``action(name)``, ``arg(key, value)`` for each action argument, ``step(kind)``.

Views are rebuilt only when their inputs change; an unchanged view is the same
object, which lets the activation skip matching altogether.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from typing import Any

from common.messages import ExpectedState, Fact, ObservedState
from services.reactivity.conditions import FactIndex

__all__ = ["ViewCache", "expected_view", "observed_view"]


def _index(facts: Iterable[Fact], derived: Iterable[tuple[str, tuple[str, ...]]]) -> FactIndex:
    table: dict[str, set[tuple[str, ...]]] = defaultdict(set)
    for fact in facts:
        if fact.value:
            table[fact.predicate].add(tuple(fact.args))
    for predicate, args in derived:
        table[predicate].add(args)
    return {p: frozenset(v) for p, v in table.items()}


def observed_view(obs: ObservedState) -> FactIndex:
    derived = [("pose", (name,)) for name in obs.objects]
    if obs.estop:
        derived.append(("estop", ()))
    return _index(obs.facts, derived)


def expected_view(exp: ExpectedState) -> FactIndex:
    derived = [("pose", (name,)) for name in exp.objects]
    derived += [("in_hand", (name, held.hand)) for name, held in exp.in_hand.items()]
    derived += [("arg", (k, v)) for k, v in exp.action_args.items()]
    if exp.action_name:
        derived.append(("action", (exp.action_name,)))
    if exp.step_kind:
        derived.append(("step", (exp.step_kind,)))
    return _index(exp.facts, derived)


def _observed_inputs(obs: ObservedState) -> tuple[Any, ...]:
    return (obs.facts, obs.estop, obs.objects.keys())


def _expected_inputs(exp: ExpectedState) -> tuple[Any, ...]:
    held = [(name, h.hand) for name, h in exp.in_hand.items()]
    return (exp.facts, exp.objects.keys(), held, exp.action_name, exp.action_args, exp.step_kind)


class ViewCache:
    """The two views of the latest messages; a view is rebuilt only when what it is made of changed."""

    def __init__(self) -> None:
        self._inputs: dict[str, tuple[Any, ...] | None] = {"observed": None, "expected": None}
        self._views: dict[str, FactIndex] = {"observed": {}, "expected": {}}

    def views(self, obs: ObservedState, exp: ExpectedState) -> dict[str, FactIndex]:
        self._refresh("observed", _observed_inputs(obs), lambda: observed_view(obs))
        self._refresh("expected", _expected_inputs(exp), lambda: expected_view(exp))
        return dict(self._views)

    def _refresh(self, source: str, inputs: tuple[Any, ...], build: Any) -> None:
        if self._inputs[source] != inputs:
            self._inputs[source] = inputs
            self._views[source] = build()
