"""The twin process on a private router: observed state, world, commands, injections, episodes, lockstep."""

from __future__ import annotations

import itertools
import threading

import pytest

from common.bus import Bus, BusConfig
from common.messages import (
    EpisodeRequest,
    GripperCommand,
    GripperTarget,
    Header,
    Injection,
    JointTrajectory,
    JointTrajectorySegment,
    MoveObject,
    TickAck,
    TrajectoryPoint,
    Vec3,
)
from common.procs import Proc, wait_for
from common.topics import (
    COMMAND_RESULT,
    EPISODE,
    GRIPPER_COMMAND,
    INJECTION,
    INJECTION_RESULT,
    JOINT_COMMAND,
    OBSERVED,
    OUTCOME,
    WORLD,
    health_topic,
    tick_ack_topic,
)

SCENE = "coaster"
H = Header(robot="sim", seq=0, stamp_ns=0)


class Inbox:
    def __init__(self) -> None:
        self.items: list = []
        self.lock = threading.Lock()

    def __call__(self, msg) -> None:
        with self.lock:
            self.items.append(msg)

    def snapshot(self) -> list:
        with self.lock:
            return list(self.items)

    def __len__(self) -> int:
        with self.lock:
            return len(self.items)


def start_twin(router: str, log, *settings: str) -> Proc:
    args = ["--router", router, "--set", f"scene={SCENE}", "--set", "noise=false"]
    for setting in settings:
        args += ["--set", setting]
    return Proc.module("services.twin", *args, log=log)


@pytest.fixture
def twin(router, tmp_path, bus):
    proc = start_twin(router, tmp_path / "twin.log")
    wait_for(lambda: ("sim", "twin") in bus.alive() or not proc.alive(), timeout=30)
    assert proc.alive(), proc.output()
    yield proc
    assert proc.stop() == 0, proc.output()


def test_observed_state_streams_in_sim_time_with_world_description(bus, twin):
    observed, world = Inbox(), Inbox()
    bus.subscribe(OBSERVED, observed)
    bus.subscribe(WORLD, world)
    wait_for(lambda: len(observed) >= 50 and len(world) >= 1, timeout=30)
    stamps = [m.header.stamp_ns for m in observed.snapshot()]
    steps = {b - a for a, b in itertools.pairwise(stamps)}
    assert steps == {10_000_000}, "one control period of 10 ms between observed states"
    last = observed.snapshot()[-1]
    assert len(last.joints.names) == len(last.joints.positions) > 14
    assert {"left", "right"} <= set(last.end_effectors)
    assert {"bottle", "coaster"} <= set(last.objects)
    assert world.snapshot()[0].scene == SCENE
    assert {o.name for o in world.snapshot()[0].objects} >= {"bottle", "coaster"}


def test_refused_command_is_answered_and_the_robot_holds(bus, twin):
    observed, results = Inbox(), Inbox()
    bus.subscribe(OBSERVED, observed)
    bus.subscribe(COMMAND_RESULT, results)
    wait_for(lambda: len(observed) > 5)
    before = observed.snapshot()[-1].joints
    bad = JointTrajectory(["no_such_joint"], [TrajectoryPoint(10_000_000, [0.3])])
    bus.publisher(JOINT_COMMAND).publish(
        JointTrajectorySegment(header=H, command_id="c1", start_ns=0, trajectory=bad)
    )
    bus.publisher(GRIPPER_COMMAND).publish(
        GripperCommand(
            header=H, command_id="c2", start_ns=0, target=GripperTarget(gripper="tail", opening=1.0)
        )
    )
    wait_for(lambda: len(results) == 2, timeout=30)
    by_id = {r.command_id: r for r in results.snapshot()}
    assert by_id["c1"].status == "refused" and "no_such_joint" in by_id["c1"].reason
    assert by_id["c2"].status == "refused" and "tail" in by_id["c2"].reason
    ((_, health),) = bus.query(health_topic("twin").key("sim"))
    rejected = health.rejected
    assert rejected[JOINT_COMMAND.key("sim")] == {"refused": 1}, rejected
    assert rejected[GRIPPER_COMMAND.key("sim")] == {"refused": 1}, rejected
    n = len(observed)
    wait_for(lambda: len(observed) > n + 30)
    after = observed.snapshot()[-1].joints
    assert after.names == before.names
    assert max(abs(a - b) for a, b in zip(after.positions, before.positions, strict=True)) < 2e-3
    assert twin.alive()


def test_injections_are_echoed_with_sim_time_and_bad_ones_refused(bus, twin):
    results, world = Inbox(), Inbox()
    bus.subscribe(INJECTION_RESULT, results)
    bus.subscribe(WORLD, world)
    wait_for(lambda: len(world) >= 1, timeout=30)
    pub = bus.publisher(INJECTION)
    pub.publish(
        Injection(header=H, request_id="i1", fault=MoveObject(object="coaster", delta=Vec3(0.0, 0.05, 0.0)))
    )
    pub.publish(
        Injection(header=H, request_id="i2", fault=MoveObject(object="unicorn", delta=Vec3(0.0, 0.05, 0.0)))
    )
    wait_for(lambda: len(results) == 2, timeout=30)
    by_id = {r.request_id: r for r in results.snapshot()}
    assert by_id["i1"].status == "applied" and by_id["i1"].header.stamp_ns > 0
    assert by_id["i2"].status == "refused" and "unicorn" in by_id["i2"].reason


def test_episode_reset_publishes_the_final_outcome_and_restarts_sim_time(bus, twin):
    observed, outcomes = Inbox(), Inbox()
    bus.subscribe(OBSERVED, observed)
    bus.subscribe(OUTCOME, outcomes)
    wait_for(lambda: len(observed) > 20)
    pub = bus.publisher(EPISODE)
    pub.publish(EpisodeRequest(header=H, request_id="q1", action="outcome"))
    wait_for(lambda: len(outcomes) == 1, timeout=30)
    assert outcomes.snapshot()[0].request_id == "q1" and not outcomes.snapshot()[0].final
    before_reset = observed.snapshot()[-1].header.stamp_ns
    pub.publish(EpisodeRequest(header=H, request_id="r1", action="reset", seed=7))
    wait_for(lambda: len(outcomes) == 2, timeout=30)
    ended = outcomes.snapshot()[1]
    assert ended.final and ended.request_id == "r1" and ended.scene == SCENE
    assert ended.elapsed_ns >= before_reset
    wait_for(lambda: observed.snapshot()[-1].header.stamp_ns < before_reset, timeout=30)


def test_lockstep_advances_one_period_per_acknowledged_tick(router, tmp_path):
    proc = start_twin(router, tmp_path / "twin.log", "clock=lockstep", "clocked=[stepper]")
    with Bus(BusConfig(router=router), "sim", "stepper") as bus:
        observed = Inbox()
        bus.subscribe(OBSERVED, observed)
        acks = bus.publisher(tick_ack_topic("stepper"))
        try:
            wait_for(lambda: len(observed) >= 1, timeout=30)
            threading.Event().wait(1.2)
            assert {m.header.stamp_ns for m in observed.snapshot()} == {0}, "no ack, no progress"
            for tick in range(20):
                stamp = tick * 10_000_000
                wait_for(lambda s=stamp: any(m.header.stamp_ns == s for m in observed.snapshot()), timeout=30)
                acks.publish(TickAck(header=acks.header(stamp), service="stepper", stamp_ns=stamp))
            wait_for(lambda: observed.snapshot()[-1].header.stamp_ns == 200_000_000, timeout=30)
            stamps = sorted({m.header.stamp_ns for m in observed.snapshot()})
            assert stamps == [t * 10_000_000 for t in range(21)]
        finally:
            assert proc.stop() == 0, proc.output()


def test_an_unknown_scene_refuses_to_start_naming_the_choices(router, tmp_path):
    proc = Proc.module("services.twin", "--router", router, "--set", "scene=moon", log=tmp_path / "t.log")
    assert proc.exit_code(30) != 0
    assert "moon" in proc.output() and "pour" in proc.output()


def test_observe_rate_must_divide_the_physics_rate(router, tmp_path):
    proc = start_twin(router, tmp_path / "t.log", "observe_hz=300")
    assert proc.exit_code(30) != 0
    assert "must divide the physics rate" in proc.output()
