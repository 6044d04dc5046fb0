"""Fault injection: each kind changes what it should (and nothing else); bad ones are refused clearly."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from common.messages import (
    MoveObject,
    ObjectInHandOffset,
    PerceptionBias,
    Pose,
    Quat,
    SetEStop,
    SetNoise,
    SetReleaseForce,
    Vec3,
)
from common.robot.transforms import quat_angle
from services.twin.errors import InjectionError
from tests.services.twin.scripted import H, arm_q, grasp, steps


def observed(sim, name: str) -> np.ndarray:
    return np.array(msgspec.structs.astuple(sim.observe(H).objects[name].position))


@pytest.mark.physics
def test_move_object_teleports_it_there_at_rest(coaster_sim):
    sim = coaster_sim
    sim.inject(MoveObject("coaster", pose=Pose(position=Vec3(0.40, 0.10, -0.332))))
    assert sim.true_pose("coaster")[0] == pytest.approx([0.40, 0.10, -0.332])
    steps(sim, 0.2)
    assert sim.true_pose("coaster")[0] == pytest.approx([0.40, 0.10, -0.332], abs=1e-3)


def test_move_object_by_a_delta(coaster_sim):
    sim = coaster_sim
    before = sim.true_pose("coaster")[0]
    sim.inject(MoveObject("coaster", delta=Vec3(0.0, 0.05, 0.0)))
    assert sim.true_pose("coaster")[0] - before == pytest.approx([0.0, 0.05, 0.0])


@pytest.mark.physics
def test_a_sliding_move_reaches_its_target_after_slide_s(coaster_sim):
    sim = coaster_sim
    start = sim.true_pose("coaster")[0]
    sim.inject(MoveObject("coaster", delta=Vec3(0.0, 0.10, 0.0), slide_s=0.5))
    steps(sim, 0.25)
    halfway = sim.true_pose("coaster")[0] - start
    assert halfway[1] == pytest.approx(0.05, abs=0.005)
    steps(sim, 0.35)
    assert sim.true_pose("coaster")[0] - start == pytest.approx([0.0, 0.10, 0.0], abs=1e-3)


@pytest.mark.physics
def test_a_mocap_fixture_slides_too_and_the_plug_follows(plug_sim):
    sim = plug_sim
    plug = sim.true_pose("plug")[0]
    sim.inject(MoveObject("socket", delta=Vec3(0.0, 0.03, 0.0), slide_s=0.2))
    steps(sim, 0.4)
    assert sim.true_pose("plug")[0] - plug == pytest.approx([0.0, 0.03, 0.0], abs=1e-3)


@pytest.mark.physics
def test_in_hand_offset_moves_the_object_relative_to_the_hand(coaster_sim):
    sim = coaster_sim
    grasp(sim, "bottle")
    site = sim.model.site(sim.robot.arms["right"].ee_site).id
    before = sim.true_pose("bottle")[0] - sim.data.site_xpos[site]
    q = arm_q(sim)
    sim.inject(ObjectInHandOffset("bottle", Pose(position=Vec3(0.02, 0.0, 0.0))))
    steps(sim, 0.2)
    after = sim.true_pose("bottle")[0] - sim.data.site_xpos[site]
    assert after - before == pytest.approx([0.0, 0.0, 0.02], abs=2e-3), "hand x is world up in a side grasp"
    assert np.abs(arm_q(sim) - q).max() < 0.03, "the arm holds where it was"
    assert "bound(bottle, right)" in {str(f) for f in sim.observe(H).facts}


@pytest.mark.physics
def test_an_in_hand_offset_carries_the_cups_granules_with_it(pour_sim):
    sim = pour_sim
    grasp(sim, "container")
    granules = [sim.model.body(name).id for name in sim.scene.granules]
    in_cup = sim.data.xpos[granules] - sim.true_pose("container")[0]
    sim.inject(ObjectInHandOffset("container", Pose(position=Vec3(0.02, 0.0, 0.0))))
    moved = sim.data.xpos[granules] - sim.true_pose("container")[0]
    assert np.abs(moved - in_cup).max() < 1e-6, "every granule sits where it sat in the cup"
    steps(sim, 0.3)
    assert sim.outcome(H).measures["granules_spilled"] == 0


def test_in_hand_offset_of_an_object_nobody_holds_is_refused(coaster_sim):
    with pytest.raises(InjectionError, match="'bottle' is not held"):
        coaster_sim.inject(ObjectInHandOffset("bottle", Pose(position=Vec3(0.01, 0.0, 0.0))))


def test_perception_bias_changes_what_is_observed_not_the_world(coaster_sim):
    sim = coaster_sim
    truth = sim.true_pose("coaster")[0]
    turn = Quat(np.cos(0.1), 0.0, 0.0, np.sin(0.1))
    sim.inject(PerceptionBias("coaster", Pose(position=Vec3(0.0, 0.04, 0.0), orientation=turn)))
    steps(sim, 0.1)
    obs = sim.observe(H)
    assert sim.true_pose("coaster")[0] == pytest.approx(truth, abs=1e-4), "the coaster did not move"
    truth, true_quat = sim.true_pose("coaster")
    assert observed(sim, "coaster") - truth == pytest.approx([0.0, 0.04, 0.0], abs=1e-6)
    seen_quat = msgspec.structs.astuple(obs.objects["coaster"].orientation)
    assert quat_angle(seen_quat, true_quat) == pytest.approx(0.2), "turned by the bias from where it is"
    world = {o.name: o for o in sim.world(H).objects}
    assert world["coaster"].pose.position.y == pytest.approx(truth[1] + 0.04), "the planner believes the bias"
    sim.inject(PerceptionBias("coaster", Pose()))
    assert observed(sim, "coaster") == pytest.approx(truth, abs=1e-4)


@pytest.mark.physics
def test_a_bias_lasts_until_the_robot_touches_the_object(coaster_sim):
    sim = coaster_sim
    truth = sim.true_pose("bottle")[0]
    sim.inject(PerceptionBias("bottle", Pose(position=Vec3(0.03, 0.0, 0.0))))
    steps(sim, 0.2)
    assert observed(sim, "bottle")[0] == pytest.approx(truth[0] + 0.03, abs=1e-4)
    grasp(sim, "bottle")
    assert observed(sim, "bottle") == pytest.approx(sim.true_pose("bottle")[0], abs=1e-6)


def test_estop_is_reported_in_the_observed_state(coaster_sim):
    sim = coaster_sim
    sim.inject(SetEStop(pressed=True))
    assert sim.observe(H).estop
    sim.inject(SetEStop(pressed=False))
    assert not sim.observe(H).estop


@pytest.mark.physics
def test_release_force_change_lets_a_small_pull_release_the_plug(plug_sim):
    sim = plug_sim
    body = sim.model.body("plug").id
    sim.data.xfrc_applied[body, :3] = [-5.0, 0.0, 0.0]
    steps(sim, 0.2)
    assert "connected(plug, socket)" in {str(f) for f in sim.observe(H).facts}
    sim.inject(SetReleaseForce("plug", 3.0))
    steps(sim, 0.1)
    sim.data.xfrc_applied[body] = 0.0
    assert "connected(plug, socket)" not in {str(f) for f in sim.observe(H).facts}


def test_set_noise_changes_the_observation_noise(coaster_sim):
    sim = coaster_sim
    truth = sim.true_pose("bottle")[0]
    assert observed(sim, "bottle") == pytest.approx(truth, abs=1e-12)
    sim.inject(SetNoise(position_m=0.01))
    errors = [np.linalg.norm(observed(sim, "bottle") - truth) for _ in range(20)]
    assert 0.005 < np.mean(errors) < 0.03
    sim.inject(SetNoise())
    assert observed(sim, "bottle") == pytest.approx(truth, abs=1e-12)


REFUSED = [
    (
        MoveObject("teapot", delta=Vec3(0.1, 0.0, 0.0)),
        "unknown or fixed object 'teapot'; movable objects: bottle, coaster",
    ),
    (MoveObject("table", delta=Vec3(0.1, 0.0, 0.0)), "unknown or fixed object 'table'"),
    (MoveObject("bottle"), "exactly one of pose or delta"),
    (MoveObject("bottle", pose=Pose(), delta=Vec3()), "exactly one of pose or delta"),
    (MoveObject("bottle", delta=Vec3(float("nan"), 0.0, 0.0)), "non-finite"),
    (MoveObject("bottle", delta=Vec3(100.0, 0.0, 0.0)), "over 5.0 m from the origin"),
    (MoveObject("bottle", delta=Vec3(0.1, 0.0, 0.0), slide_s=-1.0), "slide_s"),
    (PerceptionBias("ghost", Pose()), "unknown or fixed object 'ghost'"),
    (ObjectInHandOffset("ghost", Pose()), "unknown or fixed object 'ghost'"),
    (SetReleaseForce("plug", 10.0), "unknown plug 'plug'; plugs: none in this scene"),
    (SetNoise(position_m=-1.0), "position_m must be a finite standard deviation"),
]


@pytest.mark.parametrize(("fault", "reason"), REFUSED)
def test_bad_injections_are_refused_and_change_nothing(coaster_sim, fault, reason):
    sim = coaster_sim
    qpos = sim.data.qpos.copy()
    with pytest.raises(InjectionError, match=reason):
        sim.inject(fault)
    assert np.array_equal(sim.data.qpos, qpos)
    assert observed(sim, "bottle") == pytest.approx(sim.true_pose("bottle")[0], abs=1e-12), "no bias either"


def test_bad_release_forces_and_plugs_are_refused(plug_sim):
    with pytest.raises(InjectionError, match="unknown plug 'cable'; plugs: plug"):
        plug_sim.inject(SetReleaseForce("cable", 10.0))
    with pytest.raises(InjectionError, match="positive number of newtons"):
        plug_sim.inject(SetReleaseForce("plug", float("nan")))
