"""Outcomes measured physically: granules fallen into the target, the bottle on the coaster, the plug out."""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import MoveObject, Pose, Quat, Vec3
from services.twin.scenes.coaster import BOTTLE_HALF_HEIGHT_M, COASTER_HALF_THICKNESS_M
from tests.services.twin.scripted import H, steps

pytestmark = pytest.mark.physics


def drop_granules(sim, centre_xy, z: float) -> None:
    """Put every granule at rest on a 5x5 lattice (two layers) above ``centre_xy``, and let them fall."""
    offsets = (np.arange(5) - 2) * 0.012
    grid = [(x, y, dz) for dz in (0.0, 0.012) for x in offsets for y in offsets]
    for name, (x, y, dz) in zip(sim.scene.granules, grid, strict=True):
        joint = sim.model.body(name).jntadr[0]
        qpos, dof = sim.model.jnt_qposadr[joint], sim.model.jnt_dofadr[joint]
        sim.data.qpos[qpos : qpos + 7] = [centre_xy[0] + x, centre_xy[1] + y, z + dz, 1, 0, 0, 0]
        sim.data.qvel[dof : dof + 6] = 0.0
    steps(sim, 0.6)


def test_pour_starts_with_every_granule_in_the_container(pour_sim):
    outcome = pour_sim.outcome(H)
    assert outcome.measures["granules_total"] == 50
    assert outcome.measures["granules_in_target"] == outcome.measures["granules_spilled"] == 0
    assert not outcome.success


def test_granules_dropped_through_the_opening_count_as_poured(pour_sim):
    sim = pour_sim
    target, _ = sim.true_pose("target")
    drop_granules(sim, target[:2], target[2] + 0.08)
    outcome = sim.outcome(H, final=True)
    assert outcome.measures["granules_in_target"] >= 45
    assert outcome.measures["fraction"] >= 0.9
    assert outcome.success and outcome.final


def test_granules_dropped_beside_the_target_are_spilled(pour_sim):
    sim = pour_sim
    target, _ = sim.true_pose("target")
    drop_granules(sim, (target[0], target[1] + 0.2), target[2])
    measures = sim.outcome(H).measures
    assert measures["granules_in_target"] == 0
    assert measures["granules_spilled"] == 50
    assert not sim.outcome(H).success


def place_bottle(sim, dx: float = 0.0) -> None:
    coaster, _ = sim.true_pose("coaster")
    z = coaster[2] + COASTER_HALF_THICKNESS_M + BOTTLE_HALF_HEIGHT_M + 0.001
    sim.inject(MoveObject("bottle", pose=Pose(position=Vec3(coaster[0] + dx, coaster[1], z))))
    steps(sim, 0.3)


def test_bottle_upright_on_the_coaster_succeeds(coaster_sim):
    place_bottle(coaster_sim, dx=0.004)
    outcome = coaster_sim.outcome(H)
    assert outcome.measures["bottle_upright"] == 1
    assert outcome.measures["bottle_coaster_distance_m"] == pytest.approx(0.004, abs=1e-3)
    assert outcome.success


def test_bottle_off_centre_by_more_than_a_centimetre_fails(coaster_sim):
    place_bottle(coaster_sim, dx=0.02)
    outcome = coaster_sim.outcome(H)
    assert outcome.measures["bottle_coaster_distance_m"] > 0.01
    assert not outcome.success


def test_bottle_left_on_the_table_fails(coaster_sim):
    outcome = coaster_sim.outcome(H)
    assert outcome.measures["bottle_on_coaster"] == 0
    assert not outcome.success


def test_bottle_lying_on_the_coaster_is_not_upright(coaster_sim):
    sim = coaster_sim
    coaster, _ = sim.true_pose("coaster")
    lying = Quat(np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0)
    sim.inject(
        MoveObject(
            "bottle", pose=Pose(position=Vec3(coaster[0], coaster[1], coaster[2] + 0.035), orientation=lying)
        )
    )
    steps(sim, 0.3)
    outcome = sim.outcome(H)
    assert outcome.measures["bottle_upright"] == 0
    assert not outcome.success


def test_plug_pulled_out_succeeds_and_time_is_reported(plug_sim):
    sim = plug_sim
    sim.data.xfrc_applied[sim.model.body("plug").id, :3] = [-60.0, 0.0, 0.0]
    steps(sim, 0.05)
    sim.data.xfrc_applied[:] = 0.0
    steps(sim, 0.25)
    outcome = sim.outcome(H)
    assert outcome.measures["plug_disconnected"] == 1
    assert outcome.success
    assert outcome.elapsed_ns == 300_000_000
    assert outcome.measures["elapsed_s"] == pytest.approx(0.3)


def test_plug_still_in_fails(plug_sim):
    steps(plug_sim, 0.1)
    outcome = plug_sim.outcome(H)
    assert outcome.measures["plug_disconnected"] == 0
    assert outcome.measures["plug_travel_m"] < 0.001
    assert not outcome.success
