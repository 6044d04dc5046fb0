"""Without reactions the pour and the coaster fail physically: the perturbation matters.

The same scenarios, seed and perturbations as the reactive runs, on the session's open-loop stack:
the plan runs to its end unchanged (no update applied) and the twin measures the miss.
"""

from __future__ import annotations

import pytest

from tests.e2e.episodes import check_physics, episode, shown

pytestmark = pytest.mark.timeout(240)
"""The first test also brings a stack up (up to 60 s) before its episode (up to 90 s)."""

PHYSICS = {
    "pour": [("fraction", "<", 0.9)],
    "coaster": [("bottle_coaster_distance_m", ">", 0.02)],
}
"""The granules miss the target; the bottle lands centimetres off the coaster's centre."""


@pytest.mark.parametrize("name", sorted(PHYSICS))
def test_without_reactions_the_same_episode_fails_physically(stacks, reported, name):
    result = episode(stacks, name, "open_loop")
    reported.append(result)
    assert result.mode == "open_loop" and result.errors == [], shown(result)
    assert all(p.status == "applied" for p in result.perturbations), shown(result)
    assert (result.plan.end, result.plan.revision) == ("finished", 0), "the plan ran to its end unchanged"
    check_physics(result, PHYSICS[name])
    assert not result.success
