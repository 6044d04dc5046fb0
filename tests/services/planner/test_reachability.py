"""Reachability by IK on the real scenes: which arm reaches what, from observed poses and the reach table."""

from __future__ import annotations

import time

import numpy as np
import pytest

from common.messages import Fact, MoveObject, Pose, Vec3
from services.planner.errors import DomainError
from services.planner.reachability import (
    Reachability,
    ReachTable,
    at_home_facts,
    half_height,
    load_reach_table,
    reachable_facts,
)
from tests.services.planner.conftest import observe
from tests.services.twin.scripted import hand_at


def reached(task_planner, sim) -> set[str]:
    facts, _ = task_planner.derived_facts(*observe(sim))
    return {str(f) for f in facts if f.predicate == "reachable"}


def test_coaster_both_arms_reach_the_coaster_only_the_right_reaches_the_bottle(scene_start, task_planner):
    got = reached(task_planner, scene_start("coaster"))
    assert {"reachable(right, bottle)", "reachable(right, coaster)", "reachable(left, coaster)"} <= got
    assert "reachable(left, bottle)" not in got


def test_coaster_handover_the_coaster_is_only_the_left_arms_and_both_reach_the_handover_zone(
    scene_start, task_planner
):
    got = reached(task_planner, scene_start("coaster_handover"))
    assert "reachable(right, coaster)" not in got
    assert {
        "reachable(left, coaster)",
        "reachable(right, bottle)",
        "reachable(left, handover_zone)",
        "reachable(right, handover_zone)",
    } <= got


@pytest.mark.parametrize(
    ("scene", "expected"),
    [
        ("pour", {"reachable(right, container)", "reachable(right, target)", "reachable(right, table)"}),
        ("plug", {"reachable(right, plug)"}),
    ],
)
def test_the_right_arm_reaches_what_its_task_needs(scene, expected, scene_start, task_planner):
    got = reached(task_planner, scene_start(scene))
    assert expected <= got
    assert not any("socket" in f for f in got), "a socket has no reach entry: it is never taken"


def test_targets_are_the_tables_offsets_from_the_observed_pose(scene_start, task_planner, symbolic):
    observed, world = observe(scene_start("coaster"))
    reach = task_planner.reachability
    lineage = {name: symbolic.lineage(kind) for name, kind in symbolic.object_types(world, [], []).items()}
    targets = reach.targets(world, lineage, observed.objects)
    bottle = observed.objects["bottle"].position
    grasp = [
        (p.position.x - bottle.x, p.position.y - bottle.y, p.position.z - bottle.z) for p in targets["bottle"]
    ]
    assert np.allclose(grasp, [(-0.10, 0.0, 0.0), (0.0, 0.0, 0.0)])
    coaster = observed.objects["coaster"].position
    (place,) = targets["coaster"]
    assert place.position.z == pytest.approx(coaster.z + 0.003 + 0.12, abs=1e-9), (
        "12 cm above the coaster's top"
    )
    assert targets["handover_zone"][0].position == Vec3(0.35, 0.0, -0.15)
    assert all(p.orientation == reach._orientation for ps in targets.values() for p in ps)


def test_an_object_moved_out_of_both_arms_reach_is_missed_by_both_and_says_by_how_much(
    scene_start, task_planner
):
    sim = scene_start("coaster")
    sim.inject(MoveObject("coaster", pose=Pose(position=Vec3(0.70, 0.55, -0.332))))
    sim.step(100)
    _, reaches = task_planner.derived_facts(*observe(sim))
    coaster = [r for r in reaches if r.thing == "coaster"]
    assert {r.arm for r in coaster} == {"left", "right"}
    assert not any(r.reachable for r in coaster)
    assert all(r.miss_m > 0.05 for r in coaster), coaster


def test_at_home_holds_until_an_arm_moves(scene_start, kinematics):
    sim = scene_start("coaster")
    robot = kinematics.description
    assert at_home_facts(observe(sim)[0].joints, robot) == [
        Fact("at_home", ("left",)),
        Fact("at_home", ("right",)),
    ]
    hand_at(sim, "right", (0.30, -0.22, -0.20))
    assert at_home_facts(observe(sim)[0].joints, robot) == [Fact("at_home", ("left",))]


def test_reachable_facts_name_only_the_reaches_that_succeeded(scene_start, task_planner):
    _, reaches = task_planner.derived_facts(*observe(scene_start("coaster_handover")))
    facts = reachable_facts(reaches)
    assert len(facts) == sum(r.reachable for r in reaches)
    assert Fact("reachable", ("right", "coaster")) not in facts


@pytest.mark.parametrize("scene", ["pour", "coaster", "coaster_handover", "plug"])
def test_deriving_a_scenes_reaches_judges_every_thing_for_both_arms(
    scene, scene_start, task_planner, record_property
):
    observed, world = observe(scene_start(scene))
    started = time.perf_counter()
    _, reaches = task_planner.derived_facts(observed, world)
    record_property("derive_s", time.perf_counter() - started)
    assert len(reaches) == 2 * len({r.thing for r in reaches})


def test_half_heights_follow_the_mujoco_size_convention(scene_start):
    _, world = observe(scene_start("coaster"))
    sizes = {o.name: half_height(o) for o in world.objects}
    assert sizes == pytest.approx({"table": 0.02, "bottle": 0.10, "coaster": 0.003})


def test_a_table_with_a_wrong_field_is_a_domain_error_naming_it(tmp_path):
    path = tmp_path / "reach.toml"
    path.write_text('orientation = [1, 0, 0, 0]\n[reach.movable]\nreference = "middle"\noffsets = []\n')
    with pytest.raises(
        DomainError, match=r"reach.toml: Invalid enum value .middle. - at `\$.reach\[...\].reference`"
    ):
        load_reach_table(path)
    with pytest.raises(DomainError, match="cannot read reach table"):
        load_reach_table(tmp_path / "missing.toml")


def test_a_table_without_an_entry_leaves_that_kind_unreachable(scene_start, kinematics, symbolic):
    table = load_reach_table()
    only_zones = ReachTable(orientation=table.orientation, zones=table.zones)
    observed, world = observe(scene_start("coaster"))
    reach = Reachability(kinematics, only_zones)
    targets = reach.targets(world, {o.name: ("movable",) for o in world.objects}, observed.objects)
    assert list(targets) == ["handover_zone"]
