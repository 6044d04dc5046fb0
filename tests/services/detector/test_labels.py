"""Every step of every scene's plan has a label: a template step the label file forgets fails here, not
halfway through a collection."""

from __future__ import annotations

import pytest

from common.messages import Header, SetNoise
from services.detector.labels import IDLE, label_map, step_name
from services.twin.scenes import SCENES, scene_goal
from services.twin.sim import Sim

H = Header(robot="sim", seq=0, stamp_ns=0)


@pytest.mark.parametrize("scene", SCENES)
def test_every_step_of_the_scenes_plan_maps_onto_a_basic_action(hybrid, scene):
    sim = Sim(scene, 0)
    sim.inject(SetNoise())
    sim.step(50)
    plan = hybrid.plan(sim.observe(H), sim.world(H), list(scene_goal(scene)), header=H, plan_id="p")
    labels = label_map()
    for action in plan.actions:
        for step in action.steps:
            label = labels.label_of(action.name, step_name(action.id, step.id))
            assert label in labels.labels and label != IDLE, (action.name, step.id)
