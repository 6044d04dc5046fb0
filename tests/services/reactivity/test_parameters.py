"""The parameter hierarchy: default, per action, per arguments or bindings; the most specific wins."""

from __future__ import annotations

import msgspec

from services.reactivity.monitors import PoseDeviation
from services.reactivity.parameters import FUNCTION_DEFAULT, levels, resolve
from services.reactivity.template import Parameters

PARAMS = msgspec.convert(
    {
        "default": {"position_m": 0.03, "debounce_s": 0.05},
        "actions": {
            "pour": {
                "params": {"position_m": 0.012},
                "args": [
                    {"match": {"target": "narrow_bottle"}, "params": {"position_m": 0.006}},
                    {"match": {"target": "narrow_bottle", "?object": "cup"}, "params": {"position_m": 0.004}},
                    {
                        "match": {"target": "narrow_bottle"},
                        "params": {"position_m": 0.001, "debounce_s": 0.2},
                    },
                ],
            }
        },
    },
    Parameters,
)


def _resolve(action: str, args: dict[str, str], binding: dict[str, str] | None = None):
    return resolve(PoseDeviation.parameters(), PARAMS, action, args, binding or {})


def test_an_action_without_overrides_gets_the_default_set():
    got = _resolve("pick", {"target": "narrow_bottle"})
    assert got.values["position_m"] == 0.03
    assert got.sources["position_m"] == "default" and got.level == "default"


def test_the_action_level_overrides_the_default_and_the_rest_falls_back():
    got = _resolve("pour", {"target": "big_bowl"})
    assert got.values["position_m"] == 0.012 and got.sources["position_m"] == "actions.pour"
    assert got.values["debounce_s"] == 0.05 and got.sources["debounce_s"] == "default"


def test_matching_arguments_override_the_action_level():
    got = _resolve("pour", {"target": "narrow_bottle"})
    assert got.values["position_m"] == 0.006 and got.sources["position_m"] == "actions.pour.args[0]"


def test_of_equally_specific_overrides_the_first_listed_wins_but_the_later_one_still_fills_in():
    got = _resolve("pour", {"target": "narrow_bottle"})
    assert got.values["debounce_s"] == 0.2 and got.sources["debounce_s"] == "actions.pour.args[2]"


def test_a_binding_match_is_more_specific_than_an_argument_match():
    got = _resolve("pour", {"target": "narrow_bottle"}, {"object": "cup"})
    assert got.values["position_m"] == 0.004 and got.sources["position_m"] == "actions.pour.args[1]"
    assert got.level == "actions.pour.args[1]"


def test_parameters_the_rt_never_sets_come_from_the_function():
    got = _resolve("pick", {})
    assert got.values["release_ratio"] == PoseDeviation.params["release_ratio"].default
    assert got.sources["release_ratio"] == FUNCTION_DEFAULT


def test_levels_list_what_applies_least_specific_first():
    found = levels(PARAMS, "pour", {"target": "narrow_bottle"}, {"object": "cup"})
    assert [lv.source for lv in found] == [
        "default",
        "actions.pour",
        "actions.pour.args[2]",
        "actions.pour.args[0]",
        "actions.pour.args[1]",
    ]
