"""Without reactions the pour and the coaster fail physically: the perturbation matters.

The same scenarios, seed and perturbations as the reactive runs, on the session's open-loop stack:
the plan runs to its end unchanged (no update applied) and the twin measures the miss.

Each measure is held to what every perturbed start shares with a margin (``RTAMP_TWIN_PERTURB``,
services/twin/README.md), never to one trajectory's count. The coaster's miss is wide: the bottle
lands 68 mm from the coaster's centre (k 0-3), against the scene's 10 mm. The pour's is not, when
counted against the scene's criterion: with the scenario's 15 mm offset in the hand the open-loop pour
puts 35 to 44 of the 50 granules into the target over 16 starts (k 0-15), and 45 is success, so whether
``fraction < 0.9`` holds on a given CPU is luck, one granule from it. What every start shares is the
spill itself: 6 to 15 granules on the table, where the reactive pour (its pour adapted to the offset)
spills none (k 0-3, and k 0-7 at a 20 mm offset). That is what the pour is held to; the plan
unchanged says no reaction repaired it.
"""

from __future__ import annotations

import pytest

from tests.e2e.episodes import check_physics, episode, shown

pytestmark = pytest.mark.timeout(240)
"""The first test also brings a stack up (within rtamp up's budget, 120 s) before its episode (90 s)."""

PHYSICS = {
    "pour": [("granules_spilled", ">=", 3)],
    "coaster": [("bottle_coaster_distance_m", ">", 0.02)],
}
"""Granules spill beside the target (at least 6 in every start seen, none in reactive mode); the bottle
lands centimetres off the coaster's centre (68 mm seen, twice the scene's 10 mm already at 20 mm)."""

MISSES_ITS_CRITERION = {"coaster"}
"""Scenarios whose open-loop miss fails the scenario's own success criterion with a margin in every start.
Not the pour: its count in the target comes within one granule of the criterion (module docstring)."""


@pytest.mark.parametrize("name", sorted(PHYSICS))
def test_without_reactions_the_same_episode_fails_physically(stacks, reported, name):
    result = episode(stacks, name, "open_loop")
    reported.append(result)
    assert result.mode == "open_loop" and result.errors == [], shown(result)
    assert all(p.status == "applied" for p in result.perturbations), shown(result)
    assert (result.plan.end, result.plan.revision) == ("finished", 0), "the plan ran to its end unchanged"
    check_physics(result, PHYSICS[name])
    if name in MISSES_ITS_CRITERION:
        assert not result.success, shown(result)
