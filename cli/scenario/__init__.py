"""Scenarios as data: the paper's experiments as files, checked before anything starts, and one
episode of a scenario on a stack as a state machine (``rtamp run`` drives it over the bus)."""

from cli.scenario.episode import Episode
from cli.scenario.load import SCENARIO_DIR, Loaded, ScenarioError, find, load, shipped
from cli.scenario.result import RunResult
from cli.scenario.schema import MODES, Scenario

__all__ = [
    "MODES",
    "SCENARIO_DIR",
    "Episode",
    "Loaded",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "find",
    "load",
    "shipped",
]
