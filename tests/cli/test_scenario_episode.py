"""An episode as a state machine, fed a scripted stack's traffic in order: what it publishes, when it
ends, and what its result says (success, reactions, latencies, errors). No bus: these are the messages
the twin, planner, executor and reactivity service send during a run of the shipped plug scenarios."""

from __future__ import annotations

import msgspec
import pytest

from cli.scenario import Episode, find, load
from common.messages import (
    EpisodeRequest,
    ExpectedState,
    Fact,
    Header,
    Injection,
    InjectionResult,
    MonitorStatus,
    ObservedState,
    OperatorAnswer,
    OperatorRequest,
    Outcome,
    Plan,
    PlanEvent,
    PlanRequest,
    ReactionRequest,
    SetReleaseForce,
    StepEvent,
    Trigger,
    WorldDescription,
)
from common.messages.reactivity import ReactionEvent

MS = 1_000_000
CONNECTED = Fact("connected", ("plug", "socket"))
MONITOR = "disconnect(hand=right)@a1.pull"


def _h(t_ms: int) -> Header:
    return Header("sim", 0, t_ms * MS)


class Script:
    """Feeds an episode at increasing wall times (1 ms of wall per message) and keeps what it said."""

    def __init__(self, episode: Episode) -> None:
        self.episode, self.wall_ns, self.said = episode, 0, []
        self.said += episode.start(self.wall_ns)

    def __call__(self, *messages: msgspec.Struct) -> list[msgspec.Struct]:
        said = []
        for msg in messages:
            self.wall_ns += MS
            said += self.episode.handle(msg, self.wall_ns)
        self.said += said
        return said

    def observed(self, t_ms: int, *facts: Fact) -> list[msgspec.Struct]:
        return self(ObservedState(_h(t_ms), facts=list(facts)))


def _fresh_world(script: Script, t_ms: int) -> list[msgspec.Struct]:
    """This episode's world at ``t_ms``, then observed states until the plan request comes."""
    assert script(WorldDescription(_h(t_ms), "plug", 0, "sim")) == []
    assert script.observed(t_ms + 40) == [], "the planner may not have this episode's state yet"
    return script.observed(t_ms + 50)


def _plan() -> Plan:
    return Plan(_h(0), "p1", 0, [Fact("disconnected", ("plug",))], [], request_id="")


def _started(scenario: str, *, mode: str = "reactive") -> Script:
    """A script at the point where the plan runs: reset answered, before-plan injections applied."""
    loaded = load(find(scenario))
    script = Script(Episode(loaded, mode=mode, seed=loaded.scenario.seed))
    (reset,) = script.said
    assert isinstance(reset, EpisodeRequest) and (reset.action, reset.scene, reset.seed) == (
        "reset",
        "plug",
        0,
    )
    script(ExpectedState(_h(0), mode=mode), MonitorStatus(_h(0), library=list(loaded.rts)))
    (inject,) = script(Outcome(_h(0), "plug", 0, 1, False, request_id=reset.request_id))
    assert isinstance(inject, Injection) and isinstance(inject.fault, SetReleaseForce)
    assert script(InjectionResult(_h(10), inject.request_id, "applied")) == []
    assert script(WorldDescription(_h(5), "plug", 0, "sim")) == [], "a world from before the injection"
    (request,) = _fresh_world(script, 20)
    assert isinstance(request, PlanRequest) and request.goal == loaded.goal
    plan = msgspec.structs.replace(_plan(), request_id=request.request_id)
    assert script(plan, PlanEvent(_h(1000), "p1", 0, "accepted")) == []
    assert script.episode.phase == "running"
    return script


def _finish(script: Script, end_ms: int, end: str = "finished") -> Outcome:
    script(PlanEvent(_h(end_ms), "p1", 0, end))
    assert script.episode.phase == "settling"
    assert script.observed(end_ms + 100) == []
    (ask,) = script.observed(end_ms + 500)
    assert isinstance(ask, EpisodeRequest) and ask.action == "outcome"
    outcome = Outcome(_h(end_ms + 510), "plug", 0, 1, end == "finished", {"plug_disconnected": 1.0})
    script(msgspec.structs.replace(outcome, request_id=ask.request_id))
    assert script.episode.done
    return outcome


def test_a_plug_run_reports_success_the_reaction_and_its_latencies_from_the_release():
    script = _started("plug")
    script.observed(5000, CONNECTED)
    script.observed(5010)  # the plug left its socket: the release force took effect here
    script.observed(5070)  # the first sample the monitor saw violated (its lag had dropped)
    trigger = Trigger("disconnect", MONITOR, policy="step.complete")
    script(
        ReactionEvent(_h(5090), "triggered", policy="step.complete", monitors=[MONITOR], since_ns=5070 * MS),
        ReactionRequest(_h(5090), "rx1", "step.complete", "p1", 0, "a1", "a1.pull", triggers=[trigger]),
        StepEvent(_h(5100), "p1", 0, "a1", "a1.pull", "finished", "ended early: step.complete"),
    )
    _finish(script, 5200)
    result = script.episode.result()
    assert result.success, result
    assert result.plan.end == "finished" and result.plan.sim_s == pytest.approx(4.2)
    assert result.reactions.triggered == {"disconnect": 1}
    assert result.reactions.policies == {"step.complete": 1}
    assert result.expected == {"missing_rts": [], "missing_policies": []}
    (latency,) = result.latency
    assert (latency.perturbation, latency.rt, latency.policy) == (
        "release force",
        "disconnect",
        "step.complete",
    )
    assert latency.detection_sim_s == pytest.approx(0.02), "from the first violating sample"
    assert latency.detection_wall_s == pytest.approx(0.001), "that sample's arrival -> the trigger's"
    assert latency.injection_sim_s == pytest.approx(0.08), "from the release"
    assert latency.reaction_sim_s == pytest.approx(0.01)
    assert latency.reacted_by == "step a1.pull finished"
    assert [j.ok for j in result.criteria] == [True]


def test_the_stuck_plug_answers_the_operator_with_abort_and_succeeds_when_the_plan_is_aborted():
    script = _started("plug_stuck")
    (answer,) = script(OperatorRequest(_h(8000), "op1", "disconnect timed out", ["symb.replan"]))
    assert isinstance(answer, OperatorAnswer) and (answer.request_id, answer.decision) == ("op1", "abort")
    outcome = _finish(script, 8100, end="aborted")
    assert outcome.success is False
    result = script.episode.result()
    assert result.plan.end == "aborted"
    assert result.outcome["plug_disconnected"] == 1.0
    assert not result.success, "the criterion is 'not plug_disconnected', and the outcome says it came out"
    assert result.expected["missing_policies"] == ["symb.replan", "teleop.error"]


def test_no_end_within_the_timeout_of_sim_time_ends_the_plan_as_timeout_and_measures_anyway():
    script = _started("plug")
    script.observed(1000 + 39_990)
    assert script.episode.phase == "running"
    script.observed(1000 + 40_010)
    assert script.episode.plan_end.end == "timeout"
    assert script.episode.phase == "settling"


def test_an_executor_in_another_mode_ends_the_episode_naming_both_modes():
    loaded = load(find("plug"))
    script = Script(Episode(loaded, mode="reactive", seed=0))
    script(ExpectedState(_h(0), mode="open_loop"))
    assert script.episode.done
    (error,) = script.episode.result().errors
    assert "runs in open_loop mode, the run asks for reactive" in error


def test_a_reactivity_service_with_other_rts_ends_the_episode_naming_them():
    script = Script(Episode(load(find("plug")), mode="reactive", seed=0))
    script(MonitorStatus(_h(0), library=["estop"]))
    assert "runs the RTs estop" in script.episode.result().errors[0]


def test_a_refused_perturbation_makes_the_run_fail_with_the_twins_reason():
    loaded = load(find("plug"))
    script = Script(Episode(loaded, mode="reactive", seed=0))
    (inject,) = script(Outcome(_h(0), "plug", 0, 1, False, request_id=script.said[0].request_id))
    script(InjectionResult(_h(10), inject.request_id, "refused", "unknown plug"))
    result = script.episode.result()
    assert script.episode.done and not result.success
    assert "release force was refused by the twin: unknown plug" in result.errors[0]
    assert result.perturbations[0].status == "refused"


def _estop_running() -> Script:
    loaded = load(find("estop"))
    script = Script(Episode(loaded, mode="reactive", seed=0))
    assert script(Outcome(_h(0), "plug", 0, 1, False, request_id=script.said[0].request_id)) == []
    (request,) = _fresh_world(script, 0)
    script(
        Plan(_h(0), "p1", 0, [], [], request_id=request.request_id), PlanEvent(_h(500), "p1", 0, "accepted")
    )
    return script


def test_a_perturbation_that_never_fired_is_an_error():
    script = _estop_running()
    _finish(script, 1500)
    result = script.episode.result()
    assert not result.success
    assert result.errors == [
        "perturbation e-stop pressed never fired",
        "perturbation e-stop released never fired",
    ]


def test_the_estop_fires_on_sim_time_and_its_reaction_is_the_hold():
    script = _estop_running()
    assert script.observed(2490) == []
    (press,) = script.observed(2500)
    assert press.fault.pressed is True
    script(InjectionResult(_h(2510), press.request_id, "applied"))
    trigger = Trigger("estop", "estop()", policy="exec.halt")
    script(
        ReactionRequest(_h(2520), "rx1", "exec.halt", "p1", 0, triggers=[trigger]),
        ReactionEvent(_h(2520), "triggered", policy="exec.halt", monitors=["estop()"], since_ns=2520 * MS),
        ExpectedState(_h(2530), plan_id="p1", holding=True),
    )
    (release,) = script.observed(4000)
    assert release.fault.pressed is False
    result = script.episode.result()
    press_latency = result.latency[0]
    assert press_latency.policy == "exec.halt" and press_latency.reacted_by == "arms held"
    assert press_latency.detection_sim_s == 0.0, "no debounce: the first sample showing it triggers"
    assert press_latency.injection_sim_s == pytest.approx(0.01)
    assert press_latency.reaction_sim_s == pytest.approx(0.01)


def test_the_executors_acceptance_may_come_before_the_planners_plan():
    loaded = load(find("estop"))
    script = Script(Episode(loaded, mode="reactive", seed=0))
    script(Outcome(_h(0), "plug", 0, 1, False, request_id=script.said[0].request_id))
    (request,) = _fresh_world(script, 0)
    script(PlanEvent(_h(500), "p1", 0, "accepted", request_id=request.request_id))
    assert script.episode.phase == "running"
    script(Plan(_h(0), "p1", 0, [], [], request_id=request.request_id))
    (press,) = script.observed(2500)
    assert press.fault.pressed is True
