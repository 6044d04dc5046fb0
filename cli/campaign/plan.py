"""The campaign's episode list: which episodes run, with which twin seed and perturbation values.

Each scenario runs ``episodes`` perturbed episodes in every mode and
``controls`` control episodes in reactive mode. A perturbed episode's values
are drawn uniformly from its perturbations' ``vary`` ranges with a numpy
Generator seeded from (campaign seed, scenario, index) and its twin seed is
derived from (campaign seed, scenario, kind, index): neither depends on the
mode, so the modes run the very same episodes (a paired comparison). A
control is the scenario with every perturbation removed, judged by the scene's
own success criterion with the plan finished; the twin's default sensor noise
stays on, so whatever triggers there is a false trigger unless the plan asked
for it (see :mod:`cli.campaign.summary`).
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from typing import Literal, NamedTuple

import msgspec
import numpy as np

from cli.scenario import Loaded
from cli.scenario.criteria import SCENE_SUCCESS, parse
from cli.scenario.load import vary_field
from cli.scenario.schema import Expect, Perturbation, Success

__all__ = [
    "CONTROL_MODE",
    "Episode",
    "EpisodeKey",
    "Kind",
    "draw",
    "plan",
    "size",
    "twin_seed",
]

Kind = Literal["perturbed", "control"]
CONTROL_MODE = "reactive"
"""Controls measure false triggers, so they run where the RTs react: reactive mode."""
_KIND_CODE = {"perturbed": 0, "control": 1}


class EpisodeKey(msgspec.Struct, frozen=True, order=True):
    """What identifies an episode across reruns (its results are kept under this key)."""

    scenario: str
    mode: str
    kind: Kind
    index: int

    def __str__(self) -> str:
        return f"{self.scenario}/{self.mode}/{self.kind}/{self.index}"


class Episode(NamedTuple):
    """One planned episode: its key, the twin's seed, the values drawn (``perturbation/field`` ->
    value) and the scenario as it runs (perturbations varied, or removed for a control)."""

    key: EpisodeKey
    seed: int
    draws: dict[str, float]
    loaded: Loaded


def _scenario_code(name: str) -> int:
    """A stable number for a scenario name (``hash`` changes from process to process)."""
    return zlib.crc32(name.encode())


def twin_seed(campaign_seed: int, scenario: str, kind: Kind, index: int) -> int:
    """The twin's seed for an episode: every mode gets the same one."""
    entropy = [campaign_seed, _scenario_code(scenario), _KIND_CODE[kind], index]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0] >> 1)


def draw(loaded: Loaded, campaign_seed: int, index: int) -> tuple[list[Perturbation], dict[str, float]]:
    """Episode ``index``'s perturbations with each ``vary`` field drawn uniformly in its range."""
    rng = np.random.default_rng([campaign_seed, _scenario_code(loaded.scenario.name), index])
    varied, draws = [], {}
    for i, p in enumerate(loaded.scenario.perturbations):
        for field, (low, high) in p.vary.items():
            value = float(rng.uniform(low, high))
            p = vary_field(p, field, value)
            draws[f"{p.label(i)}/{field}"] = value
        varied.append(p)
    return varied, draws


def _perturbed(loaded: Loaded, mode: str, campaign_seed: int, index: int) -> Episode:
    perturbations, draws = draw(loaded, campaign_seed, index)
    name = loaded.scenario.name
    scenario = msgspec.structs.replace(loaded.scenario, perturbations=perturbations)
    return Episode(
        EpisodeKey(name, mode, "perturbed", index),
        twin_seed(campaign_seed, name, "perturbed", index),
        draws,
        loaded._replace(scenario=scenario),
    )


def _control(loaded: Loaded, campaign_seed: int, index: int) -> Episode:
    """The scenario with no perturbation, judged by the scene's own criterion and the plan finishing."""
    name = loaded.scenario.name
    scenario = msgspec.structs.replace(loaded.scenario, perturbations=[], success=Success(), expect=Expect())
    return Episode(
        EpisodeKey(name, CONTROL_MODE, "control", index),
        twin_seed(campaign_seed, name, "control", index),
        {},
        loaded._replace(scenario=scenario, criteria=[parse(SCENE_SUCCESS, [])]),
    )


def size(scenarios: int, modes: Sequence[str], *, episodes: int, controls: int) -> int:
    """How many episodes :func:`plan` gives."""
    return scenarios * (len(modes) * episodes + (controls if CONTROL_MODE in modes else 0))


def plan(
    scenarios: Sequence[Loaded], modes: Sequence[str], *, episodes: int, controls: int, seed: int
) -> list[Episode]:
    """Every episode of the campaign, mode by mode (a stack runs one mode), scenario by scenario;
    the controls run with the reactive episodes (none when reactive mode is not asked for)."""
    out = []
    for mode in modes:
        for loaded in scenarios:
            out += [_perturbed(loaded, mode, seed, i) for i in range(episodes)]
            if mode == CONTROL_MODE:
                out += [_control(loaded, seed, i) for i in range(controls)]
    return out
