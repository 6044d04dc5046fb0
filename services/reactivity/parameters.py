"""The parameter hierarchy of an RT: default, then per action type, then per arguments or bindings.

Sets cascade: the function's own defaults, the RT's ``default``, the action's
``params``, then every ``args`` override whose ``match`` holds, least specific
first, so the most specific matching set has the last word on each parameter
it names. Specificity is the number of ``match`` entries; of equally specific
overrides the one listed first wins. A ``match`` key is an action argument
(``target``) or, with a leading ``?``, a variable of the monitor's binding
(``?object``). Each value remembers the level it came from.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

from services.reactivity.monitors.base import Param
from services.reactivity.template import ArgsOverride, Parameters

__all__ = ["FUNCTION_DEFAULT", "Level", "Resolved", "levels", "resolve"]

FUNCTION_DEFAULT = "function default"


class Level(NamedTuple):
    """One set of the hierarchy that applies: where it is in the RT, and what it sets."""

    source: str
    params: Mapping[str, float]
    match: Mapping[str, str] = {}


class Resolved(NamedTuple):
    """The parameters in effect and, per parameter, the level that set it."""

    values: dict[str, float]
    sources: dict[str, str]
    level: str = FUNCTION_DEFAULT
    """The most specific level that set anything."""


def _matches(override: ArgsOverride, args: Mapping[str, str], binding: Mapping[str, str]) -> bool:
    for key, want in override.match.items():
        got = binding.get(key[1:]) if key.startswith("?") else args.get(key)
        if got != want:
            return False
    return True


def levels(
    params: Parameters, action: str, args: Mapping[str, str], binding: Mapping[str, str]
) -> list[Level]:
    """The sets that apply to ``action(args)`` with ``binding``, least specific first."""
    out = [Level("default", params.default)]
    for_action = params.actions.get(action)
    if for_action is None:
        return out
    out.append(Level(f"actions.{action}", for_action.params))
    found = [(i, o) for i, o in enumerate(for_action.args) if _matches(o, args, binding)]
    found.sort(key=lambda item: (len(item[1].match), -item[0]))
    out += [Level(f"actions.{action}.args[{i}]", o.params, o.match) for i, o in found]
    return out


def resolve(
    function_params: Mapping[str, Param],
    params: Parameters,
    action: str,
    args: Mapping[str, str],
    binding: Mapping[str, str],
) -> Resolved:
    values = {k: p.default for k, p in function_params.items() if p.default is not None}
    sources = dict.fromkeys(values, FUNCTION_DEFAULT)
    most_specific = FUNCTION_DEFAULT
    for level in levels(params, action, args, binding):
        values.update(level.params)
        sources.update(dict.fromkeys(level.params, level.source))
        if level.params:
            most_specific = level.source
    return Resolved(values, sources, most_specific)
