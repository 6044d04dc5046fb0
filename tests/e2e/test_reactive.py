"""Every shipped scenario succeeds physically in reactive mode, with the scenario's own seed.

Each episode runs on the session's reactive stack in lockstep, reset to the scenario's scene and
seed. Beside the result's ``success`` the test reads the twin's physical measures itself, the plan's
end the scenario asks for, and that the RTs and policies the scenario expects showed.
"""

from __future__ import annotations

import pytest

from cli.scenario import shipped
from tests.e2e.episodes import check_physics, episode, scenario, shown

pytestmark = pytest.mark.timeout(240)
"""The first test also brings a stack up (up to 60 s) before its episode (up to 90 s)."""

PHYSICS = {
    "pour": [("fraction", ">=", 0.9)],
    "coaster": [("bottle_on_coaster", "==", 1.0), ("bottle_coaster_distance_m", "<=", 0.01)],
    "coaster_handover": [("bottle_on_coaster", "==", 1.0), ("bottle_upright", "==", 1.0)],
    "plug": [("plug_disconnected", "==", 1.0)],
    "plug_stuck": [("plug_disconnected", "==", 0.0)],
    "estop": [("bottle_on_coaster", "==", 1.0), ("bottle_upright", "==", 1.0)],
}
"""What the twin must measure after each scenario's run (the coaster scene's own tolerance: 1 cm)."""


def test_every_shipped_scenario_has_its_physical_measure_here():
    assert sorted(PHYSICS) == sorted(p.stem for p in shipped())


@pytest.mark.parametrize("name", sorted(PHYSICS))
def test_a_shipped_scenario_in_reactive_mode_succeeds_physically_with_its_seed(stacks, reported, name):
    result = episode(stacks, name, "reactive")
    reported.append(result)
    wanted = scenario(name).scenario
    assert (result.mode, result.seed) == ("reactive", wanted.seed)
    applied = ["applied"] * len(wanted.perturbations)
    assert result.errors == [] and [p.status for p in result.perturbations] == applied, shown(result)
    check_physics(result, PHYSICS[name])
    assert result.plan.end == wanted.success.plan, shown(result)
    assert result.expected == {"missing_rts": [], "missing_policies": []}, shown(result)
    assert result.success, shown(result)
