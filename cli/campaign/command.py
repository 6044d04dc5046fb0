"""``rtamp campaign``: seeded episodes of the scenarios in every mode, resumable, and their report.

The episodes (:mod:`cli.campaign.plan`) run on stacks of the campaign's own
(:mod:`cli.campaign.workers`), each result appended to ``<out>/results.jsonl``
as it comes (:mod:`cli.campaign.store`), so a rerun with the same options runs
only what is missing; then the report is written from every result
(:mod:`cli.campaign.report`). Exit status: 0 the campaign is complete, 2 an
option or a scenario file is refused (or ``--out`` holds another campaign), 3 the
campaign stopped early: a stack did not come up, or Ctrl-C (what finished is kept;
a rerun continues).

The episodes, stacks and report (scenario loading, the twin's scenes, matplotlib) are imported by the
functions that run the campaign, not here: ``rtamp`` imports this module for every command, ``--help``
included, and needs only the options.
"""

from __future__ import annotations

import hashlib
import json
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import Progress

from cli.console import NO_STACK, Table, out, print_error, print_warning, progress, refuse
from cli.options import Robot, writable_dir
from common.errors import ConfigError

if TYPE_CHECKING:
    from cli.campaign.plan import Episode
    from cli.campaign.store import Record, Settings, Store
    from cli.scenario import Loaded

__all__ = ["DEFAULT_EPISODES", "campaign", "register"]

DEFAULT_EPISODES = 2
DEFAULT_ROOT = Path("runs/campaign")


def _names(values: list[str]) -> list[str]:
    """Repeated options and comma-separated lists alike."""
    return [name.strip() for value in values for name in value.split(",") if name.strip()]


def _scenarios(names: list[str]) -> list[Loaded]:
    from cli.scenario import find, load, shipped

    chosen = names or [p.stem for p in shipped()]
    try:
        loaded = [load(find(name)) for name in chosen]
    except ConfigError as error:  # ScenarioError included
        raise refuse(str(error)) from None
    seen: dict[str, Path] = {}
    for item in loaded:
        if item.scenario.name in seen:
            raise refuse(
                f"two scenarios are named {item.scenario.name!r} ({seen[item.scenario.name]}, {item.path}); "
                "a campaign keeps results by name"
            )
        seen[item.scenario.name] = item.path
    return loaded


def _modes(values: list[str]) -> list[str]:
    from cli.scenario import MODES

    modes = _names(values) or list(MODES)
    for mode in modes:
        if mode not in MODES:
            raise refuse(f"--modes: {mode!r} is not a mode; modes: {', '.join(MODES)}")
    return list(dict.fromkeys(modes))


def default_out(settings: Settings) -> Path:
    """``runs/campaign/<scenarios>-<modes>-e<N>-c<M>-seed<S>``: the same options find their results."""
    from cli.scenario import MODES, shipped

    names = [s.name for s in settings.scenarios]
    scenarios = "all" if names == [p.stem for p in shipped()] else "+".join(names)
    if len(scenarios) > 60:
        scenarios = f"{len(names)}scenarios-{hashlib.sha1(scenarios.encode()).hexdigest()[:8]}"
    modes = "all" if settings.modes == list(MODES) else "+".join(settings.modes)
    return DEFAULT_ROOT / f"{scenarios}-{modes}-e{settings.episodes}-c{settings.controls}-seed{settings.seed}"


def _progress() -> Progress:
    """On the stderr of now: while a worker brings its stack up, ``sys.stderr`` is a capture of it."""
    console = Console(file=sys.stderr, soft_wrap=True, highlight=False)
    return progress("{task.fields[ok]} succeeded", console=console, redirect=False)


def _line(record: Record) -> str:
    """One finished episode, as the progress log shows it."""
    r = record.result
    mark = "[green]ok[/green]    " if r.success else "[red]failed[/red]"
    first_error = f"; {r.errors[0]}" if r.errors else ""
    why = "" if r.success else f" [dim]plan {escape(r.plan.end or '-')}{escape(first_error)}[/dim]"
    return f"{mark} {escape(str(record.key))}  {r.sim_s:.1f} s sim, {r.wall_s:.1f} s wall{why}"


def _run(
    store: Store, pending: list[Episode], total: int, workers: int, robot: str, timeout: float
) -> list[str]:
    from cli.campaign.workers import run_all

    lock = threading.Lock()
    with _progress() as bar:
        ok = sum(r.result.success for r in store.records)
        task = bar.add_task("campaign", total=total, completed=len(store.records), ok=ok)

        def keep(record: Record) -> None:
            nonlocal ok
            with lock:
                store.append(record)
                ok += record.result.success
                bar.update(task, advance=1, ok=ok, description=str(record.key))
                bar.console.print(_line(record))

        return run_all(
            pending, out=store.out, workers=workers, robot=robot, timeout_s=timeout, on_record=keep
        )


def _show(summary: dict[str, Any]) -> None:
    modes = summary["campaign"]["modes"]
    rows = {(r["scenario"], r["mode"]): r for r in summary["success"]}
    table = Table("scenario", *modes, title="success (perturbed episodes)", title_justify="left")
    for s in summary["campaign"]["scenarios"]:
        cells = []
        for m in modes:
            r = rows[(s, m)]
            cells.append(f"{r['successes']}/{r['n']}" if r["n"] else "-")
        table.add_row(s, *cells)
    out.print(table)
    targets = Table("target", "status", "numbers", title="targets", title_justify="left")
    for t in summary["targets"]:
        colour = {"PASS": "green", "FAIL": "red"}.get(t["status"], "dim")
        targets.add_row(t["target"], f"[{colour}]{t['status']}[/{colour}]", t["detail"])
    out.print(targets)
    out.print(f"report: {summary['report']['markdown']}")


def campaign(
    scenarios: Annotated[
        list[str],
        typer.Option(
            "--scenarios",
            help="scenario names or files, comma-separated or repeated [default: every shipped one]",
        ),
    ] = [],  # noqa: B006 - typer reads the default, it is never mutated
    episodes: Annotated[
        int, typer.Option(min=1, help="perturbed episodes per scenario and mode")
    ] = DEFAULT_EPISODES,
    controls: Annotated[
        int, typer.Option(min=0, help="no-perturbation controls per scenario (reactive mode)")
    ] = 1,
    modes: Annotated[
        list[str],
        typer.Option("--modes", help="open_loop, between_steps, reactive, comma-separated [default: all]"),
    ] = [],  # noqa: B006
    workers: Annotated[int, typer.Option(min=1, max=16, help="stacks running episodes at once")] = 1,
    seed: Annotated[
        int, typer.Option(min=0, help="the campaign's seed (draws and twin seeds follow from it)")
    ] = 0,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out", callback=writable_dir, help="results and report [default: runs/campaign/<options>]"
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
    timeout: Annotated[float, typer.Option(min=1.0, help="wall seconds one episode may take")] = 300.0,
    robot: Robot = "sim",
) -> None:
    """Run seeded, randomised episodes of the scenarios in every mode and write the robustness report."""
    from cli.campaign.plan import plan
    from cli.campaign.report import write_report
    from cli.campaign.store import Settings, Store, scenario_ref

    chosen_modes = _modes(modes)
    loaded = _scenarios(_names(scenarios))
    settings = Settings(
        scenarios=[scenario_ref(item) for item in loaded],
        modes=chosen_modes,
        episodes=episodes,
        controls=controls,
        seed=seed,
    )
    try:
        store = Store(out_dir or default_out(settings), settings)
    except ConfigError as error:
        raise refuse(str(error)) from None
    with store:
        for warning in store.warnings:
            print_warning(warning)
        planned = plan(loaded, settings.modes, episodes=episodes, controls=controls, seed=seed)
        done = store.done
        pending = [e for e in planned if e.key not in done]
        failures = _run(store, pending, len(planned), workers, robot, timeout) if pending else []
        summary = write_report(store.out, store.records, settings)
    if as_json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        _show(summary)
    for failure in failures:
        print_error(str(failure))
    if failures:
        raise typer.Exit(NO_STACK)


def register(app: typer.Typer) -> None:
    """Add ``campaign`` to ``app``."""
    app.command()(campaign)
