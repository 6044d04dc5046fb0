"""A campaign's results as one summary: a pure function of the records (and the line counts).

Rates count the perturbed episodes of a scenario in a mode; latencies come from
the perturbations that triggered an RT (``rt`` set), times to completion from
the episodes that succeeded. Records are taken in key order, so the summary does not
depend on the order the workers finished in.

A **false trigger** is an RT triggering (its monitor saw a violation, or an
explicit RT's timeout ran out) in a control episode, where nothing was done to
the world, except the plan's own explicit monitor ending its step as planned: a
``step.complete`` request in a control that succeeded physically (e.g. the
disconnect RT ending the pull when the plug comes out). A ``step.complete`` in a
control that failed (the pull ended before the plug came free) is false.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from cli.campaign.plan import CONTROL_MODE, size
from cli.campaign.stats import describe, wilson
from cli.campaign.store import Record, Settings
from cli.scenario import RunResult
from common.messages.reactivity import POLICIES

__all__ = [
    "DETECTION_P95_S",
    "LATENCIES",
    "OPEN_LOOP_MAX",
    "REACTIVE_MIN",
    "completion_times",
    "control_triggers",
    "latency_values",
    "summarise",
]

REACTIVE_MIN = 0.95
OPEN_LOOP_MAX = 0.40
DETECTION_P95_S = 0.050
LATENCIES = (
    "detection_sim_s",
    "detection_wall_s",
    "injection_sim_s",
    "injection_wall_s",
    "reaction_sim_s",
    "reaction_wall_s",
)
"""Each perturbation's latencies (:class:`cli.scenario.result.Latency`): the target is the monitors' own
(detection, from the first violating sample); injection -> trigger is shown beside it."""
_STEP_COMPLETE = "step.complete"


def _perturbed(records: Sequence[Record], scenario: str, mode: str) -> list[Record]:
    return [
        r for r in records if r.key.kind == "perturbed" and (r.key.scenario, r.key.mode) == (scenario, mode)
    ]


def control_triggers(result: RunResult) -> tuple[int, int]:
    """(false, nominal) triggers of a control episode; see the module docstring."""
    triggers = sum(result.reactions.triggered.values())
    ending = sum(1 for r in result.reactions.requests if r.policy == _STEP_COMPLETE)
    nominal = min(triggers, ending) if result.success else 0
    return triggers - nominal, nominal


def _rate(records: list[Record]) -> dict[str, Any]:
    n, k = len(records), sum(r.result.success for r in records)
    interval = wilson(k, n)
    return {
        "n": n,
        "successes": k,
        "rate": round(k / n, 6) if n else None,
        "ci95": [round(v, 6) for v in interval] if interval else None,
    }


def _success(records: Sequence[Record], settings: Settings) -> list[dict[str, Any]]:
    return [
        {"scenario": s.name, "mode": mode, **_rate(_perturbed(records, s.name, mode))}
        for s in settings.scenarios
        for mode in settings.modes
    ]


def latency_values(records: Sequence[Record], mode: str) -> dict[str, dict[str, list[float]]]:
    """Per scenario, each latency of the perturbations that triggered an RT in ``mode``."""
    out: dict[str, dict[str, list[float]]] = {}
    for r in records:
        if r.key.kind != "perturbed" or r.key.mode != mode:
            continue
        values = out.setdefault(r.key.scenario, {name: [] for name in LATENCIES})
        for lat in (lat for lat in r.result.latency if lat.rt):
            for name in LATENCIES:
                if getattr(lat, name) is not None:
                    values[name].append(getattr(lat, name))
    return out


def _latency(records: Sequence[Record], settings: Settings) -> dict[str, Any]:
    out = {}
    for mode in settings.modes:
        per = latency_values(records, mode)
        lats = [
            lat
            for r in records
            if r.key.kind == "perturbed" and r.key.mode == mode
            for lat in r.result.latency
        ]
        every = {name: [v for scenario in per.values() for v in scenario[name]] for name in LATENCIES}
        out[mode] = {
            "perturbations": len(lats),
            "detected": sum(bool(lat.rt) for lat in lats),
            "all": {name: describe(values) for name, values in every.items()},
            "scenarios": {
                s: {name: describe(values) for name, values in per[s].items()}
                for s in (ref.name for ref in settings.scenarios)
                if s in per
            },
        }
    return out


def _policies(records: Sequence[Record], settings: Settings) -> dict[str, dict[str, dict[str, int]]]:
    """Reaction requests per policy level, per scenario and mode (perturbed episodes)."""
    out: dict[str, dict[str, dict[str, int]]] = {}
    for s in settings.scenarios:
        for mode in settings.modes:
            counts: Counter[str] = Counter()
            for r in _perturbed(records, s.name, mode):
                counts.update(r.result.reactions.policies)
            levels = {p: counts.get(p, 0) for p in POLICIES}
            levels.update({p: n for p, n in sorted(counts.items()) if p not in levels})
            out.setdefault(s.name, {})[mode] = levels
    return out


def completion_times(records: Sequence[Record], scenario: str, mode: str) -> list[float]:
    """Sim seconds from the plan's acceptance to its end, of the perturbed episodes that succeeded
    (their plan ended as the scenario wants: finished, or aborted for a stuck plug)."""
    return [
        r.result.plan.sim_s
        for r in _perturbed(records, scenario, mode)
        if r.result.success and r.result.plan.sim_s is not None
    ]


def _completion(records: Sequence[Record], settings: Settings) -> list[dict[str, Any]]:
    return [
        {
            "scenario": s.name,
            "mode": mode,
            "plan_end_sim_s": describe(completion_times(records, s.name, mode)),
        }
        for s in settings.scenarios
        for mode in settings.modes
    ]


def _controls(records: Sequence[Record], settings: Settings) -> dict[str, Any]:
    controls = [r for r in records if r.key.kind == "control"]
    by_scenario = {}
    for s in settings.scenarios:
        mine = [r for r in controls if r.key.scenario == s.name]
        counted = [control_triggers(r.result) for r in mine]
        by_scenario[s.name] = {
            "episodes": len(mine),
            "successes": sum(r.result.success for r in mine),
            "false_triggers": sum(f for f, _ in counted),
            "nominal_triggers": sum(n for _, n in counted),
        }
    false = [
        {
            "key": str(r.key),
            "triggered": r.result.reactions.triggered,
            "policies": r.result.reactions.policies,
        }
        for r in controls
        if control_triggers(r.result)[0]
    ]
    return {
        "mode": CONTROL_MODE,
        "episodes": len(controls),
        "false_triggers": sum(v["false_triggers"] for v in by_scenario.values()),
        "nominal_triggers": sum(v["nominal_triggers"] for v in by_scenario.values()),
        "scenarios": by_scenario,
        "false": false,
    }


def _cpu(records: Sequence[Record]) -> dict[str, Any]:
    measured = [r for r in records if r.cpu_s]
    sim_s = sum(r.result.sim_s for r in measured)
    services = sorted({name for r in measured for name in r.cpu_s})
    out = {}
    for name in services:
        values = [r.cpu_s.get(name, 0.0) for r in measured]
        out[name] = {
            "per_episode_s": describe(values),
            "total_s": round(sum(values), 3),
            "per_sim_s": round(sum(values) / sim_s, 4) if sim_s > 0 else None,
        }
    return {"episodes": len(measured), "sim_s": round(sim_s, 3), "services": out}


def _rts_by_scenario(records: Sequence[Record], settings: Settings) -> dict[str, list[str]]:
    """The RTs that served each scenario: triggered in its perturbed episodes in reactive mode, where
    the executor acts on what they ask for."""
    return {
        s.name: sorted(
            {rt for r in _perturbed(records, s.name, "reactive") for rt in r.result.reactions.triggered}
        )
        for s in settings.scenarios
    }


def _shared(by_scenario: dict[str, list[str]]) -> dict[str, list[str]]:
    served: dict[str, list[str]] = {}
    for scenario, rts in by_scenario.items():
        for rt in rts:
            served.setdefault(rt, []).append(scenario)
    return {rt: scenarios for rt, scenarios in sorted(served.items()) if len(scenarios) > 1}


def _pct(row: dict[str, Any]) -> str:
    if not row["n"]:
        return "no episodes"
    lo, hi = row["ci95"]
    return f"{row['successes']}/{row['n']} ({row['rate']:.0%}, 95% CI {lo:.0%}-{hi:.0%})"


def _targets(summary: dict[str, Any]) -> list[dict[str, str]]:
    rates = {(row["scenario"], row["mode"]): row for row in summary["success"]}
    scenarios = list(dict.fromkeys(name for name, _ in rates))
    hard = [
        s
        for s in scenarios
        if rates.get((s, "open_loop"), {}).get("n")
        and rates[(s, "open_loop")]["rate"] <= OPEN_LOOP_MAX
        and rates.get((s, "reactive"), {}).get("n")
    ]
    return [
        _reactive_target(hard, rates),
        _between_target(hard, rates),
        _false_target(summary["controls"]),
        _detection_target(summary["latency"].get("reactive")),
    ]


def _reactive_target(hard: list[str], rates: dict) -> dict[str, str]:
    target = (
        f"reactive >= {REACTIVE_MIN:.0%} success on every scenario where open_loop <= {OPEN_LOOP_MAX:.0%}"
    )
    if not hard:
        return {
            "target": target,
            "status": "not applicable",
            "detail": f"no scenario has open_loop <= {OPEN_LOOP_MAX:.0%} (and a reactive run)",
        }
    ok = all(rates[(s, "reactive")]["rate"] >= REACTIVE_MIN for s in hard)
    detail = "; ".join(
        f"{s}: open_loop {_pct(rates[(s, 'open_loop')])}, reactive {_pct(rates[(s, 'reactive')])}"
        for s in hard
    )
    return {"target": target, "status": "PASS" if ok else "FAIL", "detail": detail}


def _between_target(hard: list[str], rates: dict) -> dict[str, str]:
    target = "between_steps lies between open_loop and reactive on those scenarios"
    shown = [s for s in hard if rates.get((s, "between_steps"), {}).get("n")]
    if not shown:
        return {
            "target": target,
            "status": "not applicable",
            "detail": "no between_steps run on such a scenario",
        }
    ok = all(
        rates[(s, "open_loop")]["rate"]
        <= rates[(s, "between_steps")]["rate"]
        <= rates[(s, "reactive")]["rate"]
        for s in shown
    )
    detail = "; ".join(f"{s}: between_steps {_pct(rates[(s, 'between_steps')])}" for s in shown)
    return {"target": target, "status": "PASS" if ok else "FAIL", "detail": detail}


def _false_target(controls: dict[str, Any]) -> dict[str, str]:
    target = "zero false triggers in the no-perturbation controls"
    if not controls["episodes"]:
        return {"target": target, "status": "not applicable", "detail": "no control episode ran"}
    detail = (
        f"{controls['false_triggers']} false, {controls['nominal_triggers']} nominal "
        f"in {controls['episodes']} controls"
    )
    return {
        "target": target,
        "status": "PASS" if controls["false_triggers"] == 0 else "FAIL",
        "detail": detail,
    }


def _detection_target(reactive: dict[str, Any] | None) -> dict[str, str]:
    target = f"detection latency p95 <= {DETECTION_P95_S * 1e3:.0f} ms sim time (reactive)"
    figures = reactive["all"]["detection_sim_s"] if reactive else {"n": 0}
    if not figures["n"] or reactive is None:
        return {
            "target": target,
            "status": "not applicable",
            "detail": "no perturbation triggered an RT in reactive mode",
        }
    ok = figures["p95"] <= DETECTION_P95_S
    p95, median = figures["p95"] * 1e3, figures["median"] * 1e3
    detail = (
        f"p95 {p95:.0f} ms, median {median:.0f} ms over {figures['n']} detections "
        "(first violating sample -> trigger)"
    )
    injection = reactive["all"]["injection_sim_s"]
    if injection["n"]:
        detail += (
            f"; injection -> trigger p95 {injection['p95'] * 1e3:.0f} ms, "
            f"median {injection['median'] * 1e3:.0f} ms (the deviation growing past the tolerance included)"
        )
    return {"target": target, "status": "PASS" if ok else "FAIL", "detail": detail}


def _size(s: Settings) -> int:
    return size(len(s.scenarios), s.modes, episodes=s.episodes, controls=s.controls)


def summarise(records: Sequence[Record], settings: Settings, lines: dict[str, Any]) -> dict[str, Any]:
    """The campaign's figures (see the module docstring); ``lines`` is :func:`cli.campaign.lines.count`."""
    records = sorted(records, key=lambda r: r.key)
    errored = [{"key": str(r.key), "errors": r.result.errors} for r in records if r.result.errors]
    by_scenario = _rts_by_scenario(records, settings)
    summary: dict[str, Any] = {
        "campaign": {
            "scenarios": [s.name for s in settings.scenarios],
            "modes": list(settings.modes),
            "episodes": settings.episodes,
            "controls": settings.controls,
            "seed": settings.seed,
            "planned": _size(settings),
            "done": len(records),
            "sim_s": round(sum(r.result.sim_s for r in records), 3),
            "wall_s": round(sum(r.result.wall_s for r in records), 3),
        },
        "success": _success(records, settings),
        "latency": _latency(records, settings),
        "policies": _policies(records, settings),
        "completion": _completion(records, settings),
        "controls": _controls(records, settings),
        "cpu": _cpu(records),
        "lines": lines,
        "rts_by_scenario": by_scenario,
        "shared_rts": _shared(by_scenario),
        "errors": errored,
    }
    summary["targets"] = _targets(summary)
    return summary
