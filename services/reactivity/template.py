"""The Reaction Template file format, as strict Structs (the schema editors complete from).

An RT is data: *activation* (when a monitor runs), *monitoring* (which
function compares which state), *reaction* (the escalating ladders) and
*parameters* (a default set with overrides per action type, then per action
argument or binding). ``docs/reaction_templates.md`` explains every field.
"""

from __future__ import annotations

from typing import Annotated

import msgspec

from common.messages.reactivity import Policy

__all__ = [
    "ActionParameters",
    "ArgsOverride",
    "Monitoring",
    "Parameters",
    "Reaction",
    "ReactionTemplate",
    "json_schema",
]

ParamSet = dict[str, float]
"""Parameter name -> number (metres, radians, seconds, probabilities: the function says which)."""


class Monitoring(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Which monitoring function runs, and on which state (``in_hand(?object, ?hand)``)."""

    function: Annotated[str, msgspec.Meta(min_length=1, description="A registered name or module:Class.")]
    state: Annotated[str, msgspec.Meta(description="What the function reads, in the condition grammar.")]


class Reaction(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The ladders: ``trigger`` in escalating order; ``timeout`` for explicit monitors only."""

    trigger: list[Policy] = []
    timeout: list[Policy] = []
    timeout_s: Annotated[float, msgspec.Meta(gt=0, le=3600)] | None = None


class ArgsOverride(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Parameters for an action whose arguments (``target``) or bindings (``?object``) match."""

    match: Annotated[dict[str, str], msgspec.Meta(min_length=1)]
    params: ParamSet


class ActionParameters(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Overrides for one action type, and more specific ones for its arguments."""

    params: ParamSet = {}
    args: list[ArgsOverride] = []


class Parameters(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The default parameter set and its hierarchical overrides; the most specific match wins."""

    default: ParamSet = {}
    actions: dict[str, ActionParameters] = {}


class ReactionTemplate(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One RT file. ``name`` defaults to the file's stem.

    ``activation`` is ``always``, ``explicit`` (started and stopped by the step
    that names it) or a condition such as ``expected: bound(?object, ?hand)``.
    """

    activation: Annotated[
        str,
        msgspec.Meta(
            description="always | explicit | a condition: literals [observed:|expected:] [not] "
            "predicate(?var, constant) joined by 'and', e.g. 'expected: bound(?object, ?hand)'"
        ),
    ]
    monitoring: Monitoring
    reaction: Reaction
    parameters: Parameters = Parameters()
    name: str = ""
    description: str = ""


def json_schema() -> dict:
    """The JSON Schema of an RT file, for editors (``rtamp rt schema``)."""
    raw = msgspec.json.schema(ReactionTemplate)
    defs = raw["$defs"]
    root = defs.pop(raw["$ref"].rsplit("/", 1)[-1])
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        **root,
        "title": "Reaction Template",
        "$defs": defs,
    }
