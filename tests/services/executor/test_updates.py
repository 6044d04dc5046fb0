"""Plan updates spliced in while a step runs: applied from wherever the arm is commanded, with no change of
the command larger than 0.01 rad in any control period; stale, foreign and overtaken updates are refused
with the reason. The planner's own policies close the loop: geom.adapt fixes a pour whose container sits off
the grasp its plan expects, and symb.replan hands the bottle over when the coaster moves out of the holding
arm's reach.

The offset in the hand is made the way the RT paper made it, by a wrong belief of where the container
stands (a perception bias) when the pour is planned: the hand then grasps it off the planned grasp. The
twin's ``ObjectInHandOffset`` would be the direct way, but it moves the container and not the granules in
it, so most of them are spilled by the injection itself, before any plan could pour them.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from cli.loop import Loop
from common.messages import (
    MoveObject,
    ObservedState,
    PerceptionBias,
    Plan,
    PlanUpdate,
    PlanUpdateResult,
    Pose,
    ReactionRequest,
    Vec3,
)
from common.robot.transforms import pose_to_arrays
from services.planner.timing import time_parameterise
from tests.services.executor.test_between_steps import run_until_started
from tests.services.planner.conftest import GOALS, H

MAX_STEP_RAD = 0.01
PLANNER_LATENCY_S = 0.15
"""How long after the state it was computed from an update arrives (the arm moves on meanwhile)."""
BELIEVED_FURTHER = PerceptionBias("container", Pose(position=Vec3(0.03, 0.0, 0.0)))
"""The container is seen 3 cm further from the robot than it stands (until the hand touches it)."""
FAR_LEFT_XY = (0.32, 0.32)
"""Where the coaster goes: only the left arm reaches it (the coaster_handover layout)."""


def arm_joints(observed: ObservedState, names: list[str]) -> list[float]:
    index = {n: i for i, n in enumerate(observed.joints.names)}
    return [observed.joints.positions[index[n]] for n in names]


def replanned_carry(plan: Plan, observed: ObservedState, request_id: str) -> PlanUpdate:
    """An update as the planner makes them: the carry again from the observed joints (at rest there) to
    its planned end, time-parameterised within the planner's limits; the rest of the place as planned."""
    place = plan.actions[1]
    carry = place.steps[0]
    names = carry.trajectory.joint_names
    path = np.array([arm_joints(observed, names), carry.trajectory.points[-1].positions])
    trajectory = time_parameterise(names, path)
    new_carry = msgspec.structs.replace(carry, trajectory=trajectory, duration_ns=trajectory.points[-1].t_ns)
    action = msgspec.structs.replace(place, steps=[new_carry, *place.steps[1:]])
    return PlanUpdate(
        observed.header, request_id, "geom.adapt", plan.plan_id, plan.revision, plan.revision + 1,
        place.id, carry.id, [action],
    )  # fmt: skip


def per_period_changes(loop: Loop, start_ns: int = 0) -> np.ndarray:
    """The largest change of any joint's command in each control period from ``start_ns`` on."""
    times, ctrl = loop.commanded()
    keep = times >= start_ns
    return np.abs(np.diff(ctrl[keep], axis=0)).max(axis=1)


def result_of(loop: Loop, request_id: str) -> PlanUpdateResult:
    (result,) = [r for r in loop.of(PlanUpdateResult) if r.request_id == request_id]
    return result


def test_an_update_mid_carry_is_spliced_with_no_jump_and_stale_or_foreign_ones_are_refused(
    plan_for, make_loop
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    run_until_started(loop, "a1.carry")
    loop.run_for(0.5)
    update = replanned_carry(plan, loop.observed, "rx-splice")
    loop.send(update, after_s=PLANNER_LATENCY_S)
    sent_ns = loop.now_ns
    assert loop.run_until(lambda: loop.of(PlanUpdateResult), 1.0)
    applied = result_of(loop, "rx-splice")
    assert (applied.status, applied.revision) == ("applied", 1), applied
    assert loop.runner.plan.revision == 1 and loop.runner.status.step_id == "a1.carry"

    loop.send(msgspec.structs.replace(update, request_id="rx-stale", revision=2))
    loop.send(msgspec.structs.replace(update, request_id="rx-other", plan_id="plan-pour", base_revision=1))
    loop.tick()
    stale, other = result_of(loop, "rx-stale"), result_of(loop, "rx-other")
    assert stale.status == "refused" and "stale: computed against revision 0" in stale.reason, stale
    assert "runs revision 1" in stale.reason
    assert other.status == "refused" and "plan 'plan-pour'" in other.reason, other

    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    loop.run_for(0.5)
    assert loop.ended(plan.plan_id).event == "finished" and loop.ended(plan.plan_id).revision == 1
    around_splice = per_period_changes(loop, sent_ns)[: round(3.0 / 0.01)]
    assert around_splice.max() <= MAX_STEP_RAD + 1e-9, around_splice.max()
    assert per_period_changes(loop).max() <= MAX_STEP_RAD + 1e-9
    outcome = loop.outcome()
    assert outcome.success, outcome.measures


def test_an_update_for_steps_the_executor_has_gone_past_is_refused(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    run_until_started(loop, "a1.lower")
    pick = plan.actions[0]
    late = PlanUpdate(
        loop.header(), "rx-late", "geom.adapt", plan.plan_id, 0, 1, pick.id, "a0.lift",
        [msgspec.structs.replace(pick, steps=pick.steps[-1:])],
    )  # fmt: skip
    loop.send(late)
    loop.tick()
    refused = result_of(loop, "rx-late")
    assert refused.status == "refused" and "past it" in refused.reason and "a1.lower" in refused.reason
    assert loop.runner.plan.revision == 0


def pick_then(loop: Loop, plan: Plan, fault) -> None:
    """Run the plan until the pick is done and the next action starts, then inject ``fault``."""
    loop.start(plan)
    run_until_started(loop, plan.actions[1].steps[0].id)
    loop.inject(fault)


@pytest.fixture
def off_in_hand(scene_start, hybrid, _plans) -> Plan:
    """The pour planned for a container believed 3 cm further away than it stands: the hand grasps it
    3 cm off the grasp the plan expects (the paper's "offset in the expected position of the container
    in hand"); once touched, the container is seen where it is."""
    if "pour-off-in-hand" not in _plans:
        sim = scene_start("pour")
        sim.inject(BELIEVED_FURTHER)
        observed, world = sim.observe(H), sim.world(H)
        plan = hybrid.plan(observed, world, GOALS["pour"], header=H, plan_id="plan-pour-off-in-hand")
        _plans["pour-off-in-hand"] = plan
    return _plans["pour-off-in-hand"]


def run_off_in_hand(plan: Plan, loop: Loop) -> Loop:
    loop.inject(BELIEVED_FURTHER)
    assert loop.run_plan(plan, timeout_s=40.0).event == "finished"
    return loop


def test_geom_adapt_puts_the_granules_of_a_container_held_off_its_grasp_in_the_target_where_the_plan_spills(
    off_in_hand, make_loop
):
    spilled = run_off_in_hand(off_in_hand, make_loop("pour", mode="open_loop")).outcome()
    assert not spilled.success and spilled.measures["granules_spilled"] > 10, spilled.measures

    loop = make_loop("pour", mode="reactive", engine=True, planner_delay_s=PLANNER_LATENCY_S)
    poured = run_off_in_hand(off_in_hand, loop).outcome()
    requests = loop.of(ReactionRequest)
    assert requests and requests[0].policy == "geom.adapt", [r.policy for r in requests]
    assert requests[0].triggers[0].rt == "in_hand"
    assert result_of(loop, requests[0].request_id).status == "applied"
    assert poured.success, poured.measures
    assert poured.measures["granules_in_target"] > spilled.measures["granules_in_target"]
    assert per_period_changes(loop).max() <= MAX_STEP_RAD + 1e-9


def test_the_handover_from_symb_replan_puts_the_bottle_on_a_coaster_out_of_the_right_arms_reach(
    plan_for, make_loop
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive", engine=True, planner_delay_s=PLANNER_LATENCY_S)
    z = pose_to_arrays(loop.sim.observe(loop.header()).objects["coaster"])[0][2]
    pick_then(loop, plan, MoveObject("coaster", pose=Pose(position=Vec3(*FAR_LEFT_XY, z))))
    assert loop.run_until(
        lambda: loop.runner.plan.revision > 0 and loop.runner.status.state == "finished", 60
    )
    loop.run_for(0.5)
    policies = [r.policy for r in loop.of(ReactionRequest)]
    assert "symb.replan" in policies, policies
    final = loop.runner.plan
    assert [a.name for a in final.actions][1:] == ["handover", "place"], [a.name for a in final.actions]
    assert any(e.event == "preempted" and e.step_id == "a1.carry" for e in loop.step_events())
    assert per_period_changes(loop).max() <= MAX_STEP_RAD + 1e-9
    outcome = loop.outcome()
    assert outcome.success, outcome.measures
