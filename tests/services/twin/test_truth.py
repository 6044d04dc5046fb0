"""The ground-truth judge on real physics: a pick that grasps, one that misses, a drop in transport."""

from __future__ import annotations

import pytest

from cli.loop import Loop
from common.errors import ConfigError
from common.messages import Header, MoveObject, ObjectInHandOffset, Plan, Pose, StepEvent, Vec3
from services.executor.runner import Runner, RunnerConfig
from services.twin.noise import Noise
from services.twin.scenes import scene_goal
from services.twin.sim import Sim
from services.twin.truth import Judged, Truth

H = Header(robot="sim", seq=0, stamp_ns=0)
PICK = Judged("pick", "bottle", "right")
CARRY = Judged("transport", "bottle", "right")


@pytest.fixture(scope="module")
def plan(hybrid, sims) -> Plan:
    """The coaster scene's pick and place, planned once from its noise-free start."""
    sim = sims.setdefault("coaster", Sim("coaster", 0, noise=Noise.off()))
    sim.noise = Noise.off()
    sim.reset(seed=0)
    return hybrid.plan(sim.observe(H), sim.world(H), list(scene_goal("coaster")), header=H, plan_id="truth")


def _run_to(loop: Loop, step_id: str, event: str) -> None:
    """Tick until ``step_id`` has had ``event``."""

    def reached() -> bool:
        return any(e.step_id == step_id and e.event == event for e in loop.of(StepEvent))

    assert loop.run_until(reached, timeout_s=20.0), f"{step_id} never {event}"


@pytest.fixture
def loop(coaster_sim, kinematics, plan) -> Loop:
    loop = Loop(coaster_sim, Runner(RunnerConfig(mode="open_loop"), kinematics))
    loop.start(plan)
    return loop


@pytest.mark.physics
def test_a_pick_that_grasps_and_a_carry_that_holds_succeed(loop):
    truth = Truth(loop.sim)
    _run_to(loop, "a0.reach", "started")
    before = truth.snapshot()
    _run_to(loop, "a0.lift", "finished")
    lifted = truth.snapshot()
    assert truth.judge(PICK, before, lifted).success
    _run_to(loop, "a1.carry", "finished")
    assert truth.judge(CARRY, lifted, truth.snapshot()).success


@pytest.mark.physics
def test_a_grasp_missed_because_the_object_moved_away_before_the_close_fails(loop):
    truth = Truth(loop.sim)
    _run_to(loop, "a0.reach", "started")
    before = truth.snapshot()
    loop.run_for(0.3)
    loop.inject(MoveObject("bottle", delta=Vec3(0.08, 0.0, 0.0), slide_s=0.2))
    _run_to(loop, "a0.lift", "finished")
    verdict = truth.judge(PICK, before, truth.snapshot())
    assert not verdict.success
    assert verdict.reason == "bottle is not between the right fingers"


@pytest.mark.physics
def test_an_object_slipping_out_of_the_hand_in_transport_fails(loop):
    truth = Truth(loop.sim)
    _run_to(loop, "a1.carry", "started")
    before = truth.snapshot()
    loop.run_for(0.4)
    loop.inject(ObjectInHandOffset("bottle", Pose(Vec3(0.0, 0.0, -0.08))))
    _run_to(loop, "a1.carry", "finished")
    verdict = truth.judge(CARRY, before, truth.snapshot())
    assert (verdict.success, verdict.reason) == (False, "bottle left the right hand (dropped)")


def test_an_unknown_kind_is_refused_with_the_kinds(coaster_sim):
    truth = Truth(coaster_sim)
    now = truth.snapshot()
    with pytest.raises(ConfigError, match="cannot judge 'wave'; kinds: move, pick, transport"):
        truth.judge(Judged("wave", "bottle", "right"), now, now)
