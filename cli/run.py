"""``rtamp run SCENARIO``: one episode of a scenario, on a stack of its own or a running one.

Without ``--router`` the stack comes up through the supervisor exactly as
``rtamp up`` brings it (on a free port, in ``--run-dir``), with the settings
the scenario needs given to the services' configs: the twin in lockstep on the
scenario's scene and seed, the executor in the run's mode, the reactivity
service on the scenario's RT directories, the recorder writing this run's
MCAP; it goes down after the run. With ``--router`` the running stack is used
as it is (its executor mode and RTs must be the scenario's: the episode checks
and says so) and the run records its own MCAP in-process.

:func:`run_episode` is the core, for a campaign as well: one episode on a
given bus, a :class:`~cli.scenario.result.RunResult` back. ``rtamp scenario
list|check|schema`` show, lint and describe scenario files.

Exit status: 0 the scenario succeeded, 1 it did not, 2 the scenario file (or
an option) is refused, 3 the stack did not come up or answer.

The scenario modules (their loader builds the twin's scenes: MuJoCo, Pinocchio) and the plots
(matplotlib) are imported by the functions that use them: ``rtamp`` imports this module for every
command, ``--help`` included, and needs only the options.
"""

from __future__ import annotations

import contextlib
import json
import queue
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import msgspec
import typer
from rich.markup import escape
from rich.text import Text

from cli import stack, watchdog
from cli.access import OPERATOR
from cli.console import NO_STACK, USAGE, Table, err, fail, out
from cli.options import join, writable_dir, writable_file
from common.bus import Bus, Publisher
from common.errors import BusError, ConfigError, RtampError
from common.messages import ObservedState
from common.procs import free_port
from common.recording import McapLog
from common.topics import (
    COMMAND_RESULT,
    EPISODE,
    EXPECTED,
    INJECTION,
    INJECTION_RESULT,
    MONITOR_STATUS,
    OBSERVED,
    OPERATOR_ANSWER,
    OPERATOR_REQUEST,
    OUTCOME,
    PLAN,
    PLAN_EVENT,
    PLAN_FAILURE,
    PLAN_REQUEST,
    PLAN_UPDATE,
    POLICY_RESULT,
    REACTION,
    REACTION_EVENT,
    STEP_EVENT,
    UPDATE_RESULT,
    WORLD,
    Topic,
    robot_pattern,
)

if TYPE_CHECKING:
    from cli.scenario import Episode, Loaded, RunResult
    from cli.startup import Startup

__all__ = ["own_stack", "recording", "register", "run_episode", "show", "stack_settings"]

DEFAULT_RUN_DIR = Path("runs/scenarios")
INPUTS: tuple[Topic, ...] = (
    OUTCOME,
    COMMAND_RESULT,
    INJECTION_RESULT,
    WORLD,
    OBSERVED,
    PLAN,
    PLAN_UPDATE,
    PLAN_FAILURE,
    PLAN_EVENT,
    STEP_EVENT,
    EXPECTED,
    REACTION,
    REACTION_EVENT,
    POLICY_RESULT,
    UPDATE_RESULT,
    OPERATOR_REQUEST,
    MONITOR_STATUS,
)
OUTPUTS: tuple[Topic, ...] = (EPISODE, PLAN_REQUEST, INJECTION, OPERATOR_ANSWER)
CLOCKED = ("executor", "reactivity", "planner", "detector")
"""The services a scenario's lockstep twin waits for each tick: the planner too, so sim time stands
still while it plans, and the detector, so its verdicts reach the executor and the RTs at the same
sim time in every run: a seeded episode repeats whatever the machine's load."""
STALL_S = 30.0
"""Wall seconds without an observed state (or in a phase that waits on one answer) before giving up."""
PLANNING_S = 120.0
"""Wall seconds the planner gets to answer the plan request."""


# -- the core: one episode on a bus ------------------------------------------------------------------


def _limit(phase: str) -> float:
    return PLANNING_S if phase == "planning" else STALL_S


def run_episode(
    bus: Bus,
    loaded: Loaded,
    *,
    mode: str | None = None,
    seed: int | None = None,
    wall_timeout_s: float = 900.0,
    progress: bool = False,
) -> RunResult:
    """Run one episode of ``loaded`` on the stack behind ``bus``; the result (never raises for a run
    that goes wrong: the result's ``errors`` say what happened). Its subscriptions and publishers
    are gone afterwards, so one bus can run episode after episode."""
    from cli.scenario import Episode

    scenario = loaded.scenario
    seed = scenario.seed if seed is None else seed
    episode = Episode(loaded, mode=mode or scenario.mode, seed=seed, robot=bus.robot)
    inbox: queue.SimpleQueue[tuple[msgspec.Struct, int]] = queue.SimpleQueue()
    subscribers = [bus.subscribe(t, lambda msg: inbox.put((msg, time.time_ns()))) for t in INPUTS]
    publishers: dict[type, Publisher] = {t.type: bus.publisher(t) for t in OUTPUTS}
    try:
        publish_all(publishers, episode.start(time.time_ns()))
        _drive(episode, inbox, publishers, wall_timeout_s, progress)
    finally:
        for sub in subscribers:
            sub.undeclare()
        for pub in publishers.values():
            pub.undeclare()
    return episode.result()


def _drive(
    episode: Episode,
    inbox: queue.SimpleQueue[tuple[msgspec.Struct, int]],
    publishers: dict[type, Publisher],
    wall_timeout_s: float,
    progress: bool,
) -> None:
    """Feed the episode until it is done, giving up when the stack stalls or the wall time is up."""
    began = phase_since = last_observed = time.monotonic()
    phase = episode.phase
    while not episode.done:
        now = time.monotonic()
        waiting = now - (last_observed if phase == "running" else phase_since)
        if now - began > wall_timeout_s:
            episode.give_up(f"no end within {wall_timeout_s:g} s of wall time (in {phase})")
            return
        if waiting > _limit(phase):
            episode.give_up(_stalled_why(phase, waiting))
            return
        try:
            msg, wall_ns = inbox.get(timeout=0.2)
        except queue.Empty:
            continue
        if isinstance(msg, ObservedState):
            last_observed = time.monotonic()
        publish_all(publishers, episode.handle(msg, wall_ns))
        if episode.phase != phase:
            phase, phase_since = episode.phase, time.monotonic()
            if progress:
                err.print(f"[dim]{phase_since - began:6.1f} s  {phase}[/dim]", markup=True)


def _stalled_why(phase: str, waited: float) -> str:
    what = {
        "reset": "the twin did not answer the episode reset",
        "before_plan": "the twin did not answer the perturbations before the plan",
        "planning": "no plan was accepted (planner or executor not answering)",
        "running": "no observed state came (the twin is stalled: a lockstep peer gone?)",
        "settling": "no observed state came after the plan's end",
        "measuring": "the twin did not answer the outcome request",
    }.get(phase, phase)
    return f"{what} within {waited:.0f} s of wall time"


def publish_all(publishers: dict[type, Publisher], messages: list[msgspec.Struct]) -> None:
    """Publish each of ``messages`` on its type's publisher, stamped with its own sim time."""
    for msg in messages:
        pub = publishers[type(msg)]
        pub.publish(msgspec.structs.replace(msg, header=pub.header(msg.header.stamp_ns)))


# -- the stack: its settings, brought up and down -------------------------------------------------------


KEEP_EVERYTHING = ["rotate_mb=0", "rotate_s=0", "keep_mb=0", "keep_days=0"]
"""A run's recording is its evidence, named in its result: one file, never rotated, and nothing beside it
deleted by the stack recorder's retention (a run's, a campaign's or an LfD run's recordings are bounded by
the runs asked for, about 2 MB each); only a stack left up (`rtamp up`) bounds its disk use."""


def lockstep_settings(scene: str, seed: int, recording: str) -> dict[str, list[str]]:
    """The ``--set`` overrides that make a stack's twin run ``scene`` and clock its peers in lockstep,
    and its recorder write ``recording`` and keep everything."""
    return {
        "twin": ["clock=lockstep", f"clocked={json.dumps(list(CLOCKED))}", f"scene={scene}", f"seed={seed}"],
        "planner": ["clocked=true"],
        "recorder": [f"file={recording}", *KEEP_EVERYTHING],
    }


def stack_settings(loaded: Loaded, *, mode: str, seed: int, recording: str) -> dict[str, list[str]]:
    """The ``--set`` overrides per process that make a stack run this scenario (in lockstep)."""
    dirs = json.dumps([str(d) for d in loaded.library])
    return {
        **lockstep_settings(loaded.scenario.scene, seed, recording),
        "executor": [f"mode={mode}"],
        "reactivity": ["builtin_library=false", f"library={dirs}"],
    }


@contextlib.contextmanager
def _quiet(enabled: bool) -> Iterator[None]:
    """Send what ``rtamp up``/``down`` print to stderr (``--json`` keeps stdout for the result)."""
    with contextlib.redirect_stdout(sys.stderr) if enabled else contextlib.nullcontext():
        yield


@contextlib.contextmanager
def own_stack(run_dir: Path, robot: str, settings: dict[str, list[str]], *, quiet: bool) -> Iterator[str]:
    """A stack brought up for the run (``rtamp up`` with the settings), taken down after; its router.

    A :mod:`cli.watchdog` takes it down should this process die without doing so (a SIGKILL)."""
    router = f"tcp/127.0.0.1:{free_port()}"
    try:
        with _quiet(quiet):
            _, startup = stack.bring_up(run_dir, router=router, robot=robot, settings=settings, console=out)
            _say_detector(startup)
    except ConfigError as error:  # a setting refused: nothing started
        raise fail(str(error), USAGE) from None
    except RtampError as error:  # a process's log lines are printed already, the stack stopped
        raise fail(str(error), NO_STACK) from None
    with watchdog.watched(run_dir, lambda: _down(run_dir)):
        yield router


def _say_detector(startup: Startup) -> None:
    """Whether the run's actions get verdicts: the detector's models, or why it has none."""
    health = startup.health.get("detector")
    if health is None:
        return
    if health.state == "ready":
        out.print(f"detector: judging with {health.reason}")
    else:
        out.print(f"detector: {health.reason}; no verdicts in this run")


def _down(run_dir: Path) -> None:
    with _quiet(True):
        stack.down(run_dir=run_dir)


@contextlib.contextmanager
def recording(bus: Bus, path: Path) -> Iterator[None]:
    """Record the robot's traffic in-process (a running stack's recorder writes its own file); the
    subscription ends with the block, so the bus can go on (another episode, another recording)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with McapLog(path, metadata={"robot": bus.robot, "scenario": path.stem}) as log:
        sub = bus.subscribe_any(
            robot_pattern(bus.robot), lambda key, msg: log.write(key, msg, time.time_ns())
        )
        try:
            yield
        finally:
            sub.undeclare()


# -- the command ------------------------------------------------------------------------------------


def _load(name: str) -> Loaded:
    from cli.scenario import find, load

    try:
        return load(find(name))
    except ConfigError as error:  # ScenarioError included
        raise fail(str(error), USAGE) from None


def _name(loaded: Loaded, mode: str, seed: int) -> str:
    return f"{loaded.scenario.name}-{mode}-seed{seed}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}"


def run(
    scenario: Annotated[str, typer.Argument(help="a scenario file, or the name of a shipped one (pour)")],
    mode: Annotated[
        str | None, typer.Option(help="open_loop, between_steps or reactive [default: the file's]")
    ] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="the episode's seed [default: the file's]")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object instead of tables")] = False,
    router: Annotated[
        str, typer.Option("--router", help="use the stack running on this router (default: bring one up)")
    ] = "",
    robot: Annotated[str, typer.Option("--robot", help="robot name")] = "sim",
    run_dir: Annotated[
        Path, typer.Option("--run-dir", callback=writable_dir, help="where the stack, log and plots go")
    ] = DEFAULT_RUN_DIR,
    plot: Annotated[bool, typer.Option("--plots/--no-plots", help="write the plots next to the log")] = True,
    timeout: Annotated[float, typer.Option(help="wall seconds the whole episode may take")] = 900.0,
) -> None:
    """Run one episode of SCENARIO and show its outcome, reactions and latencies."""
    from cli import plots
    from cli.scenario import MODES

    loaded = _load(scenario)
    mode = mode or loaded.scenario.mode
    if mode not in MODES:
        raise typer.BadParameter(f"{mode!r} is not a mode; modes: {', '.join(MODES)}", param_hint="--mode")
    seed = loaded.scenario.seed if seed is None else seed
    name = _name(loaded, mode, seed)
    log = (run_dir / "recordings" / f"{name}.mcap").resolve()
    try:
        result = _run(loaded, mode, seed, router, robot, run_dir, log, as_json, timeout)
    except (BusError, RtampError) as error:
        raise fail(str(error), NO_STACK) from None
    result = msgspec.structs.replace(result, log=str(log) if log.is_file() else "")
    if plot and log.is_file():
        result = msgspec.structs.replace(result, plots=[str(p) for p in plots.plot_run(log, loaded, result)])
    if as_json:
        sys.stdout.write(msgspec.json.encode(result).decode() + "\n")
    else:
        show(result)
    if not result.success:
        raise typer.Exit(1)


def _run(
    loaded: Loaded,
    mode: str,
    seed: int,
    router: str,
    robot: str,
    run_dir: Path,
    log: Path,
    quiet: bool,
    timeout: float,
) -> RunResult:
    if router:
        with join(router, robot, OPERATOR, run_dir=run_dir) as bus, recording(bus, log):
            return run_episode(bus, loaded, mode=mode, seed=seed, wall_timeout_s=timeout, progress=not quiet)
    settings = stack_settings(loaded, mode=mode, seed=seed, recording=log.name)
    with (
        own_stack(run_dir, robot, settings, quiet=quiet) as own,
        join(own, robot, OPERATOR, run_dir=run_dir) as bus,
    ):
        return run_episode(bus, loaded, mode=mode, seed=seed, wall_timeout_s=timeout, progress=not quiet)


# -- showing a result -------------------------------------------------------------------------------


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.0f} ms" if abs(value) < 1 else f"{value:.2f} s"


def _yes(ok: bool) -> str:
    return "yes" if ok else "no"


def show(result: RunResult) -> None:
    """The short tables of ``rtamp run``, then the paths of its log and plots, whole, a line each."""
    said = "success" if result.success else "failure"
    title = f"{result.scenario} ({result.mode}, seed {result.seed}): {said}"
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column(style="bold")
    table.add_column()
    measures = ", ".join(f"{k} {v:g}" for k, v in result.outcome.items())
    table.add_row("outcome", measures or "-")
    for j in result.criteria:
        table.add_row(
            "criterion", f"{j.criterion}: {_yes(j.ok)} ({'-' if j.value is None else f'{j.value:g}'})"
        )
    plan = result.plan
    table.add_row(
        "plan", f"{plan.end or '-'} {plan.plan_id} r{plan.revision} at {_s(plan.sim_s)} {plan.reason}"
    )
    for f in result.perturbations:
        when = f"at {_s(f.sim_s)}" if f.sim_s is not None else ""
        table.add_row("perturbation", f"{f.name} ({f.kind}): {f.status} {when} {f.why} {f.reason}".rstrip())
    r = result.reactions
    table.add_row("triggered", ", ".join(f"{k} x{v}" for k, v in r.triggered.items()) or "none")
    table.add_row("policies", ", ".join(f"{k} x{v}" for k, v in r.policies.items()) or "none")
    table.add_row("escalations", "; ".join(r.escalations) or "none")
    missing = [*result.expected.get("missing_rts", []), *result.expected.get("missing_policies", [])]
    table.add_row("expected", "all seen" if not missing else f"not seen: {', '.join(missing)}")
    for e in result.errors:
        table.add_row("error", Text(e, style="red"))
    table.add_row("time", f"{result.sim_s:.2f} s sim, {result.wall_s:.1f} s wall")
    out.print(table)
    for line in _latency_lines(result):
        print(line)
    for name, path in [("log", result.log or "-"), *(("plot", p) for p in result.plots)]:
        print(f"{name}: {path}")


def _latency_lines(result: RunResult) -> list[str]:
    """A block per perturbation: its first trigger's three latencies, sim and wall (lines, not a table:
    they read whole at any width)."""
    lines = []
    for lat in result.latency:
        by = f", ended by {lat.reacted_by}" if lat.reacted_by else ""
        lines.append(f"latency of {lat.perturbation} ({lat.rt or '-'}, {lat.policy or '-'}{by}):")
        for what, sim_s, wall_s in (
            ("detection, first violating sample -> trigger", lat.detection_sim_s, lat.detection_wall_s),
            ("injection -> trigger", lat.injection_sim_s, lat.injection_wall_s),
            ("reaction, trigger -> updated plan executing", lat.reaction_sim_s, lat.reaction_wall_s),
        ):
            lines.append(f"  {what:<46} {_s(sim_s)} sim, {_s(wall_s)} wall")
    return lines


# -- rtamp scenario list|check|schema ---------------------------------------------------------------

scenario_app = typer.Typer(help="List, check and describe scenario files.", no_args_is_help=True)


@scenario_app.command("list")
def list_scenarios() -> None:
    """The shipped scenarios (deploy/scenarios/)."""
    from cli.scenario import load, shipped

    table = Table("scenario", "scene", "mode", "perturbations", "description")
    for path in shipped():
        s = load(path).scenario
        kinds = ", ".join(type(p.what).__name__ for p in s.perturbations) or "-"
        table.add_row(s.name, s.scene, s.mode, kinds, s.description)
    out.print(table)


@scenario_app.command("check")
def check(files: Annotated[list[str], typer.Argument(help="scenario files or shipped names")]) -> None:
    """Validate scenario files; exit 2 with file:line: field: what was expected."""
    from cli.scenario import find, load

    bad = 0
    for name in files:
        try:
            loaded = load(find(name))
        except ConfigError as error:
            err.print(f"[red]refused[/red] {escape(str(error))}", markup=True)
            bad += 1
            continue
        out.print(f"ok {loaded.path}")
    if bad:
        raise typer.Exit(USAGE)


@scenario_app.command("plot")
def plot_logs(
    scenario: Annotated[str, typer.Argument(help="the scenario the runs ran (file or shipped name)")],
    logs: Annotated[list[Path], typer.Argument(help="MCAP logs of its runs, e.g. open_loop then reactive")],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="file stem: writes STEM-trajectory.png or -dx.png")
    ],
) -> None:
    """Overlay runs of one scenario in its Fig. 4 plot (without and with reactions)."""
    from cli import plots

    loaded = _load(scenario)
    missing = [str(log) for log in logs if not log.is_file()]
    if missing:
        raise typer.BadParameter(f"no recording at {', '.join(missing)}", param_hint="LOGS")
    writable_file(out, "--out").parent.mkdir(parents=True, exist_ok=True)
    for path in plots.plot_runs([(log.stem, log) for log in logs], loaded, out):
        print(path.resolve())


@scenario_app.command("schema")
def schema() -> None:
    """The JSON Schema of a scenario file (for editors that complete YAML)."""
    from cli.scenario import Scenario

    print(json.dumps(msgspec.json.schema(Scenario), indent=2))


def register(app: typer.Typer) -> None:
    """Add ``run`` and ``scenario`` to ``app``."""
    app.command()(run)
    app.add_typer(scenario_app, name="scenario")
