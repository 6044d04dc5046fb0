"""The whole domain fed lists of real messages: what the issue asks, without a bus."""

from __future__ import annotations

import math

import msgspec
import pytest

from common.messages import DetectorVerdict, Fact, Pose, Quat, Vec3
from tests.services.reactivity.builders import (
    MS,
    PERIOD_NS,
    SYMBOLIC_RT,
    applied,
    engine,
    events,
    expected,
    header,
    monitor_command,
    not_applicable,
    observed,
    requests,
    run,
    samples,
    step_event,
    write_rt,
)

IN_HAND = "in_hand(hand=right, object=container)"
TARGET = "object_localization(object=target)"
PULL = {"a": "right", "p": "plug", "s": "socket", "hand": "right"}
DISCONNECT = "disconnect(a=right, hand=right, p=plug, s=socket)"


def _triggers(action: str, args: dict[str, str], dx: float) -> bool:
    eng = engine()
    eng.handle(expected(action, args))
    return bool(requests(run(eng, samples(0, 20, container_dx=dx))))


@pytest.mark.parametrize(
    ("action", "args", "dx", "fires"),
    [
        ("pick", {}, 0.02, False),
        ("pick", {}, 0.035, True),
        ("pour", {"r": "big_bowl"}, 0.015, False),
        ("pour", {}, 0.015, True),
        ("pour", {"r": "big_bowl"}, 0.009, False),
        ("pour", {"r": "narrow_bottle"}, 0.009, True),
        ("pour", {"r": "narrow_bottle"}, 0.004, False),
    ],
)
def test_in_hand_triggers_above_the_tolerance_for_the_action_in_effect_and_not_below(action, args, dx, fires):
    assert _triggers(action, args, dx) is fires


def test_noise_within_the_debounce_does_not_trigger():
    eng = engine()
    eng.handle(expected("pour", {"r": "narrow_bottle"}))
    noisy = [observed(i * PERIOD_NS, container_dx=0.02 if i % 4 < 2 else 0.0) for i in range(100)]
    assert requests(run(eng, noisy)) == []


def test_in_hand_and_object_localization_together_give_one_merged_request_with_both_objects():
    eng = engine()
    eng.handle(expected("pour"))
    out = run(eng, samples(0, 12, container_dx=0.03, target_dx=0.05))
    (req,) = requests(out)
    assert req.policy == "geom.adapt"
    assert {t.monitor_id for t in req.triggers} == {IN_HAND, TARGET}
    by_object = {name: t for t in req.triggers for name in t.offsets}
    assert by_object["target"].offsets["target"].position.x == pytest.approx(0.05)
    assert by_object["target"].observed["target"].position.x == pytest.approx(0.5)
    assert by_object["target"].expected["target"].position.x == pytest.approx(0.45)
    (replan,) = requests(eng.handle(not_applicable(req)))
    assert replan.policy == "geom.replan" and {t.monitor_id for t in replan.triggers} == {IN_HAND, TARGET}


def test_geom_and_symb_replans_together_give_symb_replan(tmp_path):
    write_rt(tmp_path, "upright", SYMBOLIC_RT)
    eng = engine(tmp_path)
    eng.handle(expected("pour"))
    tilted = [observed(i * PERIOD_NS, container_dx=0.05) for i in range(5)]
    tilted += [
        o.__class__(
            header=o.header,
            objects=o.objects,
            end_effectors=o.end_effectors,
            facts=[Fact("tilted", ("container",))],
        )
        for o in samples(5 * PERIOD_NS, 8, container_dx=0.05)
    ]
    (req,) = requests(run(eng, tilted))
    assert req.policy == "symb.replan"
    assert {t.monitor_id: t.policy for t in req.triggers} == {
        IN_HAND: "geom.adapt",
        "upright(hand=right, object=container)": "symb.replan",
    }


def test_not_applicable_replies_walk_the_ladder_to_teleop():
    eng = engine()
    eng.handle(expected("pour"))
    (req,) = requests(run(eng, samples(0, 12, container_dx=0.05)))
    policies = [req.policy]
    for _ in range(3):
        (req,) = requests(eng.handle(not_applicable(req)))
        policies.append(req.policy)
    assert policies == ["geom.adapt", "geom.replan", "symb.replan", "teleop.error"]
    last = eng.handle(not_applicable(req))
    assert requests(last) == [] and [e.kind for e in events(last)] == ["exhausted"]


def _pulling(t_ns: int, lag: float) -> object:
    obs = observed(t_ns)
    hand = Pose(position=Vec3(0.3 - lag, 0.0, 0.1))
    return obs.__class__(header=obs.header, objects=obs.objects, end_effectors={"right": hand})


def _disconnect_engine():
    eng = engine()
    eng.handle(
        expected("unplug", {}, commanded_ee={"right": Pose(position=Vec3(0.3, 0.0, 0.1))}, step="pull")
    )
    eng.handle(monitor_command("start", "disconnect", "pull", PULL))
    return eng


def test_disconnect_is_started_by_its_step_and_completes_it_on_the_drop():
    eng = _disconnect_engine()
    lags = [0.001] * 3 + [0.012] * 20 + [0.002] * 12
    out = run(eng, [_pulling(i * PERIOD_NS, lag) for i, lag in enumerate(lags)])
    (req,) = requests(out)
    assert req.policy == "step.complete" and req.step_id == "pull"
    # the drop at 23; the smoothed lag (50 ms) falls below the threshold within a few samples, then
    # the 20 ms debounce and the 10 ms selection window
    assert 26 * PERIOD_NS <= req.header.stamp_ns <= 23 * PERIOD_NS + 100 * MS
    out = eng.handle(step_event("pull", "preempted"))
    assert [e.kind for e in events(out)] == ["resolved"]
    assert f"{DISCONNECT}@pull" not in {m.monitor_id for m in eng.status().monitors}


def test_disconnect_runs_its_timeout_ladder_when_no_drop_comes_within_timeout_s():
    eng = _disconnect_engine()
    out = run(eng, [_pulling(t, 0.012) for t in range(0, 1_530 * MS, PERIOD_NS)])
    (req,) = requests(out)
    assert req.policy == "symb.replan" and req.header.stamp_ns == 1_510 * MS
    (timed_out,) = events(out, "timed_out")
    assert "timed out after 1.500 s" in timed_out.detail
    (nxt,) = requests(eng.handle(not_applicable(req)))
    assert nxt.policy == "teleop.error"


def test_disconnect_stops_with_its_step_and_then_runs_its_timeout_ladder():
    eng = _disconnect_engine()
    run(eng, [_pulling(i * PERIOD_NS, 0.012) for i in range(10)])
    out = eng.handle(step_event("pull", "finished"))
    assert [e.kind for e in events(out)] == ["timed_out"]
    (req,) = requests(run(eng, samples(10 * PERIOD_NS, 2)))
    assert req.policy == "symb.replan"
    assert (req.action_id, req.step_id) == ("p1-a1", "pull"), "about the step it ran with, not the next one"
    assert f"{DISCONNECT}@pull" not in {m.monitor_id for m in eng.status().monitors}


def _pull(eng, step: str, start_ns: int, lags: list[float]) -> list:
    """The plan at ``step``, which starts the disconnect monitor at ``start_ns`` and pulls with these
    hand lags, a sample each; what the engine said."""
    commanded = {"right": Pose(position=Vec3(0.3, 0.0, 0.1))}
    eng.handle(expected("unplug", {}, commanded_ee=commanded, step=step))
    eng.handle(monitor_command("start", "disconnect", step, PULL, t_ns=start_ns))
    return run(eng, [_pulling(start_ns + i * PERIOD_NS, lag) for i, lag in enumerate(lags)])


STUCK = [0.012] * 153
"""Past the timeout, never dropping."""


def test_a_pull_that_times_out_again_after_its_replan_climbs_the_ladder_until_one_completes():
    eng = _disconnect_engine()
    (replan,) = requests(run(eng, [_pulling(t, 0.012) for t in range(0, 1_530 * MS, PERIOD_NS)]))
    eng.handle(applied(replan))
    out = _pull(eng, "r1.pull", 2_000 * MS, STUCK)
    (operator,) = requests(out)
    assert (operator.policy, operator.step_id, operator.attempt) == ("teleop.error", "r1.pull", 0)
    (timed_out,) = events(out, "timed_out")
    assert timed_out.policy == "teleop.error" and "as the 1 run(s) of it before did" in timed_out.detail
    eng.handle(step_event("r1.pull", "preempted"))
    assert [r.policy for r in requests(_pull(eng, "r2.pull", 4_000 * MS, STUCK))] == ["teleop.error"]
    eng.handle(step_event("r2.pull", "preempted"))
    (complete,) = requests(_pull(eng, "r3.pull", 6_000 * MS, [0.001] * 3 + [0.012] * 20 + [0.002] * 12))
    assert complete.policy == "step.complete"
    eng.handle(step_event("r3.pull", "finished"))
    assert [r.policy for r in requests(_pull(eng, "r4.pull", 7_000 * MS, STUCK))] == ["symb.replan"]


def test_estop_wins_over_everything_on_the_first_sample_that_shows_it():
    eng = engine()
    eng.handle(expected("pour"))
    out = run(eng, samples(0, 5, container_dx=0.05))  # in_hand triggered at 40 ms: the window is open
    assert requests(out) == [] and events(out, "triggered")
    (req,) = requests(eng.handle(observed(5 * PERIOD_NS - 5 * MS, container_dx=0.05, estop=True)))
    assert req.policy == "exec.halt" and req.header.stamp_ns == 45 * MS
    assert {t.monitor_id for t in req.triggers} == {"estop()", IN_HAND}


def test_estop_supersedes_a_pending_replan_and_resolves_when_released():
    eng = engine()
    eng.handle(expected("pour"))
    (first,) = requests(run(eng, samples(0, 12, container_dx=0.05)))
    (halt,) = requests(eng.handle(observed(12 * PERIOD_NS, container_dx=0.05, estop=True)))
    assert halt.policy == "exec.halt" and halt.supersedes == first.request_id
    out = eng.handle(observed(13 * PERIOD_NS))
    assert [e.kind for e in events(out)] == ["resolved"]
    assert requests(eng.handle(applied(first))) == []


def test_monitors_re_arm_only_when_the_executor_reports_the_update_applied():
    eng = engine()
    eng.handle(expected("pour"))
    (req,) = requests(run(eng, samples(0, 12, container_dx=0.05)))
    assert requests(run(eng, samples(12 * PERIOD_NS, 50, container_dx=0.05))) == []
    eng.handle(expected("pour", revision=1))
    assert requests(run(eng, samples(62 * PERIOD_NS, 20, container_dx=0.05))) == []
    eng.handle(applied(req))
    (again,) = requests(run(eng, samples(82 * PERIOD_NS, 20, container_dx=0.05)))
    assert again.request_id != req.request_id and again.revision == 1


def _episode(eng, plan: str) -> list:
    """One episode from sim time 0: the pour of ``plan`` with the container slipping, never answered."""
    eng.handle(expected("pour", plan=plan))
    return run(eng, samples(0, 30, container_dx=0.05))


def test_a_sim_clock_that_goes_back_starts_a_new_episode_answered_as_a_fresh_engine_answers_it():
    eng = engine()
    (stale,) = requests(_episode(eng, "p1"))
    assert eng.reactions.pending is not None, "the first episode ends with its request unanswered"
    again = _episode(eng, "p2")
    assert again == _episode(engine(), "p2"), "nothing of the last episode is left"
    (req,) = requests(again)
    assert req.request_id != stale.request_id and req.supersedes == "" and req.plan_id == "p2"
    assert requests(eng.handle(not_applicable(stale))) == [], "answers to the last episode are ignored"


def test_a_new_rt_with_a_learned_failure_monitor_from_a_temporary_directory(tmp_path):
    write_rt(
        tmp_path,
        "detector",
        'activation: "action(pour)"\nmonitoring: {function: learned_failure, state: verdict}\n'
        "reaction: {trigger: [geom.replan, symb.replan]}\nparameters: {default: {threshold: 0.7}}\n",
    )
    eng = engine(tmp_path, builtin=False)
    eng.handle(expected("pour"))
    verdict = DetectorVerdict(
        header=header(),
        plan_id="p1",
        action_id="p1-a1",
        action_name="pour",
        success=0.1,
        failure=0.9,
        final=False,
    )
    assert requests(run(eng, samples(0, 3))) == []
    eng.handle(verdict)
    (req,) = requests(run(eng, samples(3 * PERIOD_NS, 3)))
    assert req.policy == "geom.replan" and req.triggers[0].value == pytest.approx(0.9)


def test_status_shows_each_instance_its_reading_and_where_its_parameters_came_from():
    eng = engine()
    eng.handle(expected("pour", {"r": "narrow_bottle"}))
    run(eng, samples(0, 2, container_dx=0.004))
    info = {m.monitor_id: m for m in eng.status().monitors}[IN_HAND]
    assert info.state == "active" and info.function == "pose_deviation"
    assert info.value == pytest.approx(0.004) and info.threshold == pytest.approx(0.006)
    assert info.parameter_sources["position_m"] == "actions.pour.args[0]"
    assert info.bindings == {"object": "container", "hand": "right"}


def test_a_trigger_carries_the_first_violating_sample_so_its_own_latency_is_the_debounce():
    eng = engine()
    eng.handle(expected("pick"))
    calm = samples(0, 3)
    out = run(eng, [*calm, *samples(3 * PERIOD_NS, 10, container_dx=0.05)])
    (fired,) = events(out, "triggered")
    (req,) = requests(out)
    assert fired.since_ns == 30 * MS and fired.header.stamp_ns == 70 * MS, "40 ms of in_hand's debounce"
    assert req.triggers[0].since_ns == 30 * MS and req.triggers[0].stamp_ns == 70 * MS


def test_an_object_flung_aside_is_detected_on_the_way_and_reacted_to_where_it_stops():
    eng = engine()
    eng.handle(expected("pour"))
    flung = [observed(i * PERIOD_NS, target_dx=0.02 * i) for i in range(10)]  # 2 m/s, to 0.18 m
    out = run(eng, [*flung, *samples(10 * PERIOD_NS, 5, target_dx=0.18)])
    (fired,) = events(out, "triggered")
    (req,) = requests(out)
    assert (fired.since_ns, fired.header.stamp_ns) == (PERIOD_NS, 5 * PERIOD_NS), "past 1.5 cm, 40 ms on"
    assert req.header.stamp_ns == 10 * PERIOD_NS, "the request waits for the first sample it stands still"
    assert req.triggers[0].offsets["target"].position.x == pytest.approx(0.10), "the detection's own pose"
    assert req.triggers[0].stamp_ns == fired.header.stamp_ns


def _tilted(t_ns: int, radians: float) -> object:
    obs = observed(t_ns)
    half = radians / 2
    turned = Pose(
        position=obs.objects["container"].position, orientation=Quat(math.cos(half), 0, math.sin(half), 0)
    )
    return msgspec.structs.replace(obs, objects={**obs.objects, "container": turned})


@pytest.mark.parametrize(("support", "fires"), [("coaster", True), ("table", False)])
def test_a_place_on_the_coaster_corrects_a_tilt_in_the_hand_that_a_place_elsewhere_lets_be(support, fires):
    eng = engine()
    eng.handle(expected("place", {"a": "right", "o": "container", "s": support}))
    out = run(eng, [_tilted(i * PERIOD_NS, 0.07) for i in range(8)])
    assert bool(requests(out)) is fires
