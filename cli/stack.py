"""rtamp commands: bring a stack up and down, show its status, read a service's log.

``up`` generates supervisord's configuration from the process graph, starts
supervisord as a daemon and waits until every process reports ready
(:mod:`cli.startup`), printing each one's time to ready; :func:`bring_up` is
the same for the commands that bring a stack up for themselves. ``status``
joins supervisord's view (state, pid, uptime) with the bus's (liveliness,
health). Router and robot are remembered in the run directory.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.console import Console
from rich.text import Text

from cli import access
from cli import graph as graph_mod
from cli.console import USAGE, Table, err, fail, out, print_warning
from cli.options import DEFAULT_ROUTER, Robot, Router, bus_config, listening, writable_dir
from cli.startup import QUERY_TIMEOUT_S, NotUp, Startup, alive_services, raise_if_exited, wait_ready
from cli.supervise import StackDir, StackDown, StackState, render_config, start, stop
from common.bus import Bus, BusConfig
from common.errors import BusError, ConfigError, RtampError
from common.messages import Health
from common.topics import health_pattern

__all__ = ["DEFAULT_BUDGET_S", "RunDir", "bring_up", "register"]

RunDir = Annotated[
    Path,
    typer.Option(
        "--run-dir", envvar="RTAMP_RUN_DIR", callback=writable_dir, help="run directory (stack/, recordings/)"
    ),
]
DEFAULT_RUN_DIR = Path("runs")

DEFAULT_BUDGET_S = 120.0
"""How long ``up`` waits by default for every process to be ready. Generous on purpose: a process that
exits ends the wait at once, so the budget only bounds a start that hangs, and a cold start of the whole
stack on a loaded 2-core machine must fit (``rtamp bench up`` measures it)."""


def _observer(stack: StackDir, state: StackState) -> BusConfig:
    """How ``up`` and ``status`` look at their own stack: as its ``observer``."""
    return bus_config(state.router, str(stack.credentials / access.OBSERVER))


def tail(path: Path, lines: int) -> str:
    """The last ``lines`` lines of a text file ('' if it does not exist)."""
    try:
        with path.open(errors="replace") as f:
            return "".join(deque(f, maxlen=lines))
    except FileNotFoundError:
        return ""


def _parse_swaps(swaps: list[str]) -> dict[str, str]:
    parsed = {}
    for text in swaps:
        name, sep, command = text.partition("=")
        if not sep or not name or not command.strip():
            raise ConfigError(f"--swap {text!r} is not of the form SERVICE=COMMAND")
        parsed[name] = command
    return parsed


def _open_bus(stack: StackDir, state: StackState, deadline: float) -> Bus:
    """A client session on the stack's router, retried until ``deadline`` while the router starts; a
    router that exits meanwhile ends it at once."""
    while True:
        raise_if_exited(stack, ["router"])
        try:
            return Bus(_observer(stack, state), state.robot, access.OBSERVER)
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _scene_settings(scene: str | None) -> dict[str, list[str]]:
    """The twin's ``--set`` for ``--scene`` (an unknown scene is refused before anything starts)."""
    if scene is None:
        return {}
    from services.twin.scenes import SCENES  # MuJoCo: only when a scene is chosen

    if scene not in SCENES:
        raise ConfigError(f"unknown scene {scene!r}; scenes: {', '.join(SCENES)} (`rtamp scene list`)")
    return {"twin": [f"scene={scene}"]}


def bring_up(
    run_dir: Path,
    *,
    router: str,
    robot: str = "sim",
    graph: Path = graph_mod.DEFAULT_GRAPH,
    swaps: Mapping[str, str] | None = None,
    settings: Mapping[str, list[str]] | None = None,
    timeout: float = DEFAULT_BUDGET_S,
    console: Console = err,
    replay: bool = False,
) -> tuple[StackState, Startup]:
    """Start the stack under supervisord and wait until every process is up (:mod:`cli.startup`).

    ``swaps`` replace processes' commands; ``settings`` append ``--set`` overrides to them; ``replay``
    lets the ``replay`` identity publish (:mod:`cli.access`: fresh credentials for every identity and
    the router's access control are written into the stack's directory first). A refused
    graph, swap or setting raises :class:`ConfigError` before anything is looked at or started. A
    process that exits or is still starting after ``timeout`` raises :class:`~cli.startup.NotUp` once
    its last log lines are on ``console``; whatever ends the wait early (Ctrl-C included), the stack is
    stopped again.
    """
    began = time.monotonic()
    checked = graph_mod.check(graph_mod.swapped(graph_mod.load(graph), swaps or {}), graph)
    graph_ = graph_mod.configured(checked, settings or {})
    stack = StackDir(run_dir)
    if stack.is_up():
        up_there = f"a stack is already up in {stack.run_dir}"
        raise RtampError(f"{up_there}; see `rtamp status`, or `rtamp down` first")
    if listening(router):
        raise RtampError(f"something already listens on {router} (another stack?); choose another --router")
    state = StackState(
        router=router,
        robot=robot,
        graph=str(graph),
        processes=list(graph_.processes),
        started_unix=time.time(),
        replay=replay,
    )
    config = render_config(graph_, stack, router=router, robot=robot, workdir=Path.cwd())
    stack.fresh_logs()
    access.write(stack, access.grants(graph_, robot, replay=replay), robot)
    stack.write_state(state)
    start(stack, config)
    try:
        with _open_bus(stack, state, began + timeout) as bus:
            return state, wait_ready(stack, state, bus, began=began, timeout=timeout, console=console)
    except (NotUp, BusError) as error:
        failed = error if isinstance(error, NotUp) else NotUp("router", f"cannot reach it: {error}")
        log = stack.log(failed.service)
        console.print(f"--- last lines of {log} ---\n{tail(log, 20)}", highlight=False, markup=False)
        _stop_quietly(stack)
        why = f"{failed.why}; the stack was stopped (logs stay in {stack.logs})"
        raise NotUp(failed.service, why) from None
    except BaseException:
        _stop_quietly(stack)
        raise


def _stop_quietly(stack: StackDir) -> None:
    with contextlib.suppress(StackDown):
        stop(stack)


def _in_graph_order(stack: StackDir, state: StackState) -> list[dict[str, Any]]:
    rank = {name: i for i, name in enumerate(state.processes)}
    return sorted(stack.processes(), key=lambda info: rank.get(info["name"], len(rank)))


def _print_up(stack: StackDir, state: StackState, startup: Startup) -> None:
    """How long the start took, each process's pid and time to ready, then what is not plain ready, and
    where the logs are (paths whole, on lines of their own)."""
    took = max(startup.up_at.values(), default=0.0)
    out.print(f"stack up in {took:.1f} s: robot {state.robot} on {state.router}")
    table = Table("service", "pid", "ready in", "health", box=box.SIMPLE_HEAD)
    for info in _in_graph_order(stack, state):
        name, own = info["name"], startup.ready_s(info["name"])
        health = startup.health[name]
        table.add_row(name, str(info["pid"]), "-" if own is None else f"{own:.2f} s", health.state)
    out.print(table)
    for name in state.processes:
        health = startup.health[name]
        if health.reason and health.state != "ready":
            out.print(f"{name} is {health.state}: {health.reason}")
    out.print(f"logs: {stack.logs}/<service>.log (`rtamp logs SERVICE`)")


def up(
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
    run_dir: RunDir = DEFAULT_RUN_DIR,
    graph: Annotated[Path, typer.Option("--graph", help="process graph file.")] = graph_mod.DEFAULT_GRAPH,
    swap: Annotated[
        list[str], typer.Option("--swap", help="SERVICE=COMMAND: run another implementation of a process.")
    ] = [],  # noqa: B006 - typer reads the default, it is never mutated
    scene: Annotated[
        str | None, typer.Option("--scene", help="the twin's scene (`rtamp scene list`) [default: pour].")
    ] = None,
    timeout: Annotated[
        float, typer.Option(help="seconds to wait for every process to be ready.")
    ] = DEFAULT_BUDGET_S,
    replay: Annotated[
        bool,
        typer.Option(
            "--replay", help="a stack for replay or swap testing: `rtamp replay` may publish on every key."
        ),
    ] = False,
) -> None:
    """Start the stack under supervisord and wait until every process is ready; print each one's time.

    Only the stack's processes and the tools holding its credentials (written into the run directory)
    can join its bus, each doing only what the graph grants it (`rtamp acl show`)."""
    try:
        state, startup = bring_up(
            run_dir,
            router=router,
            robot=robot,
            graph=graph,
            swaps=_parse_swaps(swap),
            settings=_scene_settings(scene),
            timeout=timeout,
            replay=replay,
        )
    except ConfigError as error:
        raise fail(str(error), USAGE) from None
    except RtampError as error:
        raise fail(str(error)) from None
    _print_up(StackDir(run_dir), state, startup)


def down(run_dir: RunDir = DEFAULT_RUN_DIR) -> None:
    """Stop every process and supervisord, and wait until all have exited."""
    stack = StackDir(run_dir)
    try:
        killed = stop(stack)
    except StackDown:
        out.print(f"no stack is up in {stack.run_dir}")
        return
    if killed:
        print_warning(f"had to SIGKILL pids {killed}")
    out.print(f"stack in {stack.run_dir} is down")


def _bus_view(stack: StackDir, state: StackState) -> tuple[set[str], dict[str, Health]]:
    """Live services and their health as the bus sees them (nothing when the router is down)."""
    try:
        with Bus(_observer(stack, state), state.robot, access.OBSERVER) as bus:
            alive = alive_services(bus, state.robot)
            replies = bus.query(health_pattern(state.robot), timeout=QUERY_TIMEOUT_S)
            health = {msg.service: msg for _key, msg in replies if isinstance(msg, Health)}
    except BusError:
        return set(), {}
    return alive, health


def _service_row(info: dict[str, Any], alive: set[str], health: dict[str, Health]) -> dict[str, Any]:
    name = info["name"]
    running = info["statename"] == "RUNNING"
    h = health.get(name)
    return {
        "state": info["statename"],
        "pid": info["pid"] or None,
        "uptime_s": info["now"] - info["start"] if running else None,
        "alive": name in alive,
        "health": {"state": h.state, "reason": h.reason} if h else None,
        "rejected": h.rejected if h else {},
    }


def _status_table(state: StackState, services: dict[str, dict[str, Any]]) -> Table:
    table = Table(title=f"robot {state.robot} on {state.router}, graph {state.graph}")
    for column in ("service", "supervisor", "pid", "uptime", "alive", "rejected", "health"):
        table.add_column(column)
    for name, row in services.items():
        health = row["health"]
        shown = "-" if health is None else " ".join(filter(None, (health["state"], health["reason"])))
        uptime = "-" if row["uptime_s"] is None else f"{row['uptime_s']:.0f} s"
        alive = Text("yes", style="green") if row["alive"] else Text("no", style="red")
        rejected = sum(n for reasons in row["rejected"].values() for n in reasons.values())
        table.add_row(name, row["state"], str(row["pid"] or "-"), uptime, alive, str(rejected or "-"), shown)
    return table


def status(
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of a table.")] = False,
    run_dir: RunDir = DEFAULT_RUN_DIR,
) -> None:
    """Supervisor state and bus liveliness of every process; exit 1 when down, 3 when not all alive."""
    stack = StackDir(run_dir)
    try:
        state = stack.read_state()
        infos = _in_graph_order(stack, state)
    except (StackDown, ConfigError) as error:
        if as_json:
            out.print_json(json.dumps({"up": False, "run_dir": str(stack.run_dir), "reason": str(error)}))
        raise fail(str(error)) from None
    alive, health = _bus_view(stack, state)
    services = {info["name"]: _service_row(info, alive, health) for info in infos}
    if as_json:
        doc = {"up": True, "run_dir": str(stack.run_dir), "router": state.router, "robot": state.robot}
        print(json.dumps({**doc, "services": services}))
    else:
        out.print(_status_table(state, services))
    if not all(row["alive"] and row["state"] == "RUNNING" for row in services.values()):
        raise typer.Exit(3)


def _follow(path: Path) -> None:
    with path.open(errors="replace") as f:
        f.seek(0, os.SEEK_END)
        try:
            while True:
                chunk = f.read()
                if chunk:
                    print(chunk, end="", flush=True)
                else:
                    time.sleep(0.2)
        except KeyboardInterrupt:
            return


def logs(
    service: Annotated[str, typer.Argument(help="process name, e.g. twin.")],
    run_dir: RunDir = DEFAULT_RUN_DIR,
    lines: Annotated[int, typer.Option("--lines", "-n", min=0, help="how many last lines.")] = 50,
    follow: Annotated[bool, typer.Option("--follow", "-f", help="keep printing what is appended.")] = False,
) -> None:
    """Print a process's log (stdout and stderr), optionally following it."""
    stack = StackDir(run_dir)
    path = stack.log(service)
    if not path.exists():
        known = sorted(p.stem for p in stack.logs.glob("*.log")) if stack.logs.is_dir() else []
        raise fail(f"no log for {service!r} in {stack.logs}; logs there: {', '.join(known) or 'none'}")
    print(tail(path, lines), end="", flush=True)
    if follow:
        _follow(path)


def register(app: typer.Typer) -> None:
    """Add ``up``, ``down``, ``status`` and ``logs`` to ``app``."""
    for command in (up, down, status, logs):
        app.command()(command)
