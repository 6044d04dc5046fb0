"""rtamp commands: bring a stack up and down, show its status, read a service's log.

``up`` generates supervisord's configuration from the process graph, starts
supervisord as a daemon and waits until every process's liveliness token is on
the bus. ``status`` joins supervisord's view (state, pid, uptime) with the bus's
(liveliness, health). Router and robot are remembered in the run directory.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections import deque
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from cli import graph as graph_mod
from cli.options import DEFAULT_ROUTER, Robot, Router, bus_config
from cli.supervise import StackDir, StackDown, StackState, render_config, start, stop
from common.bus import Bus
from common.errors import BusError, ConfigError, RtampError
from common.messages import Health
from common.topics import health_pattern

__all__ = ["RunDir", "register"]

RunDir = Annotated[
    Path,
    typer.Option("--run-dir", envvar="RTAMP_RUN_DIR", help="run directory (stack/, recordings/)."),
]
DEFAULT_RUN_DIR = Path("runs")

_FAILED = {"BACKOFF", "FATAL", "EXITED", "STOPPED", "UNKNOWN"}
"""States in which a starting process has exited: services wait for the router, so this is a fault."""
_BUS_CLIENT = "rtamp"
_HEALTH_TIMEOUT_S = 0.5

out = Console()
err = Console(stderr=True, soft_wrap=True)


def _fail(message: str, code: int = 1) -> typer.Exit:
    err.print(f"[red]error:[/red] {message}", highlight=False)
    return typer.Exit(code)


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


def _listening(endpoint: str) -> bool:
    """Whether something already accepts connections on a ``tcp/host:port`` endpoint."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto != "tcp" or not port.isdigit():
        return False
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.settimeout(0.2)
        return probe.connect_ex((host.strip("[]"), int(port))) == 0


def _open_bus(state: StackState, deadline: float) -> Bus:
    """A client session on the stack's router, retried until ``deadline`` (the router may be starting)."""
    while True:
        try:
            return Bus(bus_config(state.router), state.robot, _BUS_CLIENT)
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _alive(bus: Bus, robot: str) -> set[str]:
    return {service for _, service in bus.alive(robot, timeout=0.5)}


class _NotUp(RtampError):
    def __init__(self, service: str, why: str) -> None:
        super().__init__(f"{service} did not come up: {why}")
        self.service = service


def _first_failure(stack: StackDir, waiting: set[str]) -> dict[str, Any] | None:
    for info in stack.processes():
        if info["name"] in waiting and info["statename"] in _FAILED:
            return info
    return None


def _wait_ready(stack: StackDir, state: StackState, timeout: float) -> None:
    """Return once every process is alive on the bus; raise naming the first that is not."""
    deadline = time.monotonic() + timeout
    waiting = set(state.processes)
    try:
        with _open_bus(state, deadline) as bus:
            while waiting and time.monotonic() < deadline:
                failed = _first_failure(stack, waiting)
                if failed is not None:
                    raise _NotUp(failed["name"], f"supervisor says {failed['statename']}")
                waiting -= _alive(bus, state.robot)
                time.sleep(0.1)
    except BusError as error:
        raise _NotUp("router", f"cannot reach the router: {error}") from None
    if waiting:
        name = sorted(waiting, key=state.processes.index)[0]
        raise _NotUp(name, f"no liveliness token within {timeout:g} s")


def _in_graph_order(stack: StackDir, state: StackState) -> list[dict[str, Any]]:
    rank = {name: i for i, name in enumerate(state.processes)}
    return sorted(stack.processes(), key=lambda info: rank.get(info["name"], len(rank)))


def _up_table(stack: StackDir, state: StackState, took_s: float) -> Table:
    table = Table(title=f"stack up in {took_s:.1f} s: robot {state.robot} on {state.router}")
    for column in ("service", "pid", "alive", "log"):
        table.add_column(column)
    for info in _in_graph_order(stack, state):
        table.add_row(info["name"], str(info["pid"]), "[green]yes[/green]", str(stack.log(info["name"])))
    return table


def up(
    router: Router = DEFAULT_ROUTER,
    robot: Robot = "sim",
    run_dir: RunDir = DEFAULT_RUN_DIR,
    graph: Annotated[Path, typer.Option("--graph", help="process graph file.")] = graph_mod.DEFAULT_GRAPH,
    swap: Annotated[
        list[str], typer.Option("--swap", help="SERVICE=COMMAND: run another implementation of a process.")
    ] = [],  # noqa: B006 - typer reads the default, it is never mutated
    timeout: Annotated[float, typer.Option(help="seconds to wait for every process.")] = 20.0,
) -> None:
    """Start the stack under supervisord and wait until every process is alive on the bus."""
    stack = StackDir(run_dir)
    if stack.is_up():
        raise _fail(f"a stack is already up in {stack.run_dir}; see `rtamp status`, or `rtamp down` first")
    if _listening(router):
        raise _fail(f"something already listens on {router} (another stack?); choose another --router")
    began = time.monotonic()
    try:
        graph_ = graph_mod.check(graph_mod.swapped(graph_mod.load(graph), _parse_swaps(swap)), graph)
        config = render_config(graph_, stack, router=router, robot=robot, workdir=Path.cwd())
        state = StackState(
            router=router,
            robot=robot,
            graph=str(graph),
            processes=list(graph_.processes),
            started_unix=time.time(),
        )
        stack.fresh_logs()
        stack.write_state(state)
        start(stack, config)
    except RtampError as error:
        raise _fail(str(error), 2 if isinstance(error, ConfigError) else 1) from None
    try:
        _wait_ready(stack, state, timeout)
    except _NotUp as error:
        log = stack.log(error.service)
        err.print(f"--- last lines of {log} ---\n{tail(log, 20)}", highlight=False, markup=False)
        with contextlib.suppress(StackDown):
            stop(stack)
        raise _fail(f"{error}; the stack was stopped (logs stay in {stack.logs})") from None
    out.print(_up_table(stack, state, time.monotonic() - began))


def down(run_dir: RunDir = DEFAULT_RUN_DIR) -> None:
    """Stop every process and supervisord, and wait until all have exited."""
    stack = StackDir(run_dir)
    try:
        killed = stop(stack)
    except StackDown:
        out.print(f"no stack is up in {stack.run_dir}")
        return
    if killed:
        err.print(f"[yellow]had to SIGKILL pids {killed}[/yellow]")
    out.print(f"stack in {stack.run_dir} is down")


def _bus_view(state: StackState) -> tuple[set[str], dict[str, Health]]:
    """Live services and their health as the bus sees them (nothing when the router is down)."""
    try:
        with Bus(bus_config(state.router), state.robot, _BUS_CLIENT) as bus:
            alive = _alive(bus, state.robot)
            replies = bus.query(health_pattern(state.robot), timeout=_HEALTH_TIMEOUT_S)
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
    }


def _status_table(state: StackState, services: dict[str, dict[str, Any]]) -> Table:
    table = Table(title=f"robot {state.robot} on {state.router}, graph {state.graph}")
    for column in ("service", "supervisor", "pid", "uptime", "alive", "health"):
        table.add_column(column)
    for name, row in services.items():
        health = row["health"]
        shown = "-" if health is None else " ".join(filter(None, (health["state"], health["reason"])))
        uptime = "-" if row["uptime_s"] is None else f"{row['uptime_s']:.0f} s"
        alive = "[green]yes[/green]" if row["alive"] else "[red]no[/red]"
        table.add_row(name, row["state"], str(row["pid"] or "-"), uptime, alive, shown)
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
        raise _fail(str(error)) from None
    alive, health = _bus_view(state)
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
        raise _fail(f"no log for {service!r} in {stack.logs}; logs there: {', '.join(known) or 'none'}")
    print(tail(path, lines), end="", flush=True)
    if follow:
        _follow(path)


def register(app: typer.Typer) -> None:
    """Add ``up``, ``down``, ``status`` and ``logs`` to ``app``."""
    for command in (up, down, status, logs):
        app.command()(command)
