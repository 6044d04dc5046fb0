"""The campaign report: ``<out>/report.md`` and its PNGs, written from the records alone.

:func:`write_report` is what the command calls after the episodes (and what a
rerun with nothing left to run calls again: the same records give the same
report). :func:`markdown` is the text, a pure function of the summary.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cli.campaign import lines
from cli.campaign.figures import write_figures
from cli.campaign.store import Record, Settings
from cli.campaign.summary import LATENCIES, summarise
from common.messages.reactivity import POLICIES

__all__ = ["REPORT_FILE", "markdown", "write_report"]

REPORT_FILE = "report.md"


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.0f}"


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return [*out, ""]


def _rate(row: dict[str, Any]) -> str:
    if not row["n"]:
        return "-"
    lo, hi = row["ci95"]
    return f"{row['successes']}/{row['n']} = {row['rate']:.0%} [{lo:.0%}, {hi:.0%}]"


def _success(summary: dict[str, Any]) -> list[str]:
    modes, scenarios = summary["campaign"]["modes"], summary["campaign"]["scenarios"]
    rows = {(r["scenario"], r["mode"]): r for r in summary["success"]}
    return [
        "## Success rate (perturbed episodes; Wilson 95% interval)",
        "",
        *_table(["scenario", *modes], [[s, *(_rate(rows[(s, m)]) for m in modes)] for s in scenarios]),
        "![success](success.png)",
        "",
    ]


def _latency(summary: dict[str, Any]) -> list[str]:
    out = [
        "## Latency (ms; median / p95, over the perturbations that triggered an RT)",
        "",
        "Each perturbation is timed at the first trigger after its effect (the injection applied; for a "
        "release force, the plug leaving its socket). Detection: the monitor's own latency, from the first "
        "observed sample that violated its assumption (the start of its debounce run) to the trigger. "
        "Injection: from the effect to that trigger, which adds the time the deviation took to grow past the "
        "tolerance (a coaster sliding) or to come under a monitor (an offset in the hand before the grasp's "
        "tolerance applies). Reaction: from the trigger to the updated plan executing (an update applied, "
        "the next step event, or the arms held). In open_loop the executor acts on no reaction: a reaction "
        "latency there is the plan getting to its next step anyway.",
        "",
    ]
    for mode, figures in summary["latency"].items():
        if not figures["perturbations"]:
            continue
        rows = [["all", *_latency_cells(figures["all"])]]
        rows += [[s, *_latency_cells(f)] for s, f in figures["scenarios"].items()]
        out += [
            f"**{mode}**: {figures['detected']} of {figures['perturbations']} perturbations triggered an RT.",
            "",
            *_table(
                [
                    "scenario",
                    "n",
                    "detection sim",
                    "detection wall",
                    "injection sim",
                    "injection wall",
                    "reaction sim",
                    "reaction wall",
                ],
                rows,
            ),
        ]
    return [*out, "![latency](latency.png)", ""]


def _latency_cells(figures: dict[str, dict[str, Any]]) -> list[str]:
    cells = [str(figures["injection_sim_s"]["n"])]
    for name in LATENCIES:
        f = figures[name]
        cells.append(f"{_ms(f['median'])} / {_ms(f['p95'])}" if f["n"] else "-")
    return cells


def _policies(summary: dict[str, Any]) -> list[str]:
    modes = summary["campaign"]["modes"]
    seen = {p for by_mode in summary["policies"].values() for counts in by_mode.values() for p in counts}
    levels = [*POLICIES, *sorted(seen - set(POLICIES))]
    rows = []
    for scenario, by_mode in summary["policies"].items():
        for mode in modes:
            counts = by_mode[mode]
            rows.append([scenario, mode, *(counts.get(p, 0) for p in levels)])
    return [
        "## Reactions per policy level (requests, perturbed episodes)",
        "",
        *_table(["scenario", "mode", *levels], rows),
        "![policies](policies.png)",
        "",
    ]


def _completion(summary: dict[str, Any]) -> list[str]:
    rows = [
        [
            r["scenario"],
            r["mode"],
            r["plan_end_sim_s"]["n"],
            _s(r["plan_end_sim_s"]["median"]),
            _s(r["plan_end_sim_s"]["p95"]),
        ]
        for r in summary["completion"]
    ]
    return [
        "## Time to completion (sim s from the plan's acceptance to its end; episodes that succeeded)",
        "",
        *_table(["scenario", "mode", "n", "median", "p95"], rows),
        "![completion](completion.png)",
        "",
    ]


def _controls(summary: dict[str, Any]) -> list[str]:
    c = summary["controls"]
    rows = [
        [s, v["episodes"], v["successes"], v["false_triggers"], v["nominal_triggers"]]
        for s, v in c["scenarios"].items()
    ]
    out = [
        f"## False triggers in the no-perturbation controls ({c['mode']} mode)",
        "",
        "A control is the scenario with every perturbation removed (the twin's default sensor noise on), "
        "judged by the scene's own success criterion with the plan finished. A false trigger is any RT "
        "triggering there (a monitor's violation or an explicit RT's timeout) except the plan's own explicit "
        "monitor ending its step as planned: a step.complete request in a control that succeeded "
        "physically (the disconnect RT ending the pull as the plug comes out is nominal).",
        "",
        *_table(["scenario", "controls", "successes", "false triggers", "nominal"], rows),
    ]
    for f in c["false"]:
        out.append(f"- {f['key']}: triggered {f['triggered']}, policies {f['policies']}")
    return [*out, ""] if c["false"] else out


def _cpu(summary: dict[str, Any]) -> list[str]:
    cpu = summary["cpu"]
    rows = [
        [
            name,
            _s(v["per_episode_s"]["median"]),
            _s(v["per_episode_s"]["p95"]),
            _s(v["total_s"]),
            v["per_sim_s"],
        ]
        for name, v in cpu["services"].items()
    ]
    return [
        f"## CPU time per service ({cpu['episodes']} episodes, {cpu['sim_s']:.1f} sim s)",
        "",
        "User and system time of each supervised process (and the children it waited for) over each episode.",
        "",
        *_table(["service", "per episode median s", "p95 s", "total s", "per sim s"], rows),
        "![cpu](cpu.png)",
        "",
    ]


def _lines(summary: dict[str, Any]) -> list[str]:
    counted = summary["lines"]
    rows = [["actions", f, n] for f, n in counted["actions"]["files"].items()]
    rows += [["RTs", f, n] for f, n in counted["rts"]["files"].items()]
    shared = summary["shared_rts"]
    served = "; ".join(f"{rt}: {', '.join(s)}" for rt, s in shared.items()) or "none"
    return [
        "## Action definitions against Reaction Templates (non-blank, non-comment lines)",
        "",
        f"Action definitions: {counted['actions']['lines']} lines; RT files: {counted['rts']['lines']} lines "
        f"({counted['rt_per_action_line']} RT lines per action line).",
        "",
        *_table(["kind", "file", "lines"], rows),
        f"RTs that served more than one scenario (triggered there in reactive mode): {served}.",
        "",
        *_table(
            ["scenario", "RTs triggered (reactive)"],
            [[s, ", ".join(rts) or "none"] for s, rts in summary["rts_by_scenario"].items()],
        ),
    ]


def _targets(summary: dict[str, Any]) -> list[str]:
    rows = [[t["target"], f"**{t['status']}**", t["detail"]] for t in summary["targets"]]
    return ["## Targets", "", *_table(["target", "status", "numbers"], rows)]


def _errors(summary: dict[str, Any]) -> list[str]:
    if not summary["errors"]:
        return []
    out = ["## Episodes with errors (counted as failures)", ""]
    out += [f"- {e['key']}: {'; '.join(e['errors'])}" for e in summary["errors"]]
    return [*out, ""]


def markdown(summary: dict[str, Any]) -> str:
    c = summary["campaign"]
    head = [
        "# Robustness campaign",
        "",
        f"Scenarios {', '.join(c['scenarios'])}; modes {', '.join(c['modes'])}; perturbed episodes per "
        f"scenario and mode: {c['episodes']}; controls per scenario: {c['controls']}; seed {c['seed']}. "
        f"{c['done']} of {c['planned']} episodes done, {c['sim_s']:.0f} s of sim time in "
        f"{c['wall_s']:.0f} s of wall time (the episodes themselves, stacks coming up not counted).",
        "",
    ]
    sections = (_targets, _success, _latency, _policies, _completion, _controls, _cpu, _lines, _errors)
    return "\n".join(head + [line for section in sections for line in section(summary)])


def write_report(out: Path, records: Sequence[Record], settings: Settings) -> dict[str, Any]:
    """Write ``report.md`` and the figures into ``out``; the summary, with their paths under ``report``."""
    summary = summarise(records, settings, lines.count())
    figures = write_figures(summary, records, out)
    path = out / REPORT_FILE
    path.write_text(markdown(summary))
    summary["report"] = {"markdown": str(path.resolve()), "figures": [str(p.resolve()) for p in figures]}
    return summary
