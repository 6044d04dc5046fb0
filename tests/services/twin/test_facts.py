"""Facts read off the physics: on, bound (grasp and release), connected, estop."""

from __future__ import annotations

import pytest

from common.messages import GripperTarget, MoveObject, Pose, SetEStop, Vec3
from tests.services.twin.scripted import facts, grasp, hand_at, steps


@pytest.mark.physics
def test_objects_start_on_the_table(coaster_sim, pour_sim):
    assert {"on(bottle, table)", "on(coaster, table)"} <= facts(coaster_sim)
    assert {"on(container, table)", "on(target, table)"} <= facts(pour_sim)


@pytest.mark.physics
def test_bound_on_grasp_and_not_after_opening(coaster_sim):
    sim = coaster_sim
    grasp(sim, "bottle", "right")
    held = facts(sim)
    assert "bound(bottle, right)" in held
    assert "on(bottle, table)" not in held, "a held object is not resting on anything"
    sim.command_gripper(sim.time_ns, GripperTarget("right", 1.0))
    steps(sim, 0.3)
    released = facts(sim)
    assert "bound(bottle, right)" not in released
    assert "on(bottle, table)" in released


@pytest.mark.physics
def test_an_open_hand_around_an_object_does_not_bind_it(coaster_sim):
    sim = coaster_sim
    position, _ = sim.true_pose("bottle")
    hand_at(sim, "right", position)
    steps(sim, 0.2)
    assert not any(f.startswith("bound(") for f in facts(sim))


@pytest.mark.physics
def test_bottle_set_on_the_coaster_is_on_the_coaster(coaster_sim):
    sim = coaster_sim
    coaster, _ = sim.true_pose("coaster")
    sim.inject(
        MoveObject("bottle", pose=Pose(position=Vec3(coaster[0], coaster[1], coaster[2] + 0.003 + 0.1)))
    )
    steps(sim, 0.1)
    now = facts(sim)
    assert "on(bottle, coaster)" in now
    assert "on(bottle, table)" not in now


def test_plug_starts_connected(plug_sim):
    assert "connected(plug, socket)" in facts(plug_sim)


def test_estop_is_a_fact_while_pressed(coaster_sim):
    sim = coaster_sim
    assert "estop()" not in facts(sim)
    sim.inject(SetEStop(pressed=True))
    assert "estop()" in facts(sim)
    sim.inject(SetEStop(pressed=False))
    assert "estop()" not in facts(sim)
