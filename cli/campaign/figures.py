"""The campaign report's figures (matplotlib's Agg canvas, PNG), from the summary and the records.

* ``success.png``: success rate per scenario, a bar per mode, with its Wilson
  95% interval;
* ``latency.png``: detection (first violating sample -> trigger), injection
  (effect -> trigger) and reaction latency, sim and wall time, per scenario, in
  reactive mode (box plots, the points over them), with the 50 ms detection target;
* ``policies.png``: reaction requests per policy level and scenario, per mode
  that reacted;
* ``completion.png``: sim time to the plan's end per scenario and mode (episodes that succeeded);
* ``cpu.png``: CPU seconds per sim second of each service.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from cli.campaign.store import Record
from cli.campaign.summary import DETECTION_P95_S, LATENCIES, completion_times, latency_values

__all__ = ["write_figures"]

_METADATA = {"Software": None}
"""No matplotlib version in the file: the same results give the same bytes."""


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110, metadata=_METADATA)
    return path


def _modes_scenarios(summary: dict[str, Any]) -> tuple[list[str], list[str]]:
    return summary["campaign"]["modes"], summary["campaign"]["scenarios"]


def _success(summary: dict[str, Any], path: Path) -> Path:
    modes, scenarios = _modes_scenarios(summary)
    rows = {(r["scenario"], r["mode"]): r for r in summary["success"]}
    fig = Figure(figsize=(max(6.0, 1.4 * len(scenarios)), 4.0), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(modes))
    x = np.arange(len(scenarios))
    for i, mode in enumerate(modes):
        got = [rows[(s, mode)] for s in scenarios]
        rate = [r["rate"] or 0.0 for r in got]
        low = [r["rate"] - r["ci95"][0] if r["n"] else 0.0 for r in got]
        high = [r["ci95"][1] - r["rate"] if r["n"] else 0.0 for r in got]
        ax.bar(x + (i - (len(modes) - 1) / 2) * width, rate, width, yerr=[low, high], capsize=3, label=mode)
    ax.set_xticks(x, scenarios, rotation=20)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (Wilson 95% CI)")
    ax.legend(loc="lower right", fontsize="small")
    return _save(fig, path)


def _boxes(ax: Axes, groups: list[list[float]], labels: list[str], title: str) -> None:
    shown = [g if g else [np.nan] for g in groups]
    ax.boxplot(shown, tick_labels=labels, showfliers=False)
    for i, g in enumerate(groups, 1):
        ax.plot(np.full(len(g), i), g, "o", ms=3, alpha=0.6)
    ax.set_title(title, fontsize="medium")
    ax.tick_params(axis="x", rotation=20)


def _latency(records: Sequence[Record], scenarios: list[str], path: Path) -> Path:
    per = latency_values(records, "reactive")
    fig = Figure(figsize=(max(7.0, 1.5 * len(scenarios)), 9.0), layout="constrained")
    axes = fig.subplots(3, 2)
    for ax, name in zip(axes.flat, LATENCIES, strict=True):
        groups = [[v * 1e3 for v in per.get(s, {}).get(name, [])] for s in scenarios]
        what, clock = name.removesuffix("_s").split("_")
        _boxes(ax, groups, scenarios, f"{what} latency, {clock} time (ms)")
        ax.set_yscale("symlog", linthresh=1.0)  # a symb.replan takes seconds, a halt milliseconds
        if name == "detection_sim_s":
            ax.axhline(DETECTION_P95_S * 1e3, color="red", lw=0.8, ls="--", label="p95 target")
            ax.legend(fontsize="small")
    fig.suptitle(
        "reactive mode: first violating sample -> trigger (detection), effect -> trigger (injection), "
        "trigger -> plan updated (reaction)"
    )
    return _save(fig, path)


def _policies(summary: dict[str, Any], path: Path) -> Path:
    modes, scenarios = _modes_scenarios(summary)
    counts = summary["policies"]
    reacting = [m for m in modes if any(sum(counts[s][m].values()) for s in scenarios)] or modes[:1]
    levels = list(dict.fromkeys(p for s in scenarios for m in modes for p in counts[s][m]))
    fig = Figure(figsize=(max(7.0, 1.4 * len(scenarios) + 2), 3.2 * len(reacting)), layout="constrained")
    for ax, mode in zip(np.atleast_1d(fig.subplots(len(reacting), 1)), reacting, strict=True):
        bottom = np.zeros(len(scenarios))
        for i, level in enumerate(levels):  # a level keeps its colour in every panel
            n = np.array([counts[s][mode].get(level, 0) for s in scenarios], dtype=float)
            ax.bar(scenarios, n, bottom=bottom, label=level, color=f"C{i % 10}")
            bottom += n
        ax.set_title(f"reaction requests per policy level ({mode})", fontsize="medium")
        ax.tick_params(axis="x", rotation=20)
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(fig, path)


def _completion(records: Sequence[Record], summary: dict[str, Any], path: Path) -> Path:
    modes, scenarios = _modes_scenarios(summary)
    fig = Figure(figsize=(max(7.0, 1.6 * len(scenarios)), 4.0), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(modes))
    x = np.arange(len(scenarios))
    for i, mode in enumerate(modes):
        groups = [completion_times(records, s, mode) or [np.nan] for s in scenarios]
        at = x + (i - (len(modes) - 1) / 2) * width
        colour = f"C{i}"
        ax.boxplot(
            groups,
            positions=at,
            widths=width * 0.8,
            showfliers=False,
            manage_ticks=False,
            boxprops={"color": colour},
            medianprops={"color": colour},
            whiskerprops={"color": colour},
            capprops={"color": colour},
        )
        for pos, g in zip(at, groups, strict=True):
            ax.plot(np.full(len(g), pos), g, "o", ms=3, color=colour, label=mode if pos == at[0] else None)
    ax.set_xticks(x, scenarios, rotation=20)
    ax.set_ylabel("sim s")
    ax.set_title("plan's acceptance to its end, episodes that succeeded", fontsize="medium")
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(fig, path)


def _cpu(summary: dict[str, Any], path: Path) -> Path:
    services = summary["cpu"]["services"]
    fig = Figure(figsize=(6.0, 3.5), layout="constrained")
    ax = fig.add_subplot()
    names = list(services)
    ax.bar(names, [services[n]["per_sim_s"] or 0.0 for n in names])
    ax.set_ylabel("CPU s per sim s")
    ax.set_title("CPU time of each service", fontsize="medium")
    ax.tick_params(axis="x", rotation=20)
    return _save(fig, path)


def write_figures(summary: dict[str, Any], records: Sequence[Record], out: Path) -> list[Path]:
    """Write the figures into ``out``; their paths."""
    ordered = sorted(records, key=lambda r: r.key)
    scenarios = summary["campaign"]["scenarios"]
    return [
        _success(summary, out / "success.png"),
        _latency(ordered, scenarios, out / "latency.png"),
        _policies(summary, out / "policies.png"),
        _completion(ordered, summary, out / "completion.png"),
        _cpu(summary, out / "cpu.png"),
    ]
