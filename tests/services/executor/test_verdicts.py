"""``verdicts: wait``, the second seed's execution system: after each action the arms hold until the
detector's final verdict on it; a success goes on, a failure stops the task (``stop``) or is left to an
``action_success`` RT (``react``); an unavailable verdict (no model) ends the wait unjudged; no verdict
in time asks an operator. The detector's messages are sent to the Runner (and the Engine) as the bus
delivers them."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from cli.loop import Loop
from common.errors import ConfigError
from common.messages import (
    DetectorVerdict,
    ExpectedState,
    OperatorAnswer,
    OperatorRequest,
    Plan,
    ReactionRequest,
)
from services.executor.config import RunnerConfig
from services.executor.verdicts import NO_MODEL
from services.reactivity.engine import Engine, EngineConfig
from services.reactivity.library import BUILTIN_DIR, load_library

DETECTOR_RTS = Path(__file__).parents[3] / "deploy" / "rts" / "detector"
HELD_S = 1.0
"""How long a test lets the arms wait for a verdict that does not come yet."""
MODEL = "detect-pick.pt@3"


def verdict(loop: Loop, plan: Plan, action: int, failure: float, **fields) -> DetectorVerdict:
    """The detector's judgement of ``plan``'s action ``action``: final unless ``final=False``."""
    judged = plan.actions[action]
    return DetectorVerdict(
        loop.header(), plan.plan_id, judged.id, judged.name, 1.0 - failure, failure, MODEL, **fields
    )


def no_model(loop: Loop, plan: Plan, action: int) -> DetectorVerdict:
    """What a detector without a model says at an action's end."""
    judged = plan.actions[action]
    return DetectorVerdict(loop.header(), plan.plan_id, judged.id, judged.name, 0.0, 0.0, available=False)


def waiting_on(loop: Loop) -> str:
    """The action id the Runner holds for a verdict on, or ""."""
    status = loop.runner.status
    return status.action_id if status.state == "holding" and "verdict on action" in status.why else ""


def run_until_done(loop: Loop, plan: Plan, action: int, timeout_s: float = 30.0) -> int:
    """Run until the last step of ``plan``'s action ``action`` finished; the sim time it did (where a
    waiting Runner holds)."""
    last = plan.actions[action].steps[-1].id
    assert loop.run_until(lambda: any(e.step_id == last for e in loop.step_events("finished")), timeout_s)
    return loop.now_ns


def started(loop: Loop, plan: Plan, action: int) -> bool:
    first = plan.actions[action].steps[0].id
    return any(e.step_id == first for e in loop.step_events("started"))


def test_wait_holds_the_arms_after_each_action_until_its_final_verdict_then_goes_on(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", verdicts="wait")
    loop.start(plan)
    for index, action in enumerate(plan.actions):
        held_ns = run_until_done(loop, plan, index)
        status = loop.runner.status
        assert status.state == "holding" and f"verdict on action {action.id} ({action.name})" in status.why
        assert (status.action_id, status.step_id) == (action.id, action.steps[-1].id)
        loop.send(verdict(loop, plan, index, 0.9, final=False))  # live: judges a running execution
        loop.run_for(HELD_S)
        assert loop.last_change_ns(held_ns, loop.now_ns) <= held_ns, "nothing moves while waiting"
        assert loop.ended(plan.plan_id) is None and waiting_on(loop) == action.id
        assert index + 1 == len(plan.actions) or not started(loop, plan, index + 1)
        expected = loop.of(ExpectedState)[-1]
        assert (expected.action_id, expected.step_id, expected.holding) == (action.id, "", True), (
            "it still reports the action, with no step running"
        )
        loop.send(verdict(loop, plan, index, 0.1))
        loop.tick()
        assert index + 1 == len(plan.actions) or started(loop, plan, index + 1)
    assert loop.ended(plan.plan_id).event == "finished"
    loop.run_for(0.5)
    outcome = loop.outcome()
    assert outcome.success, outcome.measures


def test_a_failed_verdict_stops_the_task_naming_the_action_label_probability_and_model(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", verdicts="wait")
    loop.start(plan)
    held_ns = run_until_done(loop, plan, 0)
    loop.send(verdict(loop, plan, 0, 0.83, label="pick"))
    loop.run_for(HELD_S)
    ended = loop.ended(plan.plan_id)
    assert ended is not None and ended.event == "failed", ended
    action = plan.actions[0]
    for part in (f"action {action.id} ({action.name})", "pick failure p=0.83 > 0.5", MODEL):
        assert part in ended.reason, ended.reason
    status = loop.runner.status
    assert status.state == "failed" and status.why == ended.reason
    assert not started(loop, plan, 1) and loop.last_change_ns(held_ns, loop.now_ns) <= held_ns


def test_unavailable_verdicts_end_each_wait_unjudged_and_the_missing_model_is_logged_once(
    plan_for, make_loop, caplog
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", verdicts="wait")
    loop.start(plan)
    with caplog.at_level(logging.WARNING, logger="services.executor.runner"):
        for index, action in enumerate(plan.actions):
            run_until_done(loop, plan, index)
            assert waiting_on(loop) == action.id
            loop.send(no_model(loop, plan, index))
            loop.tick()
            assert index + 1 == len(plan.actions) or started(loop, plan, index + 1)
    assert loop.ended(plan.plan_id).event == "finished"
    assert [r.message for r in caplog.records].count(NO_MODEL) == 1


def test_no_verdict_in_time_asks_an_operator_naming_the_action_and_a_resume_goes_on(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", verdicts="wait", verdict_timeout_s=0.5)
    loop.start(plan)
    held_ns = run_until_done(loop, plan, 0)
    loop.run_for(0.6)
    (request,) = loop.of(OperatorRequest)
    action = plan.actions[0]
    assert (
        request.what_failed
        == f"no verdict from the detector on action {action.id} ({action.name}) within 0.5 s"
    )
    assert (request.action_id, request.step_id) == (action.id, action.steps[-1].id)
    assert loop.runner.status.state == "paused" and loop.last_change_ns(held_ns, loop.now_ns) <= held_ns
    loop.send(OperatorAnswer(loop.header(), request.request_id, "resume", "tester"))
    loop.tick()
    assert started(loop, plan, 1) and loop.runner.status.state == "running"


def test_react_leaves_a_failed_verdict_to_the_action_success_rt_whose_replan_runs_on(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", verdicts="wait", on_failed_verdict="react")
    library = load_library([BUILTIN_DIR, DETECTOR_RTS])
    assert "action_success" in library.rts and not library.errors, library.errors
    loop.engine = Engine(library, EngineConfig())
    loop.start(plan)
    run_until_done(loop, plan, 0)
    failed = verdict(loop, plan, 0, 0.9, label="pick")
    loop.send(failed)
    loop.send(failed, "engine")
    assert loop.run_until(lambda: loop.of(ReactionRequest), 1.0)
    (request,) = loop.of(ReactionRequest)
    assert request.policy == "symb.replan" and [t.rt for t in request.triggers] == ["action_success"]
    assert (request.action_id, request.step_id) == (plan.actions[0].id, ""), "about the action, no step"
    status, action = loop.runner.status, plan.actions[0]
    assert loop.ended(plan.plan_id) is None and (status.state, status.action_id) == ("holding", action.id)
    assert f"the detector judged action {action.id} ({action.name}) failed" in status.why, status.why

    assert loop.run_until(lambda: loop.runner.plan.revision == 1, 5.0), "the replan was applied"
    replanned = loop.runner.plan
    assert all(a.id.startswith("r1.") for a in replanned.actions), "symb.replan's actions are new"
    for index, action in enumerate(replanned.actions):
        assert loop.run_until(lambda a=action: waiting_on(loop) == a.id, 30.0)
        loop.send(verdict(loop, replanned, index, 0.1))
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 1.0)
    assert loop.ended(plan.plan_id).event == "finished"
    loop.run_for(0.5)
    outcome = loop.outcome()
    assert outcome.success, outcome.measures


def test_ignore_is_the_default_and_runs_on_whatever_the_detector_says(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster")
    assert loop.runner.config.verdicts == "ignore"
    loop.start(plan)
    run_until_done(loop, plan, 0)
    assert started(loop, plan, 1), "the next action started at once"
    loop.send(verdict(loop, plan, 0, 1.0))
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    assert loop.ended(plan.plan_id).event == "finished" and not loop.of(OperatorRequest)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"verdicts": "wait", "on_failed_verdict": "react", "mode": "open_loop"}, "needs mode='reactive'"),
        ({"verdict_threshold": 1.5}, r"verdict_threshold must be in \[0, 1\], got 1.5"),
        ({"verdict_timeout_s": 0.0}, "verdict_timeout_s must be a positive number"),
    ],
)
def test_bad_verdict_settings_are_refused_naming_the_field(fields, message):
    with pytest.raises(ConfigError, match=message):
        RunnerConfig(**fields)
