"""The process graph (``deploy/graph.yaml``): loading into strict Structs, and checking it.

One file names every process of a stack, its command, the topics it
subscribes to and publishes (by topic id ``service/name``), its restart policy
and environment (after dora-rs' ``dataflow.yml``). The supervisor
configuration is generated from it, and :func:`check` refuses a graph in which
an input has no publisher, a topic is not in the catalogue, a process publishes
under another service's name, or a stated type disagrees with the catalogue.
"""

from __future__ import annotations

import difflib
import shlex
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from string import Template
from typing import Annotated, Any, Literal, NamedTuple, TypeVar

import msgspec
import typer

from common.errors import ConfigError, KeyError_
from common.topics import TOPICS, Topic, check_segment, health_topic, tick_ack_topic
from common.yamlfile import load_plain

__all__ = [
    "ALL",
    "DEFAULT_GRAPH",
    "Graph",
    "Process",
    "Source",
    "TopicUse",
    "catalogued",
    "check",
    "load",
    "problems",
    "program_argv",
    "register",
    "swapped",
    "uses",
]

DEFAULT_GRAPH = Path(__file__).resolve().parent.parent / "deploy" / "graph.yaml"

ALL = "**"
"""A subscription to every topic of the robot (``rt/<robot>/**``): the recorder's."""

S = TypeVar("S", bound=msgspec.Struct)

TopicRef = str | dict[str, str]
"""``service/name``, or ``{service/name: TypeName}`` to state the type as well."""


class Process(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One OS process of the stack, named by the service it runs.

    ``command`` is a shell-like line; ``$python`` is this interpreter and
    ``$run_dir`` the run directory. ``--router`` and ``--robot`` are appended
    by ``rtamp up``. ``restart`` maps onto supervisord's ``autorestart``.
    ``priority`` orders start and stop: lower starts first and stops last;
    processes of equal priority start and stop together.
    """

    command: str
    subscribes: list[TopicRef] = []
    publishes: list[TopicRef] = []
    restart: Literal["always", "on-failure", "never"] = "always"
    priority: Annotated[int, msgspec.Meta(ge=0, le=999)] = 100
    startsecs: Annotated[int, msgspec.Meta(ge=0)] = 1
    env: dict[str, str] = {}


class Source(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A publisher outside the stack (the CLI, the scenario runner, replay)."""

    publishes: list[TopicRef]
    about: str = ""


class Graph(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The stack's processes by name, and the sources outside it that publish too."""

    processes: dict[str, Process]
    external: dict[str, Source] = {}


class TopicUse(NamedTuple):
    """A topic as a graph entry names it, with the type it states (None if it states none)."""

    id: str
    type: str | None


class _Sections(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The top level, with entries still raw so an error can name the entry."""

    processes: dict[str, Any]
    external: dict[str, Any] = {}


def _entries(where: Path, section: str, raw: dict[str, Any], type_: type[S]) -> dict[str, S]:
    out = {}
    for name, value in raw.items():
        try:
            out[name] = msgspec.convert(value, type_)
        except msgspec.ValidationError as err:
            raise ConfigError(f"{where}: {section}.{name}: {err}") from None
    return out


def load(path: str | Path = DEFAULT_GRAPH) -> Graph:
    """Read and validate a graph file; errors name the file, the entry and the field."""
    path = Path(path)
    data = load_plain(path, "graph")
    if data is None:
        raise ConfigError(f"{path} is empty: a process graph has `processes:` (see {DEFAULT_GRAPH})")
    try:
        top = msgspec.convert(data, _Sections)
    except msgspec.ValidationError as err:
        raise ConfigError(f"{path}: invalid graph: {err}") from None
    return Graph(
        processes=_entries(path, "processes", top.processes, Process),
        external=_entries(path, "external", top.external, Source),
    )


def catalogued(topic_id: str) -> Topic | None:
    """The catalogue's topic for ``service/name``; every service has ``health`` and ``tick_ack``."""
    service, sep, name = topic_id.partition("/")
    if not sep:
        return None
    try:
        if name == "health":
            return health_topic(service)
        if name == "tick_ack":
            return tick_ack_topic(service)
    except KeyError_:
        return None
    return TOPICS.get(topic_id)


def uses(refs: list[TopicRef]) -> Iterator[TopicUse]:
    """Each entry as (id, stated type)."""
    for ref in refs:
        if isinstance(ref, str):
            yield TopicUse(ref, None)
        else:
            yield from (TopicUse(k, v) for k, v in ref.items())


def _publishers(graph: Graph) -> dict[str, str]:
    """Topic id -> who publishes it; health is implicit for every process."""
    out = {health_topic(name).id: name for name in graph.processes}
    for owner, node in (*graph.processes.items(), *graph.external.items()):
        out.update((use.id, owner) for use in uses(node.publishes))
    return out


def _entry_problems(owner: str, verb: str, use: TopicUse) -> list[str]:
    topic = catalogued(use.id)
    if topic is None:
        near = difflib.get_close_matches(use.id, [*TOPICS, f"{owner}/health"], n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        return [f"{owner} {verb} {use.id!r}, which is not in the topic catalogue (common.topics){hint}"]
    if use.type is not None and use.type != topic.type.__name__:
        return [f"{owner} states {use.id!r} as {use.type}, but the catalogue carries {topic.type.__name__}"]
    return []


def _owner_problems(
    owner: str, publishes: list[TopicRef], subscribes: list[TopicRef], publishers: Mapping[str, str]
) -> list[str]:
    found = [
        f"{owner}: {ref} names {len(ref)} topics in one item; write one topic per item"
        for ref in (*publishes, *subscribes)
        if isinstance(ref, dict) and len(ref) != 1
    ]
    for use in uses(publishes):
        found += _entry_problems(owner, "publishes", use)
        if catalogued(use.id) is not None and use.id.partition("/")[0] != owner:
            found.append(
                f"{owner} publishes {use.id!r}, but may publish only under its own name ({owner}/...)"
            )
    for use in uses(subscribes):
        if use.id == ALL:
            continue
        entry = _entry_problems(owner, "subscribes to", use)
        found += entry
        if not entry and use.id not in publishers:
            found.append(f"{owner} subscribes to {use.id!r}, which no process or external source publishes")
    return found


def problems(graph: Graph) -> list[str]:
    """Everything wrong with a graph, one sentence each; empty when it is sound."""
    found = []
    for name in (*graph.processes, *graph.external):
        try:
            check_segment(name, "process name")
        except KeyError_ as err:
            found.append(str(err))
    found += [
        f"{name} is both a process and an external source"
        for name in graph.external.keys() & graph.processes.keys()
    ]
    publishers = _publishers(graph)
    for owner, node in graph.processes.items():
        found += _owner_problems(owner, node.publishes, node.subscribes, publishers)
    for owner, source in graph.external.items():
        found += _owner_problems(owner, source.publishes, [], publishers)
    return found


def check(graph: Graph, where: str | Path = DEFAULT_GRAPH) -> Graph:
    """Return ``graph`` if it is sound, else raise one error listing every problem."""
    found = problems(graph)
    if found:
        raise ConfigError(f"{where}: the graph does not hold together:\n  - " + "\n  - ".join(found))
    return graph


def swapped(graph: Graph, swaps: Mapping[str, str]) -> Graph:
    """The graph with some processes' commands replaced (how a component is swapped)."""
    unknown = sorted(set(swaps) - set(graph.processes))
    if unknown:
        raise ConfigError(
            f"cannot swap {', '.join(unknown)}: the graph's processes are {', '.join(graph.processes)}"
        )
    processes = {
        name: msgspec.structs.replace(node, command=swaps[name]) if name in swaps else node
        for name, node in graph.processes.items()
    }
    return msgspec.structs.replace(graph, processes=processes)


def configured(graph: Graph, settings: Mapping[str, list[str]]) -> Graph:
    """The graph with ``--set FIELD=VALUE`` overrides appended to some processes' commands (how a run
    sets a process up: the twin's scene, the executor's mode)."""
    unknown = sorted(set(settings) - set(graph.processes))
    if unknown:
        raise ConfigError(
            f"cannot set up {', '.join(unknown)}: the graph's processes are {', '.join(graph.processes)}"
        )
    processes = dict(graph.processes)
    for name, sets in settings.items():
        args = " ".join(f"--set {shlex.quote(s)}".replace("$", "$$") for s in sets)
        node = processes[name]
        processes[name] = msgspec.structs.replace(node, command=f"{node.command} {args}")
    return msgspec.structs.replace(graph, processes=processes)


def program_argv(
    name: str, node: Process, *, python: str, run_dir: Path, router: str, robot: str
) -> list[str]:
    """The process's argv: its command with ``$python``/``$run_dir`` filled in, plus router and robot."""
    try:
        line = Template(node.command).substitute(
            python=shlex.quote(python), run_dir=shlex.quote(str(run_dir))
        )
        argv = shlex.split(line)
    except (KeyError, ValueError) as err:
        raise ConfigError(
            f"process {name}: command {node.command!r} is not valid ({err}); "
            "write a shell-like line where $python and $run_dir are the only variables"
        ) from None
    if not argv:
        raise ConfigError(f"process {name}: command is empty")
    return [*argv, "--router", router, "--robot", robot]


graph_app = typer.Typer(help="The process graph of a stack.", no_args_is_help=True)

_CLASS = {
    "safety": "safety: block, real-time, express",
    "command": "command: block, data",
    "state": "state: drop, data",
}
"""How each traffic class travels (:data:`common.bus.QOS`), in words."""


def _edges(graph: Graph) -> Iterator[tuple[str, str, Topic]]:
    """``(publisher, subscriber, topic)`` for every subscription of a process ("**": every topic)."""
    publishers = _publishers(graph)
    for name, node in graph.processes.items():
        for use in uses(node.subscribes):
            ids = sorted(publishers) if use.id == ALL else [use.id]
            for topic_id in ids:
                topic = catalogued(topic_id)
                if topic is not None and topic_id in publishers:
                    yield publishers[topic_id], name, topic


def _dot(graph: Graph) -> str:
    """Graphviz: processes as boxes, external sources as ellipses, one edge per topic and reader."""
    lines = ["digraph stack {", "  rankdir=LR;", '  node [shape=box, fontname="Helvetica"];']
    lines += [f'  "{name}" [shape=ellipse, style=dashed];' for name in graph.external]
    style = {"safety": ' color="red" penwidth=2', "command": "", "state": ' style="dashed"'}
    for source, reader, topic in _edges(graph):
        label = f"{topic.name} ({topic.type.__name__})"
        lines.append(f'  "{source}" -> "{reader}" [label="{label}"{style[topic.traffic]}];')
    return "\n".join([*lines, "}"]) + "\n"


@graph_app.command("show")
def show(
    path: Annotated[Path, typer.Option("--graph", help="process graph file.")] = DEFAULT_GRAPH,
    dot: Annotated[bool, typer.Option("--dot", help="print Graphviz DOT (`| dot -Tsvg`) instead.")] = False,
) -> None:
    """Each process's inputs and outputs with their types and how they travel; `--dot` draws it."""
    from cli.console import USAGE, Table, fail, out

    try:
        graph = check(load(path), path)
    except ConfigError as error:
        raise fail(str(error), USAGE) from None
    if dot:
        sys.stdout.write(_dot(graph))
        return
    table = Table("process", "direction", "topic", "type", "travels as", title=f"process graph {path}")
    publishers = _publishers(graph)
    for name, node in (*graph.processes.items(), *graph.external.items()):
        own = [health_topic(name)] if name in graph.processes else []
        outputs = [*(catalogued(u.id) for u in uses(node.publishes)), *own]
        inputs = [] if isinstance(node, Source) else list(uses(node.subscribes))
        for use in inputs:
            topic = catalogued(use.id)
            if use.id == ALL:
                table.add_row(name, "in", "** (every topic)", "any", "as published")
            elif topic is not None:
                by = publishers.get(use.id, "?")
                table.add_row(name, "in", f"{use.id} (from {by})", topic.type.__name__, _CLASS[topic.traffic])
        for topic in outputs:
            if topic is not None:
                table.add_row(name, "out", topic.id, topic.type.__name__, _CLASS[topic.traffic])
    out.print(table)


def register(app: typer.Typer) -> None:
    app.add_typer(graph_app, name="graph")
