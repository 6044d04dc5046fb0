"""The campaign report from results constructed here: rates, intervals, false triggers, targets, files.

The report is a pure function of the results, so these inputs are RunResults
as episodes give them (a perturbed pour, a plug control) with the outcome each
test needs.
"""

from __future__ import annotations

import msgspec
import pytest

from cli.campaign.plan import EpisodeKey
from cli.campaign.report import write_report
from cli.campaign.stats import describe, wilson
from cli.campaign.store import Record, ScenarioRef, Settings
from cli.campaign.summary import control_triggers, summarise
from cli.scenario import MODES, RunResult
from cli.scenario.result import Latency, PlanEnd, Reaction, Reactions

SETTINGS = Settings(
    scenarios=[ScenarioRef("pour", "/x/pour.yaml", "1"), ScenarioRef("plug", "/x/plug.yaml", "2")],
    modes=list(MODES),
    episodes=4,
    controls=2,
    seed=0,
)
LINES = {"actions": {"lines": 100, "files": {"a.pddl": 100}}, "rts": {"lines": 20, "files": {"r.yaml": 20}}}


def _result(
    scenario: str,
    mode: str,
    success: bool,
    *,
    triggered: dict[str, int] | None = None,
    requests: list[Reaction] = (),
    latency: list[Latency] = (),
    plan_s: float = 8.0,
) -> RunResult:
    policies: dict[str, int] = {}
    for r in requests:
        policies[r.policy] = policies.get(r.policy, 0) + 1
    return RunResult(
        scenario=scenario,
        file=f"/x/{scenario}.yaml",
        mode=mode,
        seed=0,
        success=success,
        outcome={"success": float(success)},
        criteria=[],
        plan=PlanEnd("finished", sim_s=plan_s),
        reactions=Reactions(triggered=triggered or {}, policies=policies, requests=list(requests)),
        latency=list(latency),
        perturbations=[],
        expected={},
        errors=[],
        sim_s=plan_s + 0.5,
        wall_s=6.0,
    )


def _request(policy: str, rt: str) -> Reaction:
    return Reaction(request_id=f"rx-{policy}", policy=policy, rts=[rt], step_id="a1.pull", sim_s=2.0)


def _pour(mode: str, index: int, success: bool, detection_s: float = 0.03) -> Record:
    reacting = mode != "open_loop"
    result = _result(
        "pour",
        mode,
        success,
        triggered={"in_hand": 1} if reacting else {},
        requests=[_request("geom.adapt", "in_hand")] if reacting else [],
        latency=[
            Latency(
                "container offset in the hand",
                rt="in_hand" if reacting else "",
                policy="geom.adapt",
                detection_sim_s=detection_s if reacting else None,
                detection_wall_s=0.02 if reacting else None,
                injection_sim_s=detection_s + 0.3 if reacting else None,
                injection_wall_s=0.1 if reacting else None,
                reaction_sim_s=0.16 if reacting else None,
                reaction_wall_s=0.2 if reacting else None,
            )
        ],
        plan_s=8.0 + index,
    )
    key = EpisodeKey("pour", mode, "perturbed", index)
    return Record(key=key, seed=index, draws={}, result=result, cpu_s={"twin": 1.0, "planner": 0.5})


def _plug_control(index: int, success: bool, triggered: dict[str, int], requests: list[Reaction]) -> Record:
    result = _result("plug", "reactive", success, triggered=triggered, requests=requests)
    return Record(key=EpisodeKey("plug", "reactive", "control", index), seed=index, draws={}, result=result)


def _campaign(detection_s: float = 0.03) -> list[Record]:
    """pour: open_loop 0/4, between_steps 2/4, reactive 4/4; two plug controls."""
    records = [_pour("open_loop", i, False) for i in range(4)]
    records += [_pour("between_steps", i, i < 2, detection_s) for i in range(4)]
    records += [_pour("reactive", i, True, detection_s) for i in range(4)]
    nominal = [_request("step.complete", "disconnect")]
    records += [_plug_control(0, True, {"disconnect": 1}, nominal)]
    records += [_plug_control(1, True, {"disconnect": 1}, nominal)]
    return records[::-1]  # the order workers finished in does not matter


def test_wilson_interval_matches_the_known_value_and_stays_inside_0_1():
    low, high = wilson(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-4) and high == pytest.approx(0.9433, abs=1e-4)
    assert wilson(0, 5)[0] == 0.0 and wilson(5, 5)[1] == 1.0
    assert wilson(0, 0) is None
    with pytest.raises(ValueError, match="6 successes out of 5"):
        wilson(6, 5)


def test_describe_gives_median_and_p95():
    figures = describe([float(v) for v in range(1, 101)])
    assert (figures["n"], figures["median"], figures["p95"]) == (100, 50.5, pytest.approx(95.05))
    assert describe([])["median"] is None


def test_success_rates_per_scenario_and_mode_carry_their_wilson_interval():
    rows = {(r["scenario"], r["mode"]): r for r in summarise(_campaign(), SETTINGS, LINES)["success"]}
    assert [rows[("pour", m)]["successes"] for m in MODES] == [0, 2, 4]
    assert rows[("pour", "between_steps")]["rate"] == 0.5
    assert rows[("pour", "between_steps")]["ci95"] == [pytest.approx(v, abs=1e-6) for v in wilson(2, 4)]
    assert rows[("plug", "reactive")] == {
        "scenario": "plug",
        "mode": "reactive",
        "n": 0,
        "successes": 0,
        "rate": None,
        "ci95": None,
    }, "controls are not counted among the perturbed episodes"


def test_a_step_complete_in_a_control_that_succeeded_is_nominal_every_other_trigger_is_false():
    ending = [_request("step.complete", "disconnect")]
    assert control_triggers(_plug_control(0, True, {"disconnect": 1}, ending).result) == (0, 1)
    assert control_triggers(_plug_control(0, False, {"disconnect": 1}, ending).result) == (1, 0), (
        "the pull ended before the plug came out"
    )
    noise = _plug_control(
        0, True, {"disconnect": 1, "in_hand": 2}, [*ending, _request("geom.adapt", "in_hand")]
    )
    assert control_triggers(noise.result) == (2, 1)
    records = [*_campaign(), msgspec.structs.replace(noise, key=EpisodeKey("plug", "reactive", "control", 2))]
    controls = summarise(records, SETTINGS, LINES)["controls"]
    assert (controls["episodes"], controls["false_triggers"], controls["nominal_triggers"]) == (3, 2, 3)
    assert controls["false"] == [
        {
            "key": "plug/reactive/control/2",
            "triggered": {"disconnect": 1, "in_hand": 2},
            "policies": {"step.complete": 1, "geom.adapt": 1},
        }
    ]


def test_the_targets_pass_or_fail_on_the_numbers():
    targets = {t["target"].split()[0]: t for t in summarise(_campaign(), SETTINGS, LINES)["targets"]}
    assert targets["reactive"]["status"] == "PASS" and "pour: open_loop 0/4" in targets["reactive"]["detail"]
    assert targets["between_steps"]["status"] == "PASS"
    assert (
        targets["zero"]["status"] == "PASS"
        and targets["zero"]["detail"] == "0 false, 2 nominal in 2 controls"
    )
    assert targets["detection"]["status"] == "PASS", "the monitors' own latency, not effect -> trigger"
    assert "injection -> trigger p95 330 ms" in targets["detection"]["detail"]
    slow = {t["target"].split()[0]: t for t in summarise(_campaign(0.2), SETTINGS, LINES)["targets"]}
    assert slow["detection"]["status"] == "FAIL" and slow["detection"]["detail"].startswith("p95 200 ms")
    bare = summarise([], SETTINGS, LINES)["targets"]
    assert {t["status"] for t in bare} == {"not applicable"}


def test_latencies_policies_completion_and_cpu_are_summed_from_the_episodes():
    summary = summarise(_campaign(), SETTINGS, LINES)
    reactive = summary["latency"]["reactive"]
    assert (reactive["perturbations"], reactive["detected"]) == (4, 4)
    assert reactive["all"]["reaction_sim_s"]["median"] == 0.16
    assert reactive["all"]["detection_sim_s"]["median"] == 0.03
    assert reactive["all"]["injection_sim_s"]["median"] == pytest.approx(0.33)
    assert summary["latency"]["open_loop"]["detected"] == 0
    assert summary["policies"]["pour"]["reactive"]["geom.adapt"] == 4
    assert summary["policies"]["pour"]["open_loop"]["geom.adapt"] == 0
    completion = {(r["scenario"], r["mode"]): r["plan_end_sim_s"] for r in summary["completion"]}
    assert completion[("pour", "reactive")]["median"] == 9.5
    twin = summary["cpu"]["services"]["twin"]
    assert twin["total_s"] == 12.0 and twin["per_sim_s"] == pytest.approx(
        12.0 / sum(8.5 + i for i in range(4)) / 3
    )
    assert summary["rts_by_scenario"] == {"pour": ["in_hand"], "plug": []} and summary["shared_rts"] == {}


def test_the_report_is_markdown_with_png_figures_and_the_same_for_the_same_results(tmp_path):
    summary = write_report(tmp_path, _campaign(), SETTINGS)
    text = (tmp_path / "report.md").read_text()
    for heading in (
        "## Targets",
        "## Success rate",
        "## Latency",
        "## Reactions per policy level",
        "## CPU time",
    ):
        assert heading in text
    assert "| pour | 0/4 = 0% [0%, 49%] | 2/4 = 50% [15%, 85%] | 4/4 = 100% [51%, 100%] |" in text
    assert len(summary["report"]["figures"]) == 5
    for path in summary["report"]["figures"]:
        with open(path, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert summary["lines"]["actions"]["lines"] > summary["lines"]["rts"]["lines"] > 0, (
        "counted in the repository"
    )
    again = write_report(tmp_path, list(reversed(_campaign())), SETTINGS)
    assert again == summary and (tmp_path / "report.md").read_text() == text
