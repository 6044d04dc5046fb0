"""``rtamp bench``: benchmarks that print each figure beside a baseline from the same run."""

from __future__ import annotations

import sys
from typing import Annotated

import msgspec
import typer

from cli.console import Table, out

__all__ = ["register"]

bench_app = typer.Typer(
    help="Benchmarks (ratios against baselines measured in the same run).", no_args_is_help=True
)


@bench_app.command("bus")
def bus(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    rounds: Annotated[int, typer.Option(min=1, help="latency round trips")] = 2000,
    flood: Annotated[int, typer.Option(min=1, help="messages for the throughput test")] = 50000,
    recorded: Annotated[int, typer.Option(min=1, help="messages for the recorder test")] = 40000,
) -> None:
    """Typed bus vs raw zenoh: latency, throughput, recorder rate, codec cost."""
    from benchmarks.bus import run

    _show(run(rounds=rounds, flood=flood, recorded=recorded), as_json, "rtamp bench bus")


@bench_app.command("twin")
def twin(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    sim_s: Annotated[float, typer.Option(min=0.01, help="sim seconds per scene and loop")] = 2.0,
    jitter_samples: Annotated[int, typer.Option(min=1, help="observed states for the jitter figure")] = 1000,
) -> None:
    """Real-time factor per scene against the bare mj_step loop; observed-state publish jitter."""
    from benchmarks.twin import run

    _show(run(sim_s=sim_s, jitter_samples=jitter_samples), as_json, "rtamp bench twin")


@bench_app.command("reactivity")
def reactivity(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    samples: Annotated[
        int, typer.Option(min=1, help="observed states per size (a third of it at 1000 monitors)")
    ] = 1500,
    sizes: Annotated[str, typer.Option(help="active monitor counts, comma-separated")] = "10,100,1000",
    e2e_samples: Annotated[
        int, typer.Option(min=1, help="observed states for the end-to-end run (a fifth deviate)")
    ] = 500,
    rate_hz: Annotated[float, typer.Option(min=1.0, help="end-to-end publishing rate (wall)")] = 100.0,
) -> None:
    """Monitor processing per sample against a py_trees tree of the same checks; bus end to end."""
    from benchmarks.reactivity import run

    counts = _numbers(sizes, int, "--sizes")
    figures = run(samples_per_size=samples, sizes=counts, e2e_samples=e2e_samples, rate_hz=rate_hz)
    _show(figures, as_json, "rtamp bench reactivity")


@bench_app.command("planner")
def planner(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    reps: Annotated[int, typer.Option(min=1, help="full plans and policy answers per scene (median)")] = 5,
    ik_samples: Annotated[int, typer.Option(min=1, help="random reachable IK targets per arm")] = 200,
    checks: Annotated[int, typer.Option(min=1, help="collision checks per scene and set of poses")] = 2000,
    transits: Annotated[int, typer.Option(min=1, help="OMPL transits per scene")] = 10,
) -> None:
    """Full plan per scene (symbolic vs geometric), IK, collision checks, OMPL vs overhead, policies."""
    from benchmarks.planner import run, table_rows

    figures = run(reps=reps, ik_samples=ik_samples, checks=checks, transits=transits)
    _show(figures if as_json else table_rows(figures), as_json, "rtamp bench planner")


@bench_app.command("executor")
def executor(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    samples: Annotated[int, typer.Option(min=1, help="observed states per rate (rate, jitter)")] = 1000,
    updates: Annotated[int, typer.Option(min=1, help="plan updates per rate for the update latency")] = 100,
    rates: Annotated[str, typer.Option(help="observe rates in Hz, comma-separated")] = "100,500",
) -> None:
    """Expected-state rate and jitter per observe rate; plan update to first setpoint against a round trip."""
    from benchmarks.executor import run

    hz = _numbers(rates, float, "--rates")
    _show(run(samples=samples, updates=updates, rates=hz), as_json, "rtamp bench executor")


@bench_app.command("up")
def up(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    starts: Annotated[
        int, typer.Option(min=1, help="warm starts (as many of the baseline, and with a model)")
    ] = 5,
    cold_starts: Annotated[int, typer.Option(min=0, help="starts after emptying the page cache")] = 2,
    busy: Annotated[int, typer.Option(min=0, help="busy CPU loops running meanwhile (load)")] = 0,
) -> None:
    """Whole stack to ready, warm and cold, per service, and with a detector model; beside a stack of
    do-nothing services."""
    from benchmarks.up import run

    _show(run(starts=starts, cold_starts=cold_starts, busy=busy), as_json, "rtamp bench up")


@bench_app.command("fuzz")
def fuzz(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    per_key: Annotated[int, typer.Option(min=1, help="bad payloads per subscribed key")] = 10_000,
    seed: Annotated[int, typer.Option(min=0, help="seed of the payloads")] = 0,
) -> None:
    """A stack's every input fuzzed with its publisher's credential: crashes, rejects counted, and how
    soon every service is ready and the planner answers again."""
    from benchmarks.fuzz import run

    _show(run(per_key=per_key, seed=seed), as_json, "rtamp bench fuzz")


@bench_app.command("stall")
def stall(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    rounds: Annotated[
        int, typer.Option(min=1, help="round trips per class, before and after the stop")
    ] = 1500,
    load_hz: Annotated[
        float, typer.Option(min=1.0, help="32 KiB command samples per second meanwhile")
    ] = 200.0,
    stuck_close_ms: Annotated[
        int | None,
        typer.Option(min=1, help="the router's wait before it cuts a stuck reader [default: the stack's]"),
    ] = None,
) -> None:
    """Round trips of commands and safety traffic while a subscriber of everything is stopped (SIGSTOP),
    beside the same round trips before it was."""
    from benchmarks.stall import run

    figures = run(rounds=rounds, load_hz=load_hz, stuck_close_ms=stuck_close_ms)
    _show(figures, as_json, "rtamp bench stall")


@bench_app.command("cycles")
def cycles(
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    count: Annotated[int, typer.Option("--cycles", min=1, help="ups and downs")] = 100,
    busy: Annotated[int, typer.Option(min=0, help="busy CPU loops running meanwhile (load)")] = 0,
) -> None:
    """The stack up and down again and again: processes SIGKILLed (must be none) and each down's time."""
    from benchmarks.cycles import run

    _show(run(cycles=count, busy=busy), as_json, "rtamp bench cycles")


def _numbers(text: str, kind: type[int] | type[float], option: str) -> tuple:
    """``10,100,1000`` as positive numbers of ``kind``; anything else is refused naming the option."""
    try:
        values = tuple(kind(item) for item in text.split(","))
    except ValueError:
        values = ()
    if not values or min(values) <= 0:
        raise typer.BadParameter(
            f"{text!r} is not a comma-separated list of positive numbers", param_hint=option
        )
    return values


def _show(figures: dict, as_json: bool, title: str) -> None:
    if as_json:
        sys.stdout.write(msgspec.json.encode(figures).decode() + "\n")
        return
    table = Table("group", "figure", "value", title=title)
    for group, values in figures.items():
        for name, value in values.items():
            table.add_row(group, name, f"{value:,.3f}" if isinstance(value, float) else str(value))
    out.print(table)


def register(app: typer.Typer) -> None:
    app.add_typer(bench_app, name="bench")
