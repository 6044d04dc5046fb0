"""The paper's tasks done by scripted motions: each succeeds physically, and fails with a deviation.

Every motion is open loop, planned once from where the objects are at the
start (what a planner would believe): grasp-site waypoints through the shared
IK (:class:`~tests.services.twin.scripted.Script`), sent as joint trajectory
segments. Success and failure are the Sim's own outcome, measured physically;
the symbolic facts are the Sim's observation along the way. A deviation is a
fault injected after the grasp, with the motion left unchanged: what it breaks
is what reactivity must later repair.

Granule and contact physics is chaotic, so each assertion is a property every
trajectory near this one shares with a wide margin (``RTAMP_TWIN_PERTURB``
reruns them from nudged starts), never one trajectory's exact count.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import InjectionKind, MoveObject, ObjectInHandOffset, Pose, Quat, SetReleaseForce, Vec3
from common.robot.transforms import quat_from_axis_angle
from services.twin.scenes.coaster import BOTTLE_HALF_HEIGHT_M, COASTER_HALF_THICKNESS_M
from services.twin.sim import Sim
from tests.services.twin.scripted import H, Script, facts, side_grasp, steps

pytestmark = pytest.mark.physics

X, Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
"""World axes: the hand approaches and pulls along x; lifts along z."""
APPROACH_M = 0.10
"""Pre-grasp stand-off behind an object, along the hand axis (-x); the hand then moves straight in."""

# pour: lift the cup, hold it beside and above the opening with the hand yawed, roll it over in six moves.
LIFT_M = 0.12
POUR_AT = np.array([0.02, -0.08, 0.12])
"""Where the grasp site pours from, relative to the target's centre (m)."""
POUR_YAW_DEG = 30.0
POUR_ROLLS_DEG = np.linspace(-20.0, -130.0, 6)
ROLL_S = 0.4
CUP_TURNED_IN_HAND = ObjectInHandOffset(
    "container", Pose(orientation=Quat(*quat_from_axis_angle([0.0, 1.0, 0.0], np.deg2rad(-40.0))))
)
"""The lifted cup turned 40 degrees in the hand about the line between the fingertips (the hand's y), its
mouth tipped back towards the arm: it stays gripped where it was and its granules with it, but rolled over
as planned its mouth stays about 2 cm outside the opening's near edge and the granules fall beside the
payload unit (0 to 6 of 50 land in it over 24 perturbed starts). A cup shifted 3 cm sideways in the hand
instead ends up pinched by its wall, one fingertip inside ploughing granules out: it spilled anything from
7 to 23 and touched both fingers only half the time."""

# coaster: carry the bottle above the coaster and let it down; release it just above the coaster.
CARRY_HEIGHT_M = 0.08
PLACE_CLEARANCE_M = 0.02
"""Grasp site this much above where the bottle would stand: opening the jaws then drops it a little
(the loaded arm sags about 6 mm) instead of dragging it towards the palm across the coaster."""
COASTER_MOVED = MoveObject("coaster", delta=Vec3(0.0, 0.08, 0.0))
"""Far enough that the bottle, put down where the coaster was, misses it entirely (radii 4.5 + 2.8 cm)."""

# plug: grasp the grip 5 mm deeper than its centre, then pull straight back.
PLUG_DEPTH_M = 0.005
PULL_M = 0.10
PULL_S = 1.0


def pick(script: Script, obj: str, depth_m: float = 0.0) -> np.ndarray:
    """Side-grasp ``obj`` from behind: stand off, move straight in, close. Returns where it stood."""
    position, _ = script.sim.true_pose(obj)
    script.move_to(position - APPROACH_M * X, duration_s=1.2)
    script.move_to(position + depth_m * X, duration_s=0.6)
    script.grip(0.0)
    return position


# -- pour -----------------------------------------------------------------------------------------


def pour(sim: Sim, deviation: InjectionKind | None = None) -> dict[str, set[str]]:
    """Pick the cup, pour it over the target (``deviation`` injected once it is lifted); facts on the way."""
    script = Script(sim)
    target, _ = sim.true_pose("target")
    seen = {"start": facts(sim)}
    pick(script, "container")
    seen["grasped"] = facts(sim)
    script.move_by(LIFT_M * Z)
    seen["lifted"] = facts(sim)
    if deviation is not None:
        sim.inject(deviation)
    spout = target + POUR_AT
    script.move_to(spout, side_grasp(POUR_YAW_DEG), duration_s=1.5)
    for roll in POUR_ROLLS_DEG:
        script.move_to(spout, side_grasp(POUR_YAW_DEG, roll), duration_s=ROLL_S)
    steps(sim, 1.0)
    seen["poured"] = facts(sim)
    return seen


def test_scripted_pour_fills_the_target(pour_sim):
    seen = pour(pour_sim)
    outcome = pour_sim.outcome(H, final=True)
    assert outcome.measures["fraction"] >= 0.9, outcome.measures
    assert outcome.measures["granules_in_target"] >= 45
    assert outcome.success
    assert "on(container, table)" in seen["start"] and "bound(container, right)" not in seen["start"]
    for moment in ("grasped", "lifted", "poured"):
        assert "bound(container, right)" in seen[moment], (moment, seen[moment])
    assert "on(container, table)" not in seen["grasped"], "a held cup does not rest on the table"


def test_pour_with_the_cup_offset_in_hand_spills(pour_sim):
    seen = pour(pour_sim, CUP_TURNED_IN_HAND)
    outcome = pour_sim.outcome(H, final=True)
    assert outcome.measures["fraction"] < 0.5, outcome.measures
    assert outcome.measures["granules_spilled"] >= 30, "most granules land outside, not left in the cup"
    assert not outcome.success
    assert "bound(container, right)" in seen["poured"], "still held: the grasp, not the hold, deviated"


# -- coaster --------------------------------------------------------------------------------------


def place_on_coaster(sim: Sim, deviation: InjectionKind | None = None) -> dict[str, set[str]]:
    """Pick the bottle, set it down where the coaster was at the start, let go and back off."""
    script = Script(sim)
    coaster, _ = sim.true_pose("coaster")
    seen = {"start": facts(sim)}
    pick(script, "bottle")
    seen["grasped"] = facts(sim)
    if deviation is not None:
        sim.inject(deviation)
    script.move_by(CARRY_HEIGHT_M * Z, duration_s=0.8)
    script.move_to([coaster[0], coaster[1], script.position[2]], duration_s=1.0)
    standing = coaster[2] + COASTER_HALF_THICKNESS_M + BOTTLE_HALF_HEIGHT_M
    script.move_to([coaster[0], coaster[1], standing + PLACE_CLEARANCE_M], duration_s=0.6)
    seen["carried"] = facts(sim)
    script.grip(1.0)
    seen["released"] = facts(sim)
    script.move_by(-APPROACH_M * X, duration_s=0.6)
    steps(sim, 0.3)
    return seen


def test_scripted_place_stands_the_bottle_on_the_coaster_bound_from_grasp_to_release(coaster_sim):
    seen = place_on_coaster(coaster_sim)
    outcome = coaster_sim.outcome(H, final=True)
    assert outcome.measures["bottle_upright"] == 1
    assert outcome.measures["bottle_on_coaster"] == 1
    assert outcome.measures["bottle_coaster_distance_m"] < 0.005, outcome.measures
    assert outcome.success
    assert "on(bottle, table)" in seen["start"] and "bound(bottle, right)" not in seen["start"]
    for moment in ("grasped", "carried"):
        assert "bound(bottle, right)" in seen[moment], (moment, seen[moment])
        assert not any(f.startswith("on(bottle,") for f in seen[moment]), seen[moment]
    assert "bound(bottle, right)" not in seen["released"]
    assert "on(bottle, coaster)" in seen["released"]


def test_place_misses_a_coaster_moved_after_the_grasp(coaster_sim):
    seen = place_on_coaster(coaster_sim, COASTER_MOVED)
    outcome = coaster_sim.outcome(H, final=True)
    assert outcome.measures["bottle_coaster_distance_m"] > 0.05, outcome.measures
    assert outcome.measures["bottle_on_coaster"] == 0
    assert not outcome.success
    assert "on(bottle, table)" in seen["released"]


# -- plug -----------------------------------------------------------------------------------------


def pull_until_released(sim: Sim) -> tuple[int, list[float]]:
    """Grasp the plug and pull straight back, stepping until ``connected`` goes.

    Returns the pull's end time (ns) and the weld's pull force (N) at every
    step from the start of the pull to the release.
    """
    script = Script(sim)
    pick(script, "plug", PLUG_DEPTH_M)
    assert {"bound(plug, right)", "connected(plug, socket)"} <= facts(sim)
    end_ns = script.send_to(script.position - PULL_M * X, script.pose.orientation, PULL_S)
    release, pulls = sim.releases["plug"], []
    while "connected(plug, socket)" in facts(sim):
        assert sim.time_ns < end_ns, "the whole pull went by and the plug is still in"
        sim.step()
        pulls.append(release.pull_n(sim.data))
    return end_ns, pulls


def test_scripted_pull_draws_the_plug_out_once_it_exceeds_the_release_force(plug_sim):
    sim = plug_sim
    release = sim.releases["plug"]
    assert "connected(plug, socket)" in facts(sim)
    end_ns, pulls = pull_until_released(sim)
    assert release.released_ns == sim.time_ns, "connected went false at the step the weld let go"
    above = [p > release.force_n for p in pulls]
    first_above = above.index(True)
    assert all(above[first_above:]), (release.force_n, pulls)
    held_s = (len(pulls) - first_above) * sim.dt_ns * 1e-9
    assert held_s == pytest.approx(release.link.hold_s), "out once the pull stayed above the force for hold_s"
    sim.step((end_ns - sim.time_ns) // sim.dt_ns)
    steps(sim, 0.3)
    outcome = sim.outcome(H, final=True)
    assert outcome.measures["plug_disconnected"] == 1
    assert outcome.measures["plug_travel_m"] > 0.05, outcome.measures
    assert outcome.success
    after = facts(sim)
    assert "connected(plug, socket)" not in after
    assert "bound(plug, right)" in after, "the plug came out in the hand"


def test_the_same_pull_releases_a_stiffer_plug_later(plug_sim):
    sim = plug_sim
    released = []
    for force_n in (22.0, 40.0):
        sim.reset(seed=0)
        sim.inject(SetReleaseForce("plug", force_n))
        pull_until_released(sim)
        released.append(sim.releases["plug"].released_ns)
    assert released[1] > released[0] + 10 * sim.dt_ns, released
