"""The coaster task of the RT paper (VI-C), closed loop: the bottle is seen 2 cm further than it stands
when the plan is made (so the hand grasps it 2 cm off the planned grasp) and the coaster slides 5 cm
while the hand closes. The coaster is corrected twice: once during the pick, at the pick's tolerance,
while it still slides; then, when the place begins, for the rest of its move, since the place onto a
coaster holds it to a tolerance below the twin's own (1 cm). The bottle lands on the coaster's centre.
"""

from __future__ import annotations

from cli.loop import Loop
from common.messages import MoveObject, PerceptionBias, Plan, Pose, ReactionRequest, Vec3
from tests.services.executor.test_between_steps import run_until_started
from tests.services.planner.conftest import GOALS, H

BELIEVED_FURTHER = PerceptionBias("bottle", Pose(position=Vec3(0.02, 0.0, 0.0)))
"""The bottle is seen 2 cm further from the robot than it stands (until the hand touches it)."""
SLIDE = MoveObject("coaster", delta=Vec3(0.0, 0.05, 0.0), slide_s=0.3)
"""The coaster slides 5 cm aside, over 0.3 s: longer than a trigger's debounce."""


def coaster_requests(loop: Loop) -> list[ReactionRequest]:
    return [r for r in loop.of(ReactionRequest) if any("coaster" in t.offsets for t in r.triggers)]


def test_a_coaster_moved_while_the_hand_closes_is_corrected_again_once_it_stops_and_the_bottle_lands_on_it(
    make_loop, hybrid
):
    loop = make_loop("coaster", mode="reactive", engine=True)
    loop.inject(BELIEVED_FURTHER)
    plan: Plan = hybrid.plan(
        loop.sim.observe(H), loop.sim.world(H), GOALS["coaster"], header=H, plan_id="plan-coaster-biased"
    )
    loop.start(plan)
    run_until_started(loop, "a0.close")
    loop.inject(SLIDE)
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    assert loop.ended(plan.plan_id).event == "finished"
    loop.run_for(0.5)

    first, second = coaster_requests(loop)
    assert first.step_id.startswith("a0.") and second.step_id.startswith("a1."), (first, second)
    assert first.policy == second.policy == "geom.adapt"
    seen_mid_slide = first.triggers[0].offsets["coaster"].position.y
    assert 0.03 < seen_mid_slide < 0.045, "the first correction is taken while the coaster still slides"
    outcome = loop.outcome()
    assert outcome.success, outcome.measures
    assert outcome.measures["bottle_coaster_distance_m"] < 0.006, outcome.measures
