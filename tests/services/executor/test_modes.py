"""Every scene's plan run to completion by the executor in the twin, in each of the three modes, without a
perturbation: the physical outcome the scene asks for, the same in all three modes. (One measure may
differ by design: in reactive mode the disconnect RT ends the plug's pull as the plug comes free, so the
plug travels less far; that it came out is the same.)"""

from __future__ import annotations

import pytest

from tests.services.executor.conftest import SCENES

MODES = ("open_loop", "between_steps", "reactive")


@pytest.mark.parametrize("scene", SCENES)
def test_each_scene_runs_to_its_outcome_the_same_in_every_mode(scene, plan_for, make_loop):
    plan = plan_for(scene)
    outcomes = {}
    for mode in MODES:
        loop = make_loop(scene, mode=mode, engine=mode == "reactive")
        ended = loop.run_plan(plan)
        assert ended is not None and ended.event == "finished", (mode, ended)
        started = [e.step_id for e in loop.step_events("started")]
        assert started == [s.id for a in plan.actions for s in a.steps], mode
        assert not loop.step_events("failed") and not loop.step_events("preempted"), mode
        outcomes[mode] = loop.outcome()
        assert outcomes[mode].success, (mode, outcomes[mode].measures)
        assert loop.runner.status.state == "finished"
    by_design = {"elapsed_s", "plug_travel_m"}
    physical = [{k: v for k, v in o.measures.items() if k not in by_design} for o in outcomes.values()]
    assert physical[0] == physical[1] == physical[2], outcomes
