"""The campaign's episode list: draws inside the ranges, the same in every mode, seeded, controls bare."""

from __future__ import annotations

import pytest

from cli.campaign.plan import CONTROL_MODE, plan, size
from cli.scenario import MODES, find, load


@pytest.fixture(scope="module")
def scenarios():
    return [load(find("pour")), load(find("estop")), load(find("plug_stuck"))]


def _by_key(episodes):
    return {(e.key.scenario, e.key.kind, e.key.index, e.key.mode): e for e in episodes}


def test_each_drawn_value_lies_in_its_range_and_is_what_the_episode_runs(scenarios):
    pour = [
        e for e in plan(scenarios, ["reactive"], episodes=20, controls=0, seed=3) if e.key.scenario == "pour"
    ]
    assert len(pour) == 20
    for e in pour:
        offset, delay = (
            e.draws["container offset in the hand/what.offset.position.z"],
            e.draws["container offset in the hand/when.delay_s"],
        )
        assert 0.01 <= offset <= 0.02 and 0.1 <= delay <= 0.6
        (p,) = e.loaded.scenario.perturbations
        assert p.what.offset.position.z == offset and p.when.delay_s == delay
    estop = [
        e for e in plan(scenarios, ["reactive"], episodes=5, controls=0, seed=3) if e.key.scenario == "estop"
    ]
    for e in estop:
        pressed, released = (p.when.at_s for p in e.loaded.scenario.perturbations)
        assert 1.5 <= pressed <= 3.5 and 4.0 <= released <= 5.0


def test_every_mode_runs_the_same_episode_with_the_same_draws_and_twin_seed(scenarios):
    episodes = _by_key(plan(scenarios, list(MODES), episodes=3, controls=1, seed=0))
    for scenario in ("pour", "estop", "plug_stuck"):
        for i in range(3):
            runs = [episodes[(scenario, "perturbed", i, mode)] for mode in MODES]
            assert len({r.seed for r in runs}) == 1
            assert all(r.draws == runs[0].draws for r in runs)
            assert all(r.loaded.scenario == runs[0].loaded.scenario for r in runs)


def test_the_campaign_seed_decides_the_draws_and_each_index_draws_anew(scenarios):
    first = plan(scenarios, ["open_loop"], episodes=3, controls=0, seed=1)
    again = plan(scenarios, ["open_loop"], episodes=3, controls=0, seed=1)
    other = plan(scenarios, ["open_loop"], episodes=3, controls=0, seed=2)
    assert [(e.seed, e.draws) for e in first] == [(e.seed, e.draws) for e in again]
    assert [e.draws for e in first if e.draws] != [e.draws for e in other if e.draws]
    pour = [e for e in first if e.key.scenario == "pour"]
    assert len({tuple(e.draws.values()) for e in pour}) == 3
    assert len({e.seed for e in first}) == len(first), "every episode has a twin seed of its own"


def test_controls_run_reactive_with_no_perturbation_and_the_scenes_own_criterion(scenarios):
    episodes = plan(scenarios, list(MODES), episodes=1, controls=2, seed=0)
    controls = [e for e in episodes if e.key.kind == "control"]
    assert [(e.key.scenario, e.key.index) for e in controls] == [
        (s, i) for s in ("pour", "estop", "plug_stuck") for i in range(2)
    ]
    for e in controls:
        assert e.key.mode == CONTROL_MODE and e.draws == {}
        assert e.loaded.scenario.perturbations == []
        assert [c.measure for c in e.loaded.criteria] == ["success"]
        assert e.loaded.scenario.success.plan == "finished", (
            "plug_stuck's control is judged as a plug that comes out"
        )
    assert len(episodes) == 3 * 3 + 3 * 2 == size(3, MODES, episodes=1, controls=2)
    assert not [
        e for e in plan(scenarios, ["open_loop"], episodes=1, controls=2, seed=0) if e.key.kind == "control"
    ]


def test_the_episodes_come_mode_by_mode_so_a_stack_serves_one_mode_after_another(scenarios):
    modes = [e.key.mode for e in plan(scenarios, ["reactive", "open_loop"], episodes=2, controls=1, seed=0)]
    assert modes == ["reactive"] * 9 + ["open_loop"] * 6
